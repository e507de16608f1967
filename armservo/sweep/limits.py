"""A sweep spec's errors and its size limit: at most :data:`MAX_RUNS` runs, counted from
the sizes of its axes before anything is expanded."""

from __future__ import annotations

import math

from armservo.errors import ConfigError, WorkLimitError

__all__ = ["MAX_RUNS", "SweepSpecError", "SweepTooLargeError", "count_runs", "not_huge"]

MAX_RUNS = 100_000
"""Runs per sweep: a spec that asks for more is refused before anything is expanded."""


class SweepSpecError(ConfigError):
    """A sweep spec is invalid: found before any run starts."""


class SweepTooLargeError(SweepSpecError, WorkLimitError):
    """A spec asks for more than :data:`MAX_RUNS` runs (counted, not expanded)."""


def count_runs(axes: dict, random: dict | None) -> int:
    """The number of runs of ``axes`` and ``random`` (product of the axis sizes times
    ``count``), without expanding them.

    Raises
    ------
    SweepTooLargeError
        More than :data:`MAX_RUNS`.
    """
    sizes = [len(v) for v in axes.values()] + ([random["count"]] if random else [])
    n = math.prod(sizes)
    if n > MAX_RUNS:
        what = " x ".join(f"{len(v)} {k}" for k, v in axes.items() if len(v) > 1)
        if random:
            what += (" x " if what else "") + f"{random['count']:,} random samples"
        raise SweepTooLargeError(
            f"the spec asks for {n:,} runs ({what}); the limit is {MAX_RUNS:,} runs per "
            "sweep: split it into several specs")
    return n


def not_huge(where: str, vals: list) -> None:
    """Refuse one list of more than :data:`MAX_RUNS` values (before it is checked).

    Raises
    ------
    SweepTooLargeError
    """
    if len(vals) > MAX_RUNS:
        raise SweepTooLargeError(f"{where}: {len(vals):,} values; the limit is {MAX_RUNS:,} "
                                 "runs per sweep")
