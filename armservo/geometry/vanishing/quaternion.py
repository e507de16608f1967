"""The quaternion of a matrix similar to a rotation, (6-22), (6-23) / (7-16), (7-17):
``q0 = sqrt(1 + tr) / 2`` and ``qv = u sqrt(3 - tr) / 2`` with ``u`` its unit eigenvector
for the eigenvalue 1, up to a sign that each chapter fixes its own way."""

from __future__ import annotations

import math

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo._values import eye3, quat, vec3, vec3_of, vec4
from armservo.errors import ConfigError
from armservo.geometry.checks import as_matrix3
from armservo.geometry.linalg3 import adjugate, all_finite, dot

__all__ = ["TRACE_TOL", "similar_rotation_axis", "skew_part_sign", "estimate_6_23",
           "raise_for_estimate", "quaternion_estimate", "QuaternionEstimator"]


TRACE_TOL = 5e-2
"""``tr(R_hat)`` may leave ``[-1, 3]`` by this much before ``R_hat`` counts as not similar
to a rotation: measured vanishing points put ``tr`` a little above 3 near convergence
(3.0006 at 1 px of noise); ``q0`` is then clamped to 1."""


@kernel
def similar_rotation_axis(Rs: np.ndarray) -> tuple[int, float, float, np.ndarray]:
    """``q0``, ``|qv|`` and the unit axis ``u`` (up to sign) of a matrix similar to a
    rotation, (6-22), (6-23) and (7-16), (7-17).

    ``q0 = sqrt(1 + tr) / 2``; ``|qv| = sqrt(3 - tr) / 2`` with ``3 - tr`` evaluated as the
    trace of ``adj(Rs - I)`` (the same ``2 - 2 cos theta`` for any matrix similar to a
    rotation, without cancellation near the identity); ``u`` is the largest column of
    ``adj(Rs - I)``, whose columns span its null vector.

    Returns
    -------
    status : int
        ``OK``, ``NONFINITE`` or ``NOT_ROTATION`` (trace outside ``[-1, 3]`` by more
        than :data:`TRACE_TOL`).
    q0, s : float
    u : numpy.ndarray, shape (3,)
        Zeros when ``Rs = I`` (no axis).
    """
    u = vec3(0.0, 0.0, 0.0)
    if not all_finite(Rs):
        return st.NONFINITE, 1.0, 0.0, u
    tr = Rs[0, 0] + Rs[1, 1] + Rs[2, 2]
    if tr > 3.0 + TRACE_TOL or tr < -1.0 - TRACE_TOL:
        return st.NOT_ROTATION, 1.0, 0.0, u
    q0 = 0.5 * math.sqrt(min(max(1.0 + tr, 0.0), 4.0))  # (6-22), (7-16)
    C = adjugate(Rs - eye3())
    s = 0.5 * math.sqrt(min(max(C[0, 0] + C[1, 1] + C[2, 2], 0.0), 4.0))  # (6-23), (7-17)
    best, bn = -1, 0.0
    for k in range(3):
        nk = dot(C[:, k], C[:, k])
        if nk > bn:
            best, bn = k, nk
    if best < 0 or s == 0.0:
        return st.OK, q0, 0.0, u
    u = C[:, best] / math.sqrt(bn)
    return st.OK, q0, s, u


@kernel
def skew_part_sign(Rs: np.ndarray, u: np.ndarray) -> float:
    """The sign of ``u`` that agrees with the skew part of ``Rs``, as (6-21) does for a
    rotation (``R - R^T = -4 q0 [qv]x`` by (2-15)); at 180 deg, a fixed convention."""
    w = vec3(Rs[1, 2] - Rs[2, 1], Rs[2, 0] - Rs[0, 2], Rs[0, 1] - Rs[1, 0])
    d = dot(u, w)
    if abs(d) > 1e-12:
        return 1.0 if d > 0.0 else -1.0
    k = 0  # np.argmax(np.abs(u))
    for j in range(1, 3):
        if abs(u[j]) > abs(u[k]):
            k = j
    return 1.0 if u[k] > 0.0 else -1.0


def quaternion_estimate(R_hat: np.ndarray, sign: int = 1,
                        trace_tol: float = TRACE_TOL) -> np.ndarray:
    """The quaternion estimate (6-22), (6-23) of one ``R_hat``, without memory.

    ``sign = +1`` takes ``u_hat`` along the skew part of ``R_hat`` (the (6-40) branch for
    moderate calibration error), ``-1`` the opposite one. Over a trajectory use
    :class:`QuaternionEstimator`, which keeps ``u_hat`` continuous.

    Raises
    ------
    DecompositionError
        ``tr(R_hat)`` outside ``[-1, 3]``.
    InvalidMeasurementError
        ``R_hat`` not a finite 3x3 matrix.
    ConfigError
        ``sign`` not +1 or -1.
    """
    sign = _sign(sign)
    R_hat = as_matrix3(R_hat, "R_hat")
    status, q0, s, u = similar_rotation_axis(R_hat)
    raise_for_estimate(status)
    if s == 0.0:
        return np.array([q0, 0.0, 0.0, 0.0])
    k = sign * skew_part_sign(R_hat, u) * s
    return np.concatenate(([q0], k * u))  # (6-23)


class QuaternionEstimator:
    """Quaternion estimate (6-22), (6-23) with the sign of ``u_hat`` chosen once.

    The first ``R_hat`` that is not the identity fixes the sign from ``sign`` (see
    :func:`quaternion_estimate`); every later ``u_hat`` is the one closest to the
    previous, as Section 6.4.1 prescribes ("once the initial sign of u_hat is chosen,
    the same sign can be used").

    Parameters
    ----------
    sign : int
        +1 or -1, the choice of Figures 6-2 and 6-3.
    """

    def __init__(self, sign: int = 1, trace_tol: float = TRACE_TOL):
        self.sign = _sign(sign)
        self.u = np.zeros(3)  # the signed u_hat of the last update; zeros: not chosen

    @property
    def axis(self) -> np.ndarray | None:
        """Signed ``u_hat`` of the last update (None before the sign is chosen)."""
        return None if not self.u.any() else self.u.copy()

    def reset(self) -> None:
        """Forget the sign: the next update chooses it again from ``sign``."""
        self.u[:] = 0.0

    def state(self) -> np.ndarray:
        """The signed ``u_hat`` (zeros: not chosen)."""
        return self.u.copy()

    def restore(self, state: np.ndarray) -> None:
        """Undo the updates since :meth:`state`."""
        self.u[:] = state

    def update(self, R_hat: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """The estimate ``(q0_hat, q_v_hat)`` of this ``R_hat``, (6-22), (6-23).

        Raises
        ------
        DecompositionError
            ``tr(R_hat)`` outside ``[-1, 3]``.
        InvalidMeasurementError
            NaN, inf, or a wrong shape or dtype.
        """
        R_hat = as_matrix3(R_hat, "R_hat")
        status, q, u = estimate_6_23(R_hat, self.sign, self.u)
        raise_for_estimate(status)
        self.u[:] = u
        if out is None:
            return q
        out[:] = q
        return out


def raise_for_estimate(status: int) -> None:
    """The typed error of a :func:`similar_rotation_axis` or :func:`estimate_6_23` status
    (nothing for ``OK``).

    Raises
    ------
    DecompositionError
        ``tr(R_hat)`` outside ``[-1, 3]``.
    InvalidMeasurementError
        NaN or inf in ``R_hat``.
    """
    st.raise_for(status, "R_hat", "tr(R_hat) outside [-1, 3]: R_hat is not similar to a "
                                  "rotation" if status == st.NOT_ROTATION else "")


def _sign(sign) -> int:
    """+1 or -1 (an integer or an integral float, not a boolean), else ConfigError."""
    if isinstance(sign, bool | np.bool_) or not isinstance(sign, int | float | np.integer
                                                             | np.floating) \
            or sign not in (1, -1):
        raise ConfigError(f"quaternion sign must be +1 or -1, got {sign!r}")
    return int(sign)


@kernel
def estimate_6_23(R_hat: np.ndarray, sign: int, u_prev: np.ndarray):
    """``q_hat`` of (6-22), (6-23) with the sign chosen once (``u_prev = 0``: not yet),
    then kept by continuity with ``u_prev``. Returns ``(status, q_hat, u_hat)``."""
    status, q0, s, u = similar_rotation_axis(R_hat)
    if status != st.OK or s == 0.0:  # R_hat = I: the sign stays as chosen (or unchosen)
        return status, vec4(q0, 0.0, 0.0, 0.0), vec3_of(u_prev)
    if not (u_prev[0] != 0.0 or u_prev[1] != 0.0 or u_prev[2] != 0.0):
        k = sign * skew_part_sign(R_hat, u)  # first non-trivial R_hat: chosen once
    else:
        k = 1.0 if dot(u, u_prev) >= 0.0 else -1.0  # continuity of u_hat
    u = k * u
    return st.OK, quat(q0, s * u), u
