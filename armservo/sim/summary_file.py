"""A run's ``summary.json``, written atomically, never missing once begun.

A provisional summary (``status: "running"``) is written first, padded to
:data:`SUMMARY_RESERVE` bytes (one block of the file system when less is free): when the
disk is full the final summary overwrites it in place (its essential keys if it is
larger). Non-finite numbers are written as null, their keys listed under ``nonfinite``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from armservo.errors import OutputError
from armservo.sim.files import atomic_write, describe, durable

__all__ = ["write_summary", "finite_summary", "SUMMARY_RESERVE"]

SUMMARY_RESERVE = 1 << 14
"""Bytes the provisional summary occupies, so that the final one fits in place."""


def write_summary(folder: Path, summary: dict, provisional: bool = False) -> dict:
    """Write ``folder/summary.json`` atomically; ``provisional``: padded to
    :data:`SUMMARY_RESERVE` bytes (or, when that much is not free, to one block of the
    file system). On a full disk the final summary overwrites the provisional one in
    place; if it is larger, its essential keys do.

    Non-finite numbers are written as null, their keys listed under ``nonfinite``;
    ``armservo_run: true`` marks the folder as armservo's.

    Returns
    -------
    dict
        The summary as written.

    Raises
    ------
    OutputError
        Neither way worked.
    """
    summary = finite_summary({"armservo_run": True, **summary})
    data = json.dumps(summary, indent=2, allow_nan=False).encode()
    path = folder / "summary.json"
    pads = [SUMMARY_RESERVE, _block_size(folder), 0] if provisional else [0]
    first = None
    for pad in pads:
        try:
            atomic_write(path, data + b" " * max(0, pad - len(data)))
            return summary
        except OSError as err:
            first = first or err
    if not provisional and _in_place(path, summary, data):
        return summary
    raise OutputError(f"cannot write {path}: {describe(first)}") from first


def _in_place(path: Path, summary: dict, data: bytes) -> bool:
    """Overwrite the provisional summary within its blocks: the whole summary, or, if it
    does not fit, its essential keys (``truncated: true``)."""
    try:
        size = path.stat().st_size if path.exists() else 0
    except OSError:
        return False
    if len(data) > size:
        short = {k: summary[k] for k in _ESSENTIAL if k in summary}
        data = json.dumps({**short, "truncated": True}, indent=1).encode()
    if len(data) > size:
        return False
    try:
        with open(path, "r+b") as f:
            f.write(data + b" " * (size - len(data)))
            durable(f)
        return True
    except OSError:
        return False


_ESSENTIAL = ("armservo_run", "scenario", "robot", "controller", "status", "signal", "ticks",
              "duration_s", "started", "folder", "output_error", "lost", "nonfinite")


def _block_size(folder: Path) -> int:
    try:
        return int(os.statvfs(folder).f_bsize)
    except (OSError, AttributeError):
        return 4096


def finite_summary(summary: dict) -> dict:
    """``summary`` made JSON-safe: numpy scalars and arrays as numbers and lists,
    non-finite floats as None, and the dotted keys of those under ``nonfinite``."""
    bad: list[str] = []

    def clean(x, key: str):
        if isinstance(x, np.ndarray):
            x = x.tolist()
        elif isinstance(x, np.generic):
            x = x.item()
        if isinstance(x, float):
            if math.isfinite(x):
                return x
            bad.append(key)
            return None
        if isinstance(x, dict):
            return {str(k): clean(v, f"{key}.{k}" if key else str(k)) for k, v in x.items()}
        if isinstance(x, list | tuple):
            return [clean(v, f"{key}[{i}]") for i, v in enumerate(x)]
        if x is None or isinstance(x, str | int | bool):
            return x
        return str(x)

    out = clean({k: v for k, v in summary.items() if k != "nonfinite"}, "")
    earlier = summary.get("nonfinite") or []
    bad = list(dict.fromkeys([*earlier, *bad]))
    if bad:
        out["nonfinite"] = bad
    return out
