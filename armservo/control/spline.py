"""Smooth functions fitted to sampled signals (the desired image sequence, Remark 3 of 3.3.1).

Cubic splines through samples taken at a camera rate, evaluated with their first
derivative at any control instant by a compiled kernel. Outside the sampled span the
signal is held: the end value, a zero rate.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import CubicSpline

from armservo._jit import kernel
from armservo.errors import InvalidMeasurementError

__all__ = ["SmoothSignal", "sample_cubic"]


@kernel
def sample_cubic(times: np.ndarray, coef: np.ndarray, h: float,
                 t: float) -> tuple[np.ndarray, np.ndarray]:
    """``(y(t), y_dot(t))`` of a piecewise cubic (Horner on the piece that holds ``t``).

    Parameters
    ----------
    times : (K,) knots; coef : (K - 1, 4, C), highest power first
    h : float
        The uniform knot spacing, or 0 when the spacing varies (then a search).
    t : float

    Outside ``[times[0], times[-1]]`` the end value is held with a zero rate.
    """
    K = times.shape[0]
    C = coef.shape[2]
    y, yd = np.empty(C), np.zeros(C)
    if t <= times[0]:
        y[:] = coef[0, 3]
        return y, yd
    if t >= times[K - 1]:
        c = coef[K - 2]
        s = times[K - 1] - times[K - 2]
        y[:] = ((c[0] * s + c[1]) * s + c[2]) * s + c[3]
        return y, yd
    if h > 0.0:
        k = min(int((t - times[0]) / h), K - 2)
    else:
        k = int(np.searchsorted(times, t, side="right")) - 1
    c = coef[k]
    s = t - times[k]
    y[:] = ((c[0] * s + c[1]) * s + c[2]) * s + c[3]
    yd[:] = (3.0 * c[0] * s + 2.0 * c[1]) * s + c[2]
    return y, yd


class SmoothSignal:
    """A vector signal ``y(t)`` fitted with a C2 cubic spline, and its rate.

    Parameters
    ----------
    times : array_like, shape (K,)
        Strictly increasing sample times, s. One sample gives a constant signal.
    values : array_like, shape (K, C)
        Samples of the C channels.

    Raises
    ------
    InvalidMeasurementError
        Wrong shapes, times not increasing, NaN or inf.
    """

    def __init__(self, times: np.ndarray, values: np.ndarray):
        times = np.asarray(times, dtype=float).ravel()
        Y = np.asarray(values, dtype=float)
        if Y.ndim != 2 or Y.shape[0] != times.size or times.size == 0:
            raise InvalidMeasurementError(
                f"values must be (K, C) with K = len(times) > 0, got {Y.shape}")
        if times.size > 1 and not np.all(np.diff(times) > 0):
            raise InvalidMeasurementError("sample times must increase strictly")
        if not (np.all(np.isfinite(Y)) and np.all(np.isfinite(times))):
            raise InvalidMeasurementError("samples contain NaN or inf")
        K = times.size
        if K == 1:  # a constant: one flat piece of unit length
            self.times = np.array([times[0], times[0] + 1.0])
            self.coef = np.zeros((1, 4, Y.shape[1]))
            self.coef[0, 3] = Y[0]
        else:
            bc = "not-a-knot" if K >= 4 else "natural"
            spline = CubicSpline(times, Y, axis=0, bc_type=bc)
            self.times = times
            self.coef = np.ascontiguousarray(spline.c.transpose(1, 0, 2))  # (K-1, 4, C)
        steps = np.diff(self.times)
        # uniform frame rate: the piece is found by arithmetic, not a search
        self.h = float(steps.mean()) if np.ptp(steps) < 1e-9 * steps.mean() else 0.0
        self.constant = K == 1

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(y(t), y_dot(t))``; held outside the sampled span."""
        if self.constant:
            t = -math.inf
        return sample_cubic(self.times, self.coef, self.h, t)
