"""Checks of what the robot layer's public calls are given: q, qd, a twist, dt.

Each check returns the value as a float64 array (or float) or raises
:class:`~armservo.errors.InvalidRobotInputError` (a ``ValueError``) naming what was
wrong: a string, ``None``, a ragged or non-numeric sequence, booleans, complex numbers,
a wrong shape, NaN or inf, or a magnitude beyond :data:`MAX_MAGNITUDE` (whose squares
would overflow). A float64 array of the right shape is passed through untouched (no
copy); nothing is ever written.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from armservo._jit import entry_point
from armservo.errors import InvalidRobotInputError
from armservo.geometry.linalg3 import within

__all__ = ["MAX_MAGNITUDE", "bounded", "check_dt", "check_vector", "check_start", "describe",
           "within"]

# largest |component| accepted: sums of a few squares stay finite
MAX_MAGNITUDE = 1e100
_ND, _F8 = np.ndarray, np.dtype(np.float64)


_WITHIN: list = []  # within() for float64 vectors of any layout, without type dispatch


def bounded(a: np.ndarray) -> bool:
    """:func:`within` ``MAX_MAGNITUDE`` of a float64 vector, without numba's type dispatch."""
    if not _WITHIN:
        _WITHIN.append(entry_point(within, np.zeros(4)[::2], MAX_MAGNITUDE))
    return _WITHIN[0](a, MAX_MAGNITUDE)


def describe(x: Any, limit: int = 60) -> str:
    """A short ``type: repr`` of a rejected value, for messages."""
    r = repr(x)
    r = " ".join(r.split())  # one line
    return f"{type(x).__name__} {r[:limit]}{'...' if len(r) > limit else ''}"


def _bad(what: str, expect: str, x: Any, error: type[Exception]) -> Exception:
    return error(f"{what} must be {expect}, got {describe(x)}")


def check_vector(x: Any, n: int, what: str,
                 error: type[Exception] = InvalidRobotInputError) -> np.ndarray:
    """Return ``x`` as a float64 vector of ``n`` finite numbers, or raise.

    Parameters
    ----------
    x : array-like
        The value given.
    n : int
        Its required length.
    what : str
        Its name in the message (``"q"``, ``"twist"``, ...).
    error : type
        The exception raised (an :class:`~armservo.errors.InvalidRobotInputError`).

    Returns
    -------
    numpy.ndarray
        ``x`` itself when it already is a float64 array of shape ``(n,)``, else a new
        array.

    Raises
    ------
    InvalidRobotInputError
        Not numbers, the wrong shape, NaN, inf or beyond ``MAX_MAGNITUDE``.
    """
    expect = f"{n} finite numbers (shape ({n},))"
    if type(x) is _ND and x.dtype is _F8 and x.shape == (n,):
        a = x
    else:
        if x is None or isinstance(x, str | bytes | dict | set):
            raise _bad(what, expect, x, error)
        try:
            a = np.asarray(x)
        except (TypeError, ValueError, OverflowError):  # ragged, ...
            raise _bad(what, expect, x, error) from None
        if a.dtype.kind not in "iuf":  # strings, objects, booleans, complex
            raise _bad(what, expect, x, error)
        if a.shape != (n,):
            raise error(f"{what} must have shape ({n},), got shape {a.shape}")
        a = a.astype(np.float64, copy=False)
    if not bounded(a):  # NaN, inf or huge (compiled: about 0.2 us)
        i = int(np.flatnonzero(~(np.abs(a) <= MAX_MAGNITUDE))[0])
        raise error(f"{what} must be finite numbers of magnitude at most {MAX_MAGNITUDE:g};"
                    f" {what}[{i}] = {a[i]!r}")
    return a


def check_dt(dt: Any, what: str = "dt",
             error: type[Exception] = InvalidRobotInputError) -> float:
    """Return ``dt`` as a float: a real number, finite and > 0, or raise.

    Parameters
    ----------
    dt : float
        The time step given, s.
    what : str
        Its name in the message.
    error : type
        The exception raised.

    Returns
    -------
    float

    Raises
    ------
    InvalidRobotInputError
        Not a real number (a string, a bool, an array, ...), NaN, inf or <= 0.
    """
    if isinstance(dt, bool | np.bool_) or not isinstance(dt, int | float | np.integer
                                                          | np.floating):
        raise _bad(what, "a finite number > 0 (s)", dt, error)
    x = float(dt)
    if not (math.isfinite(x) and 0.0 < x <= MAX_MAGNITUDE):
        raise _bad(what, "a finite number > 0 (s)", dt, error)
    return x


def check_start(robot, q0, name: str = "q0") -> np.ndarray:
    """``q0`` as a plant's start: nq finite numbers within the position limits (a copy).

    Raises
    ------
    InvalidRobotInputError
        Not nq finite numbers.
    JointLimitError
        Outside the position limits.
    """
    from armservo.errors import JointLimitError

    q0 = np.array(check_vector(q0, robot.nq, name), dtype=float)
    if robot.limit_violation(q0) > 0.0:
        raise JointLimitError(f"initial configuration outside the joint limits: {q0}")
    return q0
