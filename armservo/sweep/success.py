"""A sweep's success criterion: ``converged``, ``completed`` or comparisons of recorded
metrics (``final_pixel_error_px <= 1``), joined by ``and``."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from armservo.sweep.limits import SweepSpecError

__all__ = ["Success", "parse_success"]


@dataclass(frozen=True)
class Success:
    """The success criterion: ``converged``, ``completed`` (ran its whole duration) or
    comparisons of recorded metrics (``final_pixel_error_px <= 1``), joined by ``and``.
    A comparison implies ``completed``: runs that stopped, were infeasible or raised
    never succeed."""

    text: str
    terms: tuple

    @property
    def keys(self) -> tuple[str, ...]:
        """The metrics the criterion reads."""
        return tuple(t[0] for t in self.terms if len(t) == 3)

    def __call__(self, row: dict) -> bool:
        """Whether ``row`` (status and metrics) succeeded."""
        status = str(row.get("status") or "")
        done = status in ("converged", "finished")
        for t in self.terms:
            if t == ("converged",):
                ok = status == "converged"
            elif t == ("completed",):
                ok = done
            else:
                key, op, x = t
                v = row.get(key)
                ok = done and isinstance(v, int | float) and not isinstance(v, bool) \
                    and math.isfinite(v) and _OPS[op](v, x)
            if not ok:
                return False
        return True


_OPS = {"<=": lambda a, b: a <= b, "<": lambda a, b: a < b, ">=": lambda a, b: a >= b,
        ">": lambda a, b: a > b, "==": lambda a, b: a == b, "!=": lambda a, b: a != b}


def parse_success(text) -> Success:
    """A :class:`Success` from its spec text.

    Raises
    ------
    SweepSpecError
        Not ``converged``, ``completed`` or ``KEY OP NUMBER`` terms joined by ``and``.
    """
    if not isinstance(text, str) or not text.strip():
        raise SweepSpecError(f"success must be a string such as 'converged' or "
                             f"'final_pixel_error_px <= 1', got {text!r}")
    terms = []
    for part in re.split(r"\s+and\s+", text.strip()):
        m = re.fullmatch(r"([A-Za-z_]\w*)\s*(<=|>=|==|!=|<|>)\s*(\S+)", part.strip())
        if part.strip() in ("converged", "completed"):
            terms.append((part.strip(),))
            continue
        try:
            x = float(m.group(3)) if m else math.nan
        except ValueError:
            x = math.nan
        if m is None or not math.isfinite(x):
            raise SweepSpecError(
                f"success: cannot read {part.strip()!r}; give 'converged', 'completed' or "
                "'METRIC OP NUMBER' (OP one of <= < >= > == !=), joined by 'and'")
        terms.append((m.group(1), m.group(2), x))
    return Success(text.strip(), tuple(terms))
