"""Smooth functions fitted to sampled signals (the desired image sequence, Remark 3 of 3.3.1).

Cubic splines through samples taken at a camera rate, evaluated with their first
derivative at any control instant. The evaluation is allocation-free: it writes
into buffers that the next call overwrites.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

from armservo.errors import InvalidMeasurementError

__all__ = ["SmoothSignal"]


class SmoothSignal:
    """A vector signal ``y(t)`` fitted with a C2 cubic spline, and its rate.

    Parameters
    ----------
    times : array_like, shape (K,)
        Strictly increasing sample times, s. One sample gives a constant signal.
    values : array_like, shape (K, C)
        Samples of the C channels.
    """

    def __init__(self, times: np.ndarray, values: np.ndarray):
        times = np.asarray(times, dtype=float).ravel()
        Y = np.asarray(values, dtype=float)
        if Y.ndim != 2 or Y.shape[0] != times.size:
            raise InvalidMeasurementError(
                f"values must be (K, C) with K = len(times), got {Y.shape}")
        if times.size > 1 and not np.all(np.diff(times) > 0):
            raise InvalidMeasurementError("sample times must increase strictly")
        if not np.all(np.isfinite(Y)):
            raise InvalidMeasurementError("samples contain NaN or inf")
        self.times = times
        K = times.size
        self._y = np.empty(Y.shape[1])
        self._yd = np.empty(Y.shape[1])
        if K == 1:
            self._const, self._coef = Y[0].copy(), None
        else:
            bc = "not-a-knot" if K >= 4 else "natural"
            spline = CubicSpline(times, Y, axis=0, bc_type=bc)
            self._coef = np.ascontiguousarray(spline.c.transpose(1, 0, 2))  # (K-1, 4, C)
            self._const = None
        steps = np.diff(times)
        # uniform frame rate: the piece is found by arithmetic, not a search
        self._h = float(steps.mean()) if K > 1 and np.ptp(steps) < 1e-9 * steps.mean() else 0.0
        self._t0, self._t_end = float(times[0]), float(times[-1])

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(y(t), y_dot(t))``; the end pieces extrapolate. Buffers are reused."""
        if self._coef is None:
            self._y[:] = self._const
            self._yd[:] = 0.0
            return self._y, self._yd
        ts = self.times
        if t <= self._t0:
            k = 0
        elif t >= self._t_end:
            k = ts.size - 2
        elif self._h > 0.0:
            k = min(int((t - self._t0) / self._h), ts.size - 2)
        else:
            k = int(np.searchsorted(ts, t, side="right")) - 1
        s = t - ts[k]
        c = self._coef[k]
        y, yd = self._y, self._yd
        np.multiply(c[0], s, out=y)  # Horner on the cubic piece and its derivative
        y += c[1]
        y *= s
        y += c[2]
        y *= s
        y += c[3]
        np.multiply(c[0], 3.0 * s, out=yd)
        yd += 2.0 * c[1]
        yd *= s
        yd += c[2]
        return y, yd
