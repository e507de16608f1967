"""Vanishing points and the rotation estimate under calibration error (Sections 6.2, 6.4).

A vanishing point is the image of a point at infinity: a direction ``d`` seen by a
camera of rotation ``R`` projects to ``p_v = A (R d) / (R d)_z``; the translation
plays no part. For four vanishing points ``d* = inf`` so the homography is the
rotation itself, ``H = R`` (6-8), and with a best-guess ``A_hat`` the homography of
the estimated normalized coordinates ``m_hat = A_hat^-1 p`` (6-1), (6-2) is

    H_hat = A~ R A~^-1 = R_hat,   A~ = A_hat^-1 A        (6-3), (6-9)

which is similar to a rotation but not a rotation. The quaternion estimate
(6-22), (6-23) is taken from it, with the sign ambiguity of the eigenvector
``u_hat`` handled by :class:`QuaternionEstimator`.
"""

from __future__ import annotations

import math

import numpy as np

from armservo.errors import (
    ConfigError,
    DecompositionError,
    DegenerateFeaturesError,
    InvalidMeasurementError,
    PointsBehindCameraError,
)
from armservo.geometry.camera import validate_intrinsics
from armservo.geometry.homography import check_features, projective_homography

__all__ = [
    "vanishing_pixels",
    "normalized_estimates",
    "projective_basis",
    "point_homography",
    "rotation_from_homography",
    "estimated_rotation",
    "homography_scale",
    "calibration_error_matrix",
    "quaternion_estimate",
    "QuaternionEstimator",
]

_TRACE_TOL = 1e-6  # tr(R_hat) may exceed [-1, 3] by this much (round-off) before raising
_COLLINEAR_TOL = 1e-9  # relative volume under which points count as collinear


def vanishing_pixels(A: np.ndarray, R: np.ndarray, directions: np.ndarray,
                     min_z: float = 1e-9) -> np.ndarray:
    """Pixels of points at infinity: ``p_v = A (R d) / (R d)_z``.

    Parameters
    ----------
    A : numpy.ndarray, shape (3, 3)
        Intrinsics (2-7).
    R : numpy.ndarray, shape (3, 3)
        Rotation that maps the frame of the directions into the camera frame (for
        directions given in F*, ``R`` is the rotation of F* relative to F).
    directions : numpy.ndarray, shape (M, 3)
        Directions ``d`` (any length).
    min_z : float
        Smallest accepted ``(R d)_z / ||d||``.

    Returns
    -------
    numpy.ndarray, shape (M, 2)

    Raises
    ------
    InvalidMeasurementError
        Wrong shape, NaN or inf, or a zero direction.
    PointsBehindCameraError
        A direction points away from the image plane (its vanishing point is not seen).
    """
    A = validate_intrinsics(A)
    d = np.asarray(directions, dtype=float)
    if d.ndim != 2 or d.shape[1] != 3 or not np.all(np.isfinite(d)):
        raise InvalidMeasurementError(f"directions must be a finite (M, 3) array, got {d.shape}")
    norms = np.linalg.norm(d, axis=1)
    if np.any(norms <= 0.0):
        raise InvalidMeasurementError("a vanishing direction has zero length")
    dc = d @ np.asarray(R, dtype=float).T
    if not np.all(dc[:, 2] > min_z * norms):
        bad = np.flatnonzero(~(dc[:, 2] > min_z * norms))
        raise PointsBehindCameraError(
            f"vanishing direction(s) {(bad + 1).tolist()} do not point in front of the camera")
    m = dc / dc[:, 2:3]
    return (m @ A.T)[:, :2]


def normalized_estimates(A_hat_inv: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Estimated normalized coordinates ``m_hat = A_hat^-1 p``, (6-1), (6-2), shape (N, 3)."""
    m = np.empty((p.shape[0], 3))
    m[:, :2] = p[:, :2]
    m[:, 2] = 1.0
    m = m @ A_hat_inv.T
    return m / m[:, 2:3]


def _basis4_list(m: list) -> list:
    """List form of :func:`projective_basis` (m: four [x, y, z] lists)."""
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2), (d0, d1, d2) = m[0], m[1], m[2], m[3]
    det = a0 * (b1 * c2 - b2 * c1) - b0 * (a1 * c2 - a2 * c1) + c0 * (a1 * b2 - a2 * b1)
    na, nb, nc = math.hypot(a0, a1, a2), math.hypot(b0, b1, b2), math.hypot(c0, c1, c2)
    if not abs(det) > _COLLINEAR_TOL * na * nb * nc:
        if not math.isfinite(det):
            raise InvalidMeasurementError("NaN or inf in the points")
        raise DegenerateFeaturesError("three of the four points are collinear")
    l1 = (d0 * (b1 * c2 - b2 * c1) - b0 * (d1 * c2 - d2 * c1) + c0 * (d1 * b2 - d2 * b1)) / det
    l2 = (a0 * (d1 * c2 - d2 * c1) - d0 * (a1 * c2 - a2 * c1) + c0 * (a1 * d2 - a2 * d1)) / det
    l3 = (a0 * (b1 * d2 - b2 * d1) - b0 * (a1 * d2 - a2 * d1) + d0 * (a1 * b2 - a2 * b1)) / det
    if min(abs(l1) * na, abs(l2) * nb, abs(l3) * nc) <= _COLLINEAR_TOL * math.hypot(d0, d1, d2):
        if not math.isfinite(l1 + l2 + l3):
            raise InvalidMeasurementError("NaN or inf in the points")
        raise DegenerateFeaturesError("the fourth point is collinear with two others")
    return [[l1 * a0, l2 * b0, l3 * c0], [l1 * a1, l2 * b1, l3 * c1], [l1 * a2, l2 * b2, l3 * c2]]


def projective_basis(m: np.ndarray) -> np.ndarray:
    """``B = [l1 m1, l2 m2, l3 m3]`` with ``[m1 m2 m3] l = m4``: the projective basis map.

    ``B`` maps the standard projective basis onto four points (rows of ``m``,
    shape (4, 3)), so the homography of four correspondences is
    ``B(m_cur) B(m_ref)^-1``.

    Raises
    ------
    DegenerateFeaturesError
        Three of the four points are collinear (or two coincide).
    """
    return np.array(_basis4_list(np.asarray(m, dtype=float)[:4].tolist()))


def _matmul(a: list, b: list) -> list:
    """3x3 product of nested lists."""
    b0, b1, b2 = b
    return [[r[0] * b0[0] + r[1] * b1[0] + r[2] * b2[0], r[0] * b0[1] + r[1] * b1[1] + r[2] * b2[1],
             r[0] * b0[2] + r[1] * b1[2] + r[2] * b2[2]] for r in a]


def _det(a: list) -> float:
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    return a00 * (a11 * a22 - a12 * a21) - a01 * (a10 * a22 - a12 * a20) \
        + a02 * (a10 * a21 - a11 * a20)


def _adjugate(a: list) -> list:
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    return [[a11 * a22 - a12 * a21, a02 * a21 - a01 * a22, a01 * a12 - a02 * a11],
            [a12 * a20 - a10 * a22, a00 * a22 - a02 * a20, a02 * a10 - a00 * a12],
            [a10 * a21 - a11 * a20, a01 * a20 - a00 * a21, a00 * a11 - a01 * a10]]


def _normalized_list(Ai: tuple, flat: list, start: int, count: int) -> list:
    """``m_hat = A_hat^-1 p`` (6-1) for ``count`` pixels of a flat [u0, v0, u1, ...] list.

    ``Ai = (u0, v0, a12, a11, a22)`` of the upper triangular ``A_hat``.
    """
    u0, v0, a12, a11, a22 = Ai
    out = []
    for k in range(start, start + count):
        y = (flat[2 * k + 1] - v0) / a22
        out.append([(flat[2 * k] - u0 - a12 * y) / a11, y, 1.0])
    return out


def point_homography(m_ref: np.ndarray, m_cur: np.ndarray,
                     ref_basis_inv: np.ndarray | None = None) -> np.ndarray:
    """Homography ``M`` (any scale) with ``m_cur ~ M m_ref``, (6-4).

    Exact from four points (projective basis), normalized DLT from more.

    Parameters
    ----------
    m_ref, m_cur : numpy.ndarray, shape (N, 3)
        Normalized coordinates (third component 1).
    ref_basis_inv : numpy.ndarray, optional
        Cached ``inv(projective_basis(m_ref))`` for N = 4.

    Raises
    ------
    DegenerateFeaturesError
        Collinear points.
    """
    if m_ref.shape[0] == 4:
        C = np.linalg.inv(projective_basis(m_ref)) if ref_basis_inv is None else ref_basis_inv
        return projective_basis(m_cur) @ C  # exact for four points
    return projective_homography(m_ref[:, :2], m_cur[:, :2], check=False)


def _rotation_from_homography_list(H: list) -> list:
    """List form of :func:`rotation_from_homography`."""
    h33 = H[2][2]
    scale = max(abs(x) for row in H for x in row)
    if not math.isfinite(sum(abs(x) for row in H for x in row)):
        raise DecompositionError("vanishing-point homography contains NaN or inf")
    if scale == 0.0:
        raise DecompositionError("vanishing-point homography is zero")
    if abs(h33) > 1e-9 * scale:
        f = 1.0 / h33  # (6-10): H_n = H_hat / H_hat33
    else:  # H33 = 0: (6-12) holds for any normalization; use the largest entry
        f = 1.0 / scale
    Hn = [[x * f for x in row] for row in H]
    det = _det(Hn)
    big = max(abs(x) for row in Hn for x in row)
    if not abs(det) > 1e-12 * big ** 3:
        raise DecompositionError("singular vanishing-point homography")
    c = 1.0 / (math.copysign(abs(det) ** (1.0 / 3.0), det))  # real cube root
    return [[x * c for x in row] for row in Hn]  # (6-13): det(H_hat) = 1 (6-11)


def rotation_from_homography(H: np.ndarray) -> np.ndarray:
    """Scale a vanishing-point homography so that ``det = 1``: ``R_hat``, (6-10)-(6-13).

    Parameters
    ----------
    H : numpy.ndarray, shape (3, 3)
        ``H_hat`` up to scale (and sign).

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        ``R_hat = H_n / det(H_n)^(1/3)`` (6-13), ``H_n = H / H_33`` (6-10).

    Raises
    ------
    DecompositionError
        Wrong shape, NaN, or a singular homography.
    """
    H = np.asarray(H, dtype=float)
    if H.shape != (3, 3):
        raise DecompositionError(f"vanishing-point homography must be 3x3, got {H.shape}")
    return np.array(_rotation_from_homography_list(H.tolist()))


def estimated_rotation(p_v_ref: np.ndarray, p_v_cur: np.ndarray, A_hat: np.ndarray,
                       check: bool = True) -> np.ndarray:
    """``R_hat = A~ R A~^-1`` from vanishing-point pixels and the best-guess ``A_hat``.

    (6-1), (6-2) give ``m_hat``; the homography of the four (or more) vanishing
    points is ``H_hat = R_hat`` (6-9), scaled by (6-10)-(6-13).

    Parameters
    ----------
    p_v_ref, p_v_cur : numpy.ndarray, shape (M, 2), M >= 4
        Desired and current vanishing-point pixels.
    A_hat : numpy.ndarray, shape (3, 3)
        Best-guess intrinsics.
    check : bool
        Validate the pixels (count, NaN, duplicates, collinearity).

    Raises
    ------
    InvalidMeasurementError, InsufficientFeaturesError, DegenerateFeaturesError,
    DecompositionError
    """
    if check:
        p_v_ref = check_features(p_v_ref, "desired vanishing points")
        p_v_cur = check_features(p_v_cur, "current vanishing points")
        if p_v_ref.shape != p_v_cur.shape:
            raise InvalidMeasurementError(
                f"vanishing point sets differ in size: {p_v_ref.shape[0]} vs {p_v_cur.shape[0]}")
    A_hat_inv = np.linalg.inv(validate_intrinsics(A_hat))
    m_ref = normalized_estimates(A_hat_inv, p_v_ref)  # (6-2)
    m_cur = normalized_estimates(A_hat_inv, p_v_cur)  # (6-1)
    return rotation_from_homography(point_homography(m_ref, m_cur))  # (6-4), (6-9)


def _homography_scale_list(M: list, R_hat: list) -> float:
    """List form of :func:`homography_scale` (``det R_hat = 1``, so its inverse is its adjugate)."""
    N = _matmul(_adjugate(R_hat), M)
    (n00, n01, n02), (n10, n11, n12), (n20, n21, n22) = N
    s1 = n00 + n11 + n22
    s2 = (n00 * n11 - n01 * n10) + (n00 * n22 - n02 * n20) + (n11 * n22 - n12 * n21)
    s3 = _det(N)
    if not math.isfinite(s1 + s2 + s3):
        raise DecompositionError("feature homography contains NaN or inf")
    # eigenvalues (mu, mu, nu): s1 = 2 mu + nu, s2 = mu^2 + 2 mu nu, s3 = mu^2 nu, so
    # 3 mu^2 - 2 s1 mu + s2 = 0 (discriminant (mu - nu)^2); the root with s3 decides
    disc = s1 * s1 - 3.0 * s2
    size = abs(s1) + math.sqrt(abs(s2)) + abs(s3) ** (1.0 / 3.0)
    if disc < -1e-8 * size * size:
        raise DecompositionError(
            "feature and vanishing-point homographies are inconsistent (no double eigenvalue)")
    r = math.sqrt(max(disc, 0.0))
    best, res = 0.0, math.inf
    for mu in ((s1 + r) / 3.0, (s1 - r) / 3.0):
        e = abs(mu * mu * (s1 - 2.0 * mu) - s3)
        if e < res:
            best, res = mu, e
    if not abs(best) > 1e-12 * size:
        raise DecompositionError("singular feature homography")
    if res > 1e-6 * size ** 3:
        raise DecompositionError(
            "feature and vanishing-point homographies are inconsistent (no double eigenvalue)")
    return 1.0 / best


def homography_scale(M: np.ndarray, R_hat: np.ndarray) -> float:
    """The scale ``lambda`` with ``lambda M = R_hat + x_hat n_hat^T``, (6-6).

    ``R_hat^-1 (lambda M) = I + a n_hat^T`` has the eigenvalue 1 twice (on the
    plane ``n_hat^T w = 0``), so ``1/lambda`` is the double eigenvalue ``mu`` of
    ``N = R_hat^-1 M``: the root of ``3 mu^2 - 2 tr(N) mu + s2(N) = 0`` that agrees
    with ``det N = mu^2 (tr N - 2 mu)``. This is the rank-one condition that
    Appendix E (E-3) solves element-wise, in a form that divides by no entry of
    ``G_n``. Near ``x_f = 0`` the two roots merge and ``lambda`` is accurate to
    about 1e-8 relative.

    Parameters
    ----------
    M : numpy.ndarray, shape (3, 3)
        Feature-point homography of the estimated coordinates, any scale and sign.
    R_hat : numpy.ndarray, shape (3, 3)
        Estimated rotation from the vanishing points, ``det = 1`` (6-13).

    Raises
    ------
    DecompositionError
        If ``R_hat^-1 M`` has no double eigenvalue (inconsistent inputs) or is singular.
    """
    M = np.asarray(M, dtype=float)
    R_hat = np.asarray(R_hat, dtype=float)
    if M.shape != (3, 3) or R_hat.shape != (3, 3):
        raise DecompositionError("homographies must be 3x3")
    d = float(np.linalg.det(R_hat))
    if not abs(d - 1.0) < 1e-6:
        raise DecompositionError(f"R_hat must have det 1 (6-11), got {d:.9g}")
    return _homography_scale_list(M.tolist(), R_hat.tolist())


def calibration_error_matrix(A_hat: np.ndarray, A: np.ndarray) -> np.ndarray:
    """``A~ = A_hat^-1 A`` of (6-3) (for checks: it needs the true ``A``)."""
    return np.linalg.solve(validate_intrinsics(A_hat), validate_intrinsics(A))


def _axis_and_trace(r: list, trace_tol: float) -> tuple[list, float, float]:
    """Unit null vector of ``R_hat - I`` (up to sign), ``q0_hat`` and ``sin(theta_hat/2)``.

    ``3 - tr(R_hat)`` of (6-23) is evaluated as the sum of the principal 2x2 minors
    of ``R_hat - I`` (equal for any matrix similar to a rotation: both are
    ``2 - 2 cos theta``), which keeps its relative accuracy near ``theta = 0``.
    """
    tr = r[0][0] + r[1][1] + r[2][2]
    if not math.isfinite(tr) or not all(math.isfinite(x) for row in r for x in row):
        raise InvalidMeasurementError("R_hat contains NaN or inf")
    if tr > 3.0 + trace_tol or tr < -1.0 - trace_tol:
        raise DecompositionError(
            f"tr(R_hat) = {tr:.9g} outside [-1, 3]: R_hat is not similar to a rotation")
    q0 = 0.5 * math.sqrt(max(1.0 + tr, 0.0))  # (6-22)
    a = [r[0][0] - 1.0, r[0][1], r[0][2]]
    b = [r[1][0], r[1][1] - 1.0, r[1][2]]
    c = [r[2][0], r[2][1], r[2][2] - 1.0]
    s2 = (a[0] * b[1] - a[1] * b[0]) + (a[0] * c[2] - a[2] * c[0]) + (b[1] * c[2] - b[2] * c[1])
    s = 0.5 * math.sqrt(min(max(s2, 0.0), 4.0))  # (6-23): sin(theta/2) = sqrt(3 - tr)/2
    # the null vector of a rank-2 matrix is the cross product of two independent rows
    best, best_n = None, 0.0
    for x, y in ((a, b), (a, c), (b, c)):
        v = [x[1] * y[2] - x[2] * y[1], x[2] * y[0] - x[0] * y[2], x[0] * y[1] - x[1] * y[0]]
        n = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
        if n > best_n:
            best, best_n = v, n
    if best is None or best_n == 0.0:
        return [], q0, 0.0  # R_hat = I: no axis, q_v_hat = 0
    n = math.sqrt(best_n)
    return [best[0] / n, best[1] / n, best[2] / n], q0, s


def _reference_sign(r: list, u: list) -> float:
    """Sign of ``u`` that agrees with the skew part of ``R_hat`` (as (6-21) does for R).

    For ``A~ = I`` this gives the true ``q_v``; for a calibration error it gives the
    branch ``q_v_hat = gamma A~ q_v`` of (6-40) while ``A~`` is near I.
    """
    w = (r[1][2] - r[2][1], r[2][0] - r[0][2], r[0][1] - r[1][0])
    d = u[0] * w[0] + u[1] * w[1] + u[2] * w[2]
    if abs(d) > 1e-12:
        return 1.0 if d > 0.0 else -1.0
    k = max(range(3), key=lambda i: abs(u[i]))  # q0 = 0 (180 deg): a fixed convention
    return 1.0 if u[k] > 0.0 else -1.0


def quaternion_estimate(R_hat: np.ndarray, sign: int = 1,
                        trace_tol: float = _TRACE_TOL) -> np.ndarray:
    """The quaternion estimate (6-22), (6-23) of one ``R_hat``, without memory.

    ``sign = +1`` takes ``u_hat`` along the skew part of ``R_hat`` (the (6-40) branch
    for moderate calibration error), ``-1`` the opposite one. Over a trajectory use
    :class:`QuaternionEstimator`, which keeps ``u_hat`` continuous.

    Returns
    -------
    numpy.ndarray, shape (4,)
        ``(q0_hat, q_v_hat)``; ``q0_hat^2 + ||q_v_hat||^2 = 1``.
    """
    if sign not in (1, -1):
        raise ConfigError(f"quaternion sign must be +1 or -1, got {sign!r}")
    R_hat = np.asarray(R_hat, dtype=float)
    if R_hat.shape != (3, 3):
        raise InvalidMeasurementError(f"R_hat must be 3x3, got {R_hat.shape}")
    r = R_hat.tolist()
    u, q0, s = _axis_and_trace(r, trace_tol)
    if not u or s == 0.0:
        return np.array([q0, 0.0, 0.0, 0.0])
    k = sign * _reference_sign(r, u) * s
    return np.array([q0, k * u[0], k * u[1], k * u[2]])  # (6-23)


class QuaternionEstimator:
    """Quaternion estimate (6-22), (6-23) with the sign of ``u_hat`` chosen once.

    The first ``R_hat`` that is not the identity fixes the sign of ``u_hat`` from
    ``sign`` (see :func:`quaternion_estimate`); every later ``u_hat`` is the one
    closest to the previous (continuity), as Section 6.4.1 prescribes: "once the
    initial sign of u_hat is chosen, the same sign can be used".

    Parameters
    ----------
    sign : int
        +1 or -1, the choice of Figures 6-2 and 6-3.
    trace_tol : float
        Tolerance on ``tr(R_hat)`` outside ``[-1, 3]`` (round-off) before raising.

    Attributes
    ----------
    axis : numpy.ndarray or None
        The signed ``u_hat`` of the last update (None before the sign is chosen).
    """

    def __init__(self, sign: int = 1, trace_tol: float = _TRACE_TOL):
        if sign not in (1, -1):
            raise ConfigError(f"quaternion sign must be +1 or -1, got {sign!r}")
        self.sign = int(sign)
        self.trace_tol = float(trace_tol)
        self._u: list | None = None

    @property
    def axis(self) -> np.ndarray | None:
        """Signed ``u_hat`` of the last update."""
        return None if self._u is None else np.array(self._u)

    def reset(self) -> None:
        """Forget the sign: the next update chooses it again from ``sign``."""
        self._u = None

    def update(self, R_hat: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """The estimate ``(q0_hat, q_v_hat)`` of this ``R_hat``, (6-22), (6-23).

        Parameters
        ----------
        R_hat : numpy.ndarray or nested list, shape (3, 3)
        out : numpy.ndarray, shape (4,), optional

        Raises
        ------
        DecompositionError
            ``tr(R_hat)`` outside ``[-1, 3]``: ``R_hat`` is not similar to a rotation.
        InvalidMeasurementError
            NaN in ``R_hat``, or a wrong shape.
        """
        r = R_hat.tolist() if isinstance(R_hat, np.ndarray) else R_hat
        if len(r) != 3 or any(len(row) != 3 for row in r):
            raise InvalidMeasurementError("R_hat must be 3x3")
        q = np.empty(4) if out is None else out
        q[0], q[1], q[2], q[3] = self.update_list(r)
        return q

    def update_list(self, r: list) -> tuple[float, float, float, float]:
        """:meth:`update` on a nested-list ``R_hat`` (the controller's hot path)."""
        u, q0, s = _axis_and_trace(r, self.trace_tol)
        if not u:  # R_hat = I: the sign stays unchosen (or as chosen)
            return q0, 0.0, 0.0, 0.0
        if self._u is None:  # first non-trivial R_hat: the sign is chosen once
            k = self.sign * _reference_sign(r, u)
        else:  # continuity of u_hat with the previous tick
            p = self._u
            k = 1.0 if u[0] * p[0] + u[1] * p[1] + u[2] * p[2] >= 0.0 else -1.0
        u = [k * u[0], k * u[1], k * u[2]]
        self._u = u
        return q0, s * u[0], s * u[1], s * u[2]  # (6-22), (6-23)
