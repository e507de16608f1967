"""Vanishing points: the rotation they give, and its quaternion (Chapters 6 and 7).

A vanishing point is the image of a point at infinity: a direction ``d`` seen by a
camera of rotation ``R`` projects to ``p_v ~ A R d``; the translation plays no part.
For four (or more) vanishing points ``d* = inf``, so their homography is the rotation
itself, ``H = R`` (6-8), seen through the intrinsics:

- with a best guess ``A_hat`` and ``m_hat = A_hat^-1 p`` (6-1), (6-2):
  ``R_hat = A~ R A~^-1``, ``A~ = A_hat^-1 A`` (6-9);
- without calibration, on pixels: ``R_bar = A R A^-1`` (7-8), the case ``A_hat = I``.

Both are fixed in scale by ``det = 1``, (6-10)-(6-13) and (7-9)-(7-12)
(:func:`vanishing_rotation_6_13`). A matrix similar to a rotation has the quaternion
(6-22), (6-23) / (7-16), (7-17): ``q0 = sqrt(1 + tr) / 2`` and ``qv = u sqrt(3 - tr) / 2``
with ``u`` its unit eigenvector for the eigenvalue 1, up to a sign that each chapter
fixes its own way (:func:`similar_rotation_axis`).

The feature homography of the same image has a scale that the rotation fixes: ``W =
R^-1 M`` has a double eigenvalue ``mu`` (the plane directions), ``lambda = 1/mu``,
(6-6) and Appendix E (:func:`double_eigenvalue`).
"""

from __future__ import annotations

import math

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo.errors import (
    ConfigError,
    DecompositionError,
    InvalidMeasurementError,
    PointsBehindCameraError,
)
from armservo.geometry.camera import (
    as_matrix3,
    as_pixels,
    as_points,
    as_scalar,
    validate_intrinsics,
)
from armservo.geometry.homography import check_features
from armservo.geometry.linalg3 import adjugate, all_finite, det3, dot
from armservo.geometry.projective import ReferenceHomography, _homogeneous, homogeneous

__all__ = [
    "TRACE_TOL",
    "RANK_ONE_TOL",
    "vanishing_pixels",
    "normalized_estimates",
    "vanishing_rotation_6_13",
    "similar_rotation_axis",
    "skew_part_sign",
    "double_eigenvalue",
    "rotation_from_homography",
    "estimated_rotation",
    "VanishingRotation",
    "point_homography",
    "homography_scale",
    "calibration_error_matrix",
    "quaternion_estimate",
    "QuaternionEstimator",
]

TRACE_TOL = 5e-2
"""``tr(R_hat)`` may leave ``[-1, 3]`` by this much before ``R_hat`` counts as not similar
to a rotation: measured vanishing points put ``tr`` a little above 3 near convergence
(3.0006 at 1 px of noise); ``q0`` is then clamped to 1."""

RANK_ONE_TOL = 2e-2
"""``W - mu I`` must be of rank one to this relative tolerance (``|adj(W - mu I)| <=
RANK_ONE_TOL |W|^2``), else the feature and vanishing-point homographies disagree. Loose
on purpose: measured pixels make ``W`` only nearly similar to ``(I + a n^T) mu`` (at
1e-6, 1e-4 px of pixel noise already stopped Chapter 6 and 1e-5 px Chapter 7); a matrix
with three distinct eigenvalues such as diag(1, 2, 3) is 0.08 away."""


def vanishing_pixels(A: np.ndarray, R: np.ndarray, directions: np.ndarray,
                     min_z: float = 1e-9) -> np.ndarray:
    """Pixels of points at infinity: ``p_v = A (R d) / (R d)_z`` (simulator only).

    Raises
    ------
    InvalidMeasurementError
        Wrong shape, NaN or inf, or a zero direction.
    PointsBehindCameraError
        A direction points away from the image plane.
    """
    A = validate_intrinsics(A)
    d = as_points(directions, 3, "directions")
    min_z = as_scalar(min_z, "min_z")
    norms = np.linalg.norm(d, axis=1)
    if np.any(norms <= 0.0):
        raise InvalidMeasurementError("a vanishing direction has zero length")
    dc = d @ as_matrix3(R, "rotation").T
    if not np.all(dc[:, 2] > min_z * norms):
        bad = np.flatnonzero(~(dc[:, 2] > min_z * norms))
        raise PointsBehindCameraError(
            f"vanishing direction(s) {(bad + 1).tolist()} do not point in front of the camera")
    return ((dc / dc[:, 2:3]) @ A.T)[:, :2]


def normalized_estimates(A_hat_inv: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Estimated normalized coordinates ``m_hat = A_hat^-1 p``, (6-1), (6-2), shape (N, 3).

    Raises
    ------
    InvalidMeasurementError
        Malformed ``A_hat_inv`` or pixels (:func:`~armservo.geometry.camera.as_pixels`), or
        a pixel that ``A_hat_inv`` maps to infinity.
    """
    m = homogeneous(p) @ as_matrix3(A_hat_inv, "A_hat^-1").T
    if not np.all(m[:, 2] != 0.0):
        raise InvalidMeasurementError("A_hat^-1 maps a pixel to infinity")
    return m / m[:, 2:3]


def _normalized_estimates(A_hat_inv: np.ndarray, p: np.ndarray) -> np.ndarray:
    """:func:`normalized_estimates` of checked pixels and an ``A_hat^-1`` of (2-7) (its last
    row ``(0, 0, 1)``)."""
    m = _homogeneous(p) @ A_hat_inv.T
    return m / m[:, 2:3]


# --- kernels -------------------------------------------------------------------------
@kernel
def vanishing_rotation_6_13(H: np.ndarray) -> tuple[int, np.ndarray]:
    """``H_n = H / H33`` (6-10), ``R_hat = H_n / det(H_n)^(1/3)`` (6-13): ``det R_hat = 1``
    (6-11); the same scaling is (7-9)-(7-12). When ``H33`` vanishes the largest entry
    normalizes instead (the cube root fixes any scale)."""
    if not all_finite(H):
        return st.NONFINITE, H
    big = np.abs(H).max()
    if big == 0.0:
        return st.SINGULAR, H
    h33 = H[2, 2]
    Hn = H / h33 if abs(h33) > 1e-9 * big else H / big  # (6-10)
    d = det3(Hn)
    if not abs(d) > 1e-12 * np.abs(Hn).max() ** 3:
        return st.SINGULAR, Hn
    return st.OK, Hn / math.copysign(abs(d) ** (1.0 / 3.0), d)  # (6-13)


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
    u = np.zeros(3)
    if not all_finite(Rs):
        return st.NONFINITE, 1.0, 0.0, u
    tr = Rs[0, 0] + Rs[1, 1] + Rs[2, 2]
    if tr > 3.0 + TRACE_TOL or tr < -1.0 - TRACE_TOL:
        return st.NOT_ROTATION, 1.0, 0.0, u
    q0 = 0.5 * math.sqrt(min(max(1.0 + tr, 0.0), 4.0))  # (6-22), (7-16)
    C = adjugate(Rs - np.eye(3))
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
    w = np.array((Rs[1, 2] - Rs[2, 1], Rs[2, 0] - Rs[0, 2], Rs[0, 1] - Rs[1, 0]))
    d = dot(u, w)
    if abs(d) > 1e-12:
        return 1.0 if d > 0.0 else -1.0
    k = int(np.argmax(np.abs(u)))
    return 1.0 if u[k] > 0.0 else -1.0


@kernel
def double_eigenvalue(W: np.ndarray) -> tuple[int, float]:
    """The double eigenvalue ``mu`` of ``W``, similar to ``(I + a n^T) mu``, (6-6), (E-3).

    With ``c1 = tr W = 2 mu + nu`` and ``D = c1^2 - 3 c2 = (mu - nu)^2`` (evaluated
    without cancellation), ``mu = (c1 +- sqrt(D)) / 3``: the root that leaves ``W - mu I``
    of rank one (:data:`RANK_ONE_TOL`).

    Returns
    -------
    status : int
        ``OK``, ``NONFINITE``, ``SINGULAR`` (``mu = 0``) or ``INCONSISTENT``.
    mu : float
    """
    if not all_finite(W):
        return st.NONFINITE, 0.0
    c1 = W[0, 0] + W[1, 1] + W[2, 2]
    D = 0.5 * ((W[0, 0] - W[1, 1]) ** 2 + (W[0, 0] - W[2, 2]) ** 2 + (W[1, 1] - W[2, 2]) ** 2) \
        + 3.0 * (W[0, 1] * W[1, 0] + W[0, 2] * W[2, 0] + W[1, 2] * W[2, 1])
    size2 = np.sum(W * W)
    if D < -RANK_ONE_TOL * size2:  # complex roots beyond measurement noise
        return st.INCONSISTENT, 0.0
    r = math.sqrt(max(D, 0.0))
    best, mu = np.inf, 0.0
    for sgn in (1.0, -1.0):
        cand = (c1 + sgn * r) / 3.0
        res = math.sqrt(np.sum(adjugate(W - cand * np.eye(3)) ** 2))  # 0 for rank one
        if res < best:
            best, mu = res, cand
    if not abs(mu) > 1e-12 * math.sqrt(size2):
        return st.SINGULAR, mu
    if best > RANK_ONE_TOL * size2:
        return st.INCONSISTENT, mu
    return st.OK, mu


# --- wrappers --------------------------------------------------------------------------
def rotation_from_homography(H: np.ndarray) -> np.ndarray:
    """``R_hat`` of a vanishing-point homography (any scale and sign), (6-10)-(6-13).

    Raises
    ------
    InvalidMeasurementError
        Wrong shape or dtype, NaN, inf or out of range
        (:data:`~armservo.geometry.camera.MATRIX_LIMIT`).
    DecompositionError
        A zero or singular homography.
    """
    return _rotation_from_homography(as_matrix3(H, "vanishing-point homography"))


def _rotation_from_homography(H: np.ndarray) -> np.ndarray:
    """:func:`rotation_from_homography` of a checked homography."""
    status, R = vanishing_rotation_6_13(H)
    st.raise_for(status, "vanishing-point homography")
    return R


class VanishingRotation:
    """``R_hat`` (or ``R_bar``) of the current vanishing points against the desired ones.

    Parameters
    ----------
    p_v_star : numpy.ndarray, shape (M, 2), M >= 4
        Desired (reference) vanishing-point pixels.
    A_hat : numpy.ndarray, optional
        Best-guess intrinsics: ``R_hat = A~ R A~^-1`` (6-9). None: on pixels,
        ``R_bar = A R A^-1`` (7-8).

    Raises
    ------
    GeometryError
        Bad or degenerate reference vanishing points.
    """

    def __init__(self, p_v_star: np.ndarray, A_hat: np.ndarray | None = None):
        self.p_v_star = check_features(p_v_star, "desired vanishing points")
        self.A_hat_inv = np.eye(3) if A_hat is None else np.linalg.inv(validate_intrinsics(A_hat))
        self.reference = ReferenceHomography(self.estimates(self.p_v_star), True,
                                             "desired vanishing points")

    def estimates(self, p: np.ndarray) -> np.ndarray:
        """``m_hat = A_hat^-1 p`` (6-1) (pixels themselves when uncalibrated)."""
        return normalized_estimates(self.A_hat_inv, p)

    def __call__(self, p_v: np.ndarray) -> np.ndarray:
        """``R_hat`` of the current vanishing-point pixels, (6-4), (6-9)-(6-13).

        Raises
        ------
        InvalidMeasurementError
            Malformed pixels, or a number other than the reference's.
        DegenerateFeaturesError, DecompositionError
        """
        return self.rotation(as_pixels(p_v, "current vanishing points",
                                       rows=self.p_v_star.shape[0]))

    def rotation(self, p_v: np.ndarray) -> np.ndarray:
        """:meth:`__call__` of pixels already converted (a contiguous (M, 2) float array of
        finite numbers, M that of the reference): the per-tick path of the laws."""
        m = _normalized_estimates(self.A_hat_inv, p_v)
        H = self.reference.homography(m, "current vanishing points")
        return _rotation_from_homography(H)


def estimated_rotation(p_v_ref: np.ndarray, p_v_cur: np.ndarray, A_hat: np.ndarray,
                       check: bool = True) -> np.ndarray:
    """``R_hat = A~ R A~^-1`` from vanishing-point pixels and the best-guess ``A_hat``.

    Raises
    ------
    InvalidMeasurementError, InsufficientFeaturesError, DegenerateFeaturesError,
    DecompositionError
    """
    p_v_cur = check_features(p_v_cur, "current vanishing points") if check \
        else as_pixels(p_v_cur, "current vanishing points")
    return VanishingRotation(p_v_ref, A_hat)(p_v_cur)


def point_homography(m_ref: np.ndarray, m_cur: np.ndarray) -> np.ndarray:
    """Homography ``M`` (any scale) with ``m_cur ~ M m_ref``, (6-4).

    Raises
    ------
    InvalidMeasurementError, InsufficientFeaturesError, DegenerateFeaturesError
    """
    return ReferenceHomography(m_ref, True)(m_cur)


def homography_scale(M: np.ndarray, R_hat: np.ndarray) -> float:
    """The scale ``lambda`` with ``lambda M = R_hat + x_hat n_hat^T``, (6-6).

    ``R_hat^-1 (lambda M) = I + a n_hat^T`` has the eigenvalue 1 twice, so ``1/lambda``
    is the double eigenvalue of ``R_hat^-1 M`` (:func:`double_eigenvalue`).

    Raises
    ------
    InvalidMeasurementError
        ``M`` or ``R_hat`` not a finite 3x3 matrix.
    DecompositionError
        ``det R_hat != 1``, or ``R_hat^-1 M`` has no double eigenvalue or is singular.
    """
    M = as_matrix3(M, "feature homography")
    R_hat = as_matrix3(R_hat, "R_hat")
    return _homography_scale(M, R_hat)


def _homography_scale(M: np.ndarray, R_hat: np.ndarray) -> float:
    """:func:`homography_scale` of checked matrices."""
    d = float(np.linalg.det(R_hat))
    if not abs(d - 1.0) < 1e-6:
        raise DecompositionError(f"R_hat must have det 1 (6-11), got {d:.9g}")
    status, mu = double_eigenvalue(adjugate(R_hat) @ M)  # det R_hat = 1: R_hat^-1 = adj
    st.raise_for(status, "feature homography")
    return 1.0 / mu


def calibration_error_matrix(A_hat: np.ndarray, A: np.ndarray) -> np.ndarray:
    """``A~ = A_hat^-1 A`` of (6-3) (for checks: it needs the true ``A``)."""
    return np.linalg.solve(validate_intrinsics(A_hat), validate_intrinsics(A))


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
    st.raise_for(status, "R_hat", "tr(R_hat) outside [-1, 3]: R_hat is not similar to a "
                                  "rotation" if status == st.NOT_ROTATION else "")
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
        st.raise_for(status, "R_hat", "tr(R_hat) outside [-1, 3]: R_hat is not similar to a "
                                      "rotation" if status == st.NOT_ROTATION else "")
        self.u[:] = u
        if out is None:
            return q
        out[:] = q
        return out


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
    q = np.zeros(4)
    q[0] = q0
    if status != st.OK or s == 0.0:  # R_hat = I: the sign stays as chosen (or unchosen)
        return status, q, u_prev.copy()
    if not (u_prev[0] != 0.0 or u_prev[1] != 0.0 or u_prev[2] != 0.0):
        k = sign * skew_part_sign(R_hat, u)  # first non-trivial R_hat: chosen once
    else:
        k = 1.0 if dot(u, u_prev) >= 0.0 else -1.0  # continuity of u_hat
    u = k * u
    q[1:] = s * u
    return st.OK, q, u
