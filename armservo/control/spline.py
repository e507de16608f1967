"""Smooth functions fitted to sampled signals (the desired image sequence, Remark 3 of 3.3.1).

Cubic splines through samples taken at a camera rate, evaluated with their first
derivative at any control instant by a compiled kernel. Outside the sampled span the
signal is held: the end value, a zero rate. The knots themselves are inside: the rate at
the first and the last knot is the spline's own (the feedforward of the first tick).
"""

from __future__ import annotations

import numpy as np

from armservo._jit import kernel
from armservo.errors import InvalidMeasurementError
from armservo.geometry.checks import as_array, as_scalar

__all__ = ["SmoothSignal", "sample_cubic", "fit_cubic"]


@kernel
def fit_cubic(x: np.ndarray, Y: np.ndarray, not_a_knot: bool) -> np.ndarray:
    """The C2 cubic spline through ``(x_k, Y_k)``, per piece ``[d, c, b, a]`` of
    ``a + b s + c s^2 + d s^3`` (``s = t - x_k``), shape (K - 1, 4, C).

    The second derivatives ``M`` solve ``h_(i-1) M_(i-1) + 2 (h_(i-1) + h_i) M_i + h_i M_(i+1)
    = 6 (d_i - d_(i-1))`` (``d_i`` the slopes of the chords), with ``M`` at the ends zero
    (natural) or the third derivative continuous at the second and the last-but-one knots
    (not-a-knot, for K >= 4), eliminated into the first and last rows; a tridiagonal solve.
    """
    K, C = Y.shape
    h = x[1:] - x[:-1]
    d = (Y[1:] - Y[:-1]) / h.reshape(K - 1, 1)
    M = np.zeros((K, C))
    n = K - 2  # interior knots 1 .. K-2
    if n > 0:
        lo, di, up = np.zeros(n), np.zeros(n), np.zeros(n)
        r = np.zeros((n, C))
        for j in range(n):
            i = j + 1
            lo[j], di[j], up[j] = h[i - 1], 2.0 * (h[i - 1] + h[i]), h[i]
            r[j] = 6.0 * (d[i] - d[i - 1])
        if not_a_knot:  # M_0 = ((h0 + h1) M_1 - h0 M_2) / h1, and its mirror at the end
            h0, h1 = h[0], h[1]
            di[0] += h0 * (h0 + h1) / h1
            up[0] -= h0 * h0 / h1
            g0, g1 = h[K - 2], h[K - 3]
            di[n - 1] += g0 * (g0 + g1) / g1
            lo[n - 1] -= g0 * g0 / g1
        for j in range(1, n):  # Thomas algorithm
            f = lo[j] / di[j - 1]
            di[j] -= f * up[j - 1]
            r[j] -= f * r[j - 1]
        M[n] = r[n - 1] / di[n - 1]
        for j in range(n - 2, -1, -1):
            M[j + 1] = (r[j] - up[j] * M[j + 2]) / di[j]
        if not_a_knot:
            M[0] = ((h[0] + h[1]) * M[1] - h[0] * M[2]) / h[1]
            M[K - 1] = ((h[K - 2] + h[K - 3]) * M[K - 2] - h[K - 2] * M[K - 3]) / h[K - 3]
    coef = np.empty((K - 1, 4, C))
    for i in range(K - 1):
        coef[i, 0] = (M[i + 1] - M[i]) / (6.0 * h[i])
        coef[i, 1] = 0.5 * M[i]
        coef[i, 2] = d[i] - h[i] * (2.0 * M[i] + M[i + 1]) / 6.0
        coef[i, 3] = Y[i]
    return coef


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

    Strictly outside ``[times[0], times[-1]]`` the end value is held with a zero rate;
    at the knots (the first and the last included) the rate is the spline's.
    """
    K = times.shape[0]
    C = coef.shape[2]
    y, yd = np.empty(C), np.zeros(C)
    if t < times[0]:
        y[:] = coef[0, 3]
        return y, yd
    if t > times[K - 1]:
        c = coef[K - 2]
        s = times[K - 1] - times[K - 2]
        y[:] = ((c[0] * s + c[1]) * s + c[2]) * s + c[3]
        return y, yd
    if t == times[K - 1]:
        k = K - 2
    elif h > 0.0:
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
        Wrong shapes or dtypes, times not increasing, NaN or inf.
    """

    def __init__(self, times: np.ndarray, values: np.ndarray):
        times = as_array(times, "sample times").ravel()
        Y = as_array(values, "samples")
        if Y.ndim != 2 or Y.shape[0] != times.size or times.size == 0:
            raise InvalidMeasurementError(
                f"values must be (K, C) with K = len(times) > 0, got {Y.shape}")
        if times.size > 1 and not np.all(np.diff(times) > 0):
            raise InvalidMeasurementError("sample times must increase strictly")
        K = times.size
        if K == 1:  # a constant: one flat piece of unit length
            self.times = np.array([times[0], times[0] + 1.0])
            self.coef = np.zeros((1, 4, Y.shape[1]))
            self.coef[0, 3] = Y[0]
        else:
            self.times = times
            self.coef = fit_cubic(times, np.ascontiguousarray(Y), K >= 4)  # (K-1, 4, C)
        steps = np.diff(self.times)
        # uniform frame rate: the piece is found by arithmetic, not a search
        self.h = float(steps.mean()) if np.ptp(steps) < 1e-9 * steps.mean() else 0.0

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(y(t), y_dot(t))``; strictly outside the sampled span the end value with a zero
        rate (the knots are inside).

        Raises
        ------
        InvalidMeasurementError
            ``t`` not a finite number.
        """
        return sample_cubic(self.times, self.coef, self.h, as_scalar(t, "time t"))
