"""How the measurement fuzzer classifies a call: accepted, a typed error, an untyped error,
or a NaN output; and the counts and first examples of the findings."""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Callable

import numpy as np

from armservo.control.base import ServoOutput
from armservo.errors import ArmservoError

__all__ = ["non_finite", "servo_non_finite", "same_output", "Counts"]

_MAX_EXAMPLES = 8


def non_finite(x, path: str = "") -> str | None:
    """The path of the first NaN or inf in a returned value (None if all finite)."""
    if isinstance(x, np.ndarray):
        if x.dtype.kind in "fc" and not np.all(np.isfinite(x)):
            return path or "array"
        return None
    if isinstance(x, float | np.floating):
        return None if math.isfinite(x) else (path or "number")
    if isinstance(x, list | tuple):
        for k, item in enumerate(x):
            bad = non_finite(item, f"{path}[{k}]")
            if bad:
                return bad
        return None
    if isinstance(x, dict):
        for k, item in x.items():
            bad = non_finite(item, f"{path}.{k}")
            if bad:
                return bad
        return None
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        for f in dataclasses.fields(x):
            item = getattr(x, f.name)
            # the documented sentinel: the normal of a pure rotation is unobservable
            if f.name == "n" and isinstance(item, np.ndarray) and np.all(np.isnan(item)):
                continue
            bad = non_finite(item, f"{path}.{f.name}")
            if bad:
                return bad
    return None


def servo_non_finite(out: ServoOutput, has_depth: bool) -> str | None:
    fields = {"twist": out.twist, "e": out.e, "q_tilde": out.q_tilde, "p_d": out.p_d,
              "extra": out.extra}
    if has_depth:  # z_hat is NaN by design in the laws without a depth estimate
        fields["z_hat"] = out.z_hat
    return non_finite(fields)


def same_output(a: ServoOutput, b: ServoOutput) -> bool:
    """Bit-identical outputs (NaN equal to NaN)."""
    def eq(x, y) -> bool:
        if isinstance(x, dict):
            return x.keys() == y.keys() and all(eq(x[k], y[k]) for k in x)
        return np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)

    return all(eq(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))


class Counts:
    def __init__(self) -> None:
        self.cases = self.untyped = self.nan = self.poisoned = 0
        self.examples: list[str] = []
        self.outcomes: Counter = Counter()  # (call, "accepted" or the error class)

    def example(self, what: str, text: str) -> None:
        if len(self.examples) < _MAX_EXAMPLES:
            self.examples.append(f"{what}: {text}"[:200])

    def call(self, what: str, fn: Callable, *args, check=non_finite):
        """``fn(*args)`` classified; returns ``(ok, result)``."""
        try:
            out = fn(*args)
        except ArmservoError as exc:
            self.outcomes[what, type(exc).__name__] += 1
            return False, None
        except Exception as exc:  # noqa: BLE001 - what the fuzzer counts
            self.outcomes[what, "untyped " + type(exc).__name__] += 1
            self.untyped += 1
            self.example(what, f"untyped {type(exc).__name__}: {exc}")
            return False, None
        self.outcomes[what, "accepted"] += 1
        bad = check(out)
        if bad:
            self.nan += 1
            self.example(what, f"NaN or inf in {bad}")
        return True, out

