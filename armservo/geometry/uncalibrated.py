"""Geometry of an uncalibrated camera with vanishing points (Section 7.2, Appendix E).

Nothing here uses the intrinsic matrix ``A``: everything comes from pixels.

* The rotation ``R_bar = A R A^-1`` (7-8) from four (or more) vanishing points, which
  are points at infinity (``d* = inf``, so ``H = R``, (7-6)):
  ``p_vj = alpha_vj R_bar p_vj*`` (7-7), scaled by ``det(R_bar) = 1`` (7-10)-(7-12).
* The measurable quaternion ``(q_bar0, q_bar_v)`` of ``R_bar``, (7-16), (7-17), with
  the sign of the eigenvector chosen so that ``q_bar_v = gamma A q_v``, ``gamma > 0``
  (7-18), where ``q`` is the quaternion (2-15) of ``R``.
* The depth ratios ``alpha_i = z_i*/z_i`` of the feature points, Appendix E: the scale
  ``g33`` of the pixel homography ``G = R_bar + x_h n^T`` (E-1)-(E-3) is the one that
  makes ``G - R_bar`` of rank one.

Convention (Section 2.1): ``R`` is the rotation of F* relative to F, a point is
``m_bar = R m_bar* + x_f``, pixels are ``p = A m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from armservo.errors import (
    DecompositionError,
    DegenerateFeaturesError,
    InsufficientFeaturesError,
    InvalidMeasurementError,
)
from armservo.geometry.homography import check_features

__all__ = [
    "project_directions",
    "rotation_bar_from_vanishing_points",
    "measurable_quaternion",
    "uncalibrated_homography",
    "UncalibratedMeasurement",
    "UncalibratedReconstructor",
    "homography_dlt",
]

_TRACE_TOL = 1e-6  # how far tr(R_bar) may leave [-1, 3] by round-off
_AREA_TOL = 1e-9  # smallest triangle area of 4 normalized points (no 3 collinear)


# --- small float kernels (the control tick runs at 1 kHz) --------------------------------
def _normalize(p: list) -> tuple[list, float, float, float]:
    # Hartley: centroid to the origin, mean distance sqrt(2)
    n = len(p)
    cx = cy = 0.0
    for a, b in p:
        cx += a
        cy += b
    cx /= n
    cy /= n
    d = 0.0
    for a, b in p:
        d += math.sqrt((a - cx) * (a - cx) + (b - cy) * (b - cy))
    d /= n
    if not d > 0.0:
        if not math.isfinite(d):
            raise InvalidMeasurementError("NaN or inf in the pixels")
        raise DegenerateFeaturesError("all points coincide")
    if not math.isfinite(d):
        raise InvalidMeasurementError("NaN or inf in the pixels")
    s = 1.4142135623730951 / d
    return [((a - cx) * s, (b - cy) * s) for a, b in p], s, cx, cy


def _basis(q: list) -> list:
    # the matrix mapping e1, e2, e3, (1, 1, 1) to the 4 points (homogeneous)
    (x1, y1), (x2, y2), (x3, y3), (x4, y4) = q
    d = (x2 - x1) * (y3 - y1) - (y2 - y1) * (x3 - x1)  # twice the triangle areas
    l1 = (x2 - x4) * (y3 - y4) - (y2 - y4) * (x3 - x4)
    l2 = (x4 - x1) * (y3 - y1) - (y4 - y1) * (x3 - x1)
    l3 = (x2 - x1) * (y4 - y1) - (y2 - y1) * (x4 - x1)
    if min(abs(d), abs(l1), abs(l2), abs(l3)) <= _AREA_TOL:
        raise DegenerateFeaturesError("three of the four points are collinear")
    l1, l2, l3 = l1 / d, l2 / d, l3 / d  # Cramer: [q1 q2 q3] l = q4
    return [[l1 * x1, l2 * x2, l3 * x3], [l1 * y1, l2 * y2, l3 * y3], [l1, l2, l3]]


def _adj3(m: list) -> list:
    (a, b, c), (d, e, f), (g, h, i) = m
    return [[e * i - f * h, c * h - b * i, b * f - c * e],
            [f * g - d * i, a * i - c * g, c * d - a * f],
            [d * h - e * g, b * g - a * h, a * e - b * d]]


def _det3(m: list) -> float:
    (a, b, c), (d, e, f), (g, h, i) = m
    return a * (e * i - f * h) + b * (f * g - d * i) + c * (d * h - e * g)


def _mul3(x: list, y: list) -> list:
    (x0, x1, x2) = x
    (y00, y01, y02), (y10, y11, y12), (y20, y21, y22) = y
    return [[r[0] * y00 + r[1] * y10 + r[2] * y20, r[0] * y01 + r[1] * y11 + r[2] * y21,
             r[0] * y02 + r[1] * y12 + r[2] * y22] for r in (x0, x1, x2)]


class _HomographyToReference:
    """``p ~ G p_ref`` for a fixed reference set; the reference's part is precomputed.

    Four points: exact, through the projective bases of both (Hartley-normalized)
    point sets. More points: the normalized DLT solved by SVD (least squares).
    """

    def __init__(self, p_ref: np.ndarray):
        pts = p_ref.tolist()
        self.n = len(pts)
        x, s, cx, cy = _normalize(pts)
        Tx = [[s, 0.0, -s * cx], [0.0, s, -s * cy], [0.0, 0.0, 1.0]]
        if self.n == 4:
            B = _basis(x)
            self._ref = _mul3([[v / _det3(B) for v in r] for r in _adj3(B)], Tx)  # B^-1 Tx
        else:
            self._x, self._Tx = x, Tx

    def __call__(self, p: list) -> list:
        if len(p) != self.n:
            raise InvalidMeasurementError(f"expected {self.n} points, got {len(p)}")
        y, s, dx, dy = _normalize(p)
        Tyi = [[1.0 / s, 0.0, dx], [0.0, 1.0 / s, dy], [0.0, 0.0, 1.0]]
        if self.n == 4:
            return _mul3(Tyi, _mul3(_basis(y), self._ref))
        x = np.array(self._x)
        ya = np.array(y)
        M = np.zeros((2 * self.n, 9))
        M[0::2, 0:2] = x
        M[0::2, 2] = 1.0
        M[0::2, 6:8] = -ya[:, :1] * x
        M[0::2, 8] = -ya[:, 0]
        M[1::2, 3:5] = x
        M[1::2, 5] = 1.0
        M[1::2, 6:8] = -ya[:, 1:2] * x
        M[1::2, 8] = -ya[:, 1]
        _, sv, Vt = np.linalg.svd(M)
        if sv[7] <= 1e-12 * sv[0]:
            raise DegenerateFeaturesError("the DLT system is rank deficient: degenerate points")
        return _mul3(Tyi, _mul3(Vt[8].reshape(3, 3).tolist(), self._Tx))


def _check_pair(p_ref: np.ndarray, p_cur: np.ndarray) -> None:
    if p_ref.shape != p_cur.shape or p_ref.ndim != 2 or p_ref.shape[1] != 2:
        raise InvalidMeasurementError(
            f"point sets must both be (N, 2), got {p_ref.shape} and {p_cur.shape}")
    if p_ref.shape[0] < 4:
        raise InsufficientFeaturesError(f"a homography needs 4 points, got {p_ref.shape[0]}")


def homography_dlt(p_ref: np.ndarray, p_cur: np.ndarray) -> np.ndarray:
    """Projective homography ``G`` with ``p_cur ~ G p_ref``, up to scale.

    Four points: the exact solution through the projective bases of both images (in
    Hartley-normalized coordinates; accurate to round-off). More points: the
    normalized DLT solved by SVD (least squares).

    Parameters
    ----------
    p_ref, p_cur : numpy.ndarray, shape (N, 2), N >= 4

    Returns
    -------
    numpy.ndarray, shape (3, 3)

    Raises
    ------
    InvalidMeasurementError, InsufficientFeaturesError, DegenerateFeaturesError
    """
    p_ref = np.asarray(p_ref, dtype=float)
    p_cur = np.asarray(p_cur, dtype=float)
    _check_pair(p_ref, p_cur)
    return np.array(_HomographyToReference(p_ref)(p_cur.tolist()))


def _rbar(Rn: list) -> list:
    det = _det3(Rn)
    if not math.isfinite(det) or abs(det) < 1e-300:
        raise DecompositionError("singular vanishing-point homography")
    k = 1.0 / math.copysign(abs(det) ** (1.0 / 3.0), det)
    Rb = [[v * k for v in r] for r in Rn]  # (7-11), (7-12)
    tr = Rb[0][0] + Rb[1][1] + Rb[2][2]
    if not (-1.0 - _TRACE_TOL <= tr <= 3.0 + _TRACE_TOL):
        raise DecompositionError(
            f"tr(R_bar) = {tr:.6g} outside [-1, 3]: the vanishing points are not related "
            "by a rotation (7-8)")
    return Rb


def _qbar(Rb: list) -> tuple[float, float, float, float]:
    (r11, r12, r13), (r21, r22, r23), (r31, r32, r33) = Rb
    tr = r11 + r22 + r33
    if not math.isfinite(tr):
        raise InvalidMeasurementError("R_bar contains NaN or inf")
    # adjugate of M = R_bar - I: 4 (A q_v)(A^-T q_v)^T, trace 4 ||q_v||^2 = 3 - tr(R_bar)
    m11, m22, m33 = r11 - 1.0, r22 - 1.0, r33 - 1.0
    c1 = (m22 * m33 - r23 * r32, r23 * r31 - r21 * m33, r21 * r32 - m22 * r31)
    c2 = (r13 * r32 - r12 * m33, m11 * m33 - r13 * r31, r12 * r31 - m11 * r32)
    c3 = (r12 * r23 - r13 * m22, r13 * r21 - m11 * r23, m11 * m22 - r12 * r21)
    q0 = 0.5 * math.sqrt(max(0.0, 1.0 + tr))  # (7-16)
    s = 0.5 * math.sqrt(max(0.0, c1[0] + c2[1] + c3[2]))  # ||q_bar_v||, (7-17)
    c = max((c1, c2, c3), key=lambda a: a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    n = math.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
    if s == 0.0 or n == 0.0:  # R_bar = I: no rotation
        return 1.0, 0.0, 0.0, 0.0
    u1, u2, u3 = c[0] / n, c[1] / n, c[2] / n
    # sign: (e_k x R_bar e_k) . u_bar must be negative; use the largest of the three
    d1 = r21 * u3 - r31 * u2  # e1 x R_bar e1 = (0, -r31, r21)
    d2 = r32 * u1 - r12 * u3  # e2 x R_bar e2 = (r32, 0, -r12)
    d3 = r13 * u2 - r23 * u1  # e3 x R_bar e3 = (-r23, r13, 0)
    if max((d1, d2, d3), key=abs) > 0.0:
        u1, u2, u3 = -u1, -u2, -u3
    k = 1.0 / math.sqrt(q0 * q0 + s * s)  # unit norm despite round-off
    return q0 * k, s * k * u1, s * k * u2, s * k * u3  # (7-16), (7-17)


def _inverse_g33(Rb: list, Gn: list) -> float:
    # W = R_bar^-1 G_n ~ (I + a n^T) / g33: eigenvalues lam, lam, mu with lam = 1/g33.
    # From c1 = tr W = 2 lam + mu and c1^2 - 3 c2 = (lam - mu)^2 (computed without
    # cancellation): lam = (c1 +- |lam - mu|) / 3; the right sign makes W - lam I rank one.
    W = _mul3(_adj3(Rb), Gn)  # det(R_bar) = 1: R_bar^-1 = adj(R_bar)
    (w11, w12, w13), (w21, w22, w23), (w31, w32, w33) = W
    c1 = w11 + w22 + w33
    D = 0.5 * ((w11 - w22) ** 2 + (w11 - w33) ** 2 + (w22 - w33) ** 2) \
        + 3.0 * (w12 * w21 + w13 * w31 + w23 * w32)
    s = math.sqrt(D) if D > 0.0 else 0.0
    if not math.isfinite(c1 + s):
        raise InvalidMeasurementError("NaN or inf in the homography")
    best, lam = math.inf, 0.0
    for cand in ((c1 + s) / 3.0, (c1 - s) / 3.0):
        N = [[w11 - cand, w12, w13], [w21, w22 - cand, w23], [w31, w32, w33 - cand]]
        r = sum(v * v for row in _adj3(N) for v in row)  # zero for rank one
        if r < best:
            best, lam = r, cand
        if s == 0.0:
            break
    if lam == 0.0:
        raise DecompositionError("the feature homography is singular")
    return lam


def project_directions(A: np.ndarray, R: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Pixels of vanishing points: directions ``d_j`` of F* seen from F, ``p ~ A R d``.

    Used by the simulator only (it needs ``A``).

    Parameters
    ----------
    A : numpy.ndarray, shape (3, 3)
    R : numpy.ndarray, shape (3, 3)
        Rotation of F* relative to F (identity for the reference image).
    directions : numpy.ndarray, shape (M, 3)
        Directions in F*, e.g. the normalized coordinates printed in Section 7.5.

    Returns
    -------
    numpy.ndarray, shape (M, 2)

    Raises
    ------
    InvalidMeasurementError
        A direction maps to the line at infinity of the image or behind the camera.
    """
    q = np.asarray(directions, float) @ (np.asarray(A, float) @ np.asarray(R, float)).T
    if not np.all(q[:, 2] > 0.0):
        raise InvalidMeasurementError("a vanishing direction points behind the camera")
    return q[:, :2] / q[:, 2:]


def rotation_bar_from_vanishing_points(p_v_star: np.ndarray, p_v: np.ndarray) -> np.ndarray:
    """``R_bar = A R A^-1`` from vanishing points, (7-7)-(7-12).

    The twelve linear equations (7-7) of four vanishing points determine ``R_bar`` up
    to scale. They are solved here by :func:`homography_dlt` (the text normalizes by
    ``R_bar_33`` instead, (7-9), which fails when that element is zero; the solution
    is the same), then the scale is fixed by ``det(R_bar) = 1``, (7-11), (7-12).

    Parameters
    ----------
    p_v_star, p_v : numpy.ndarray, shape (M, 2), M >= 4
        Pixels of the vanishing points in the reference and the current image.

    Returns
    -------
    numpy.ndarray, shape (3, 3)

    Raises
    ------
    InsufficientFeaturesError, DegenerateFeaturesError, InvalidMeasurementError
        Fewer than 4 vanishing points, or 3 of them collinear (the directions of 3 are
        coplanar), or NaN.
    DecompositionError
        The result is not similar to a rotation (inconsistent vanishing points).
    """
    p_v_star = np.asarray(p_v_star, dtype=float)
    p_v = np.asarray(p_v, dtype=float)
    _check_pair(p_v_star, p_v)
    Rn = _HomographyToReference(p_v_star)(p_v.tolist())  # (7-7), (7-9): up to scale
    return np.array(_rbar(Rn))  # (7-11), (7-12)


def measurable_quaternion(R_bar: np.ndarray) -> np.ndarray:
    """The measurable quaternion ``(q_bar0, q_bar_v)`` of ``R_bar``, (7-16), (7-17).

    ``q_bar0 = sqrt(1 + tr R_bar) / 2`` and ``q_bar_v = u_bar sqrt(3 - tr R_bar) / 2``
    with ``u_bar`` the unit eigenvector of ``R_bar`` for the eigenvalue 1. Both come
    from the adjugate of ``R_bar - I``, which equals ``4 (A q_v)(A^-T q_v)^T``: its
    columns are parallel to the eigenvector and its trace is
    ``4 ||q_v||^2 = 3 - tr R_bar`` (without the cancellation of ``3 - tr`` near the
    identity). The sign of ``u_bar`` is fixed without ``A``: for any ``y``,
    ``(y x R_bar y) . u_bar`` has the sign of ``(x x R x) . q_v = -sin(theta)
    |x_perp|^2 <= 0`` (``x = A^-1 y``, ``det A > 0``, (2-15)). Then ``q_bar0 = q0`` and
    ``q_bar_v = gamma A q_v`` with ``gamma > 0``, (7-18), for the quaternion ``q`` of
    ``R`` with ``q0 >= 0``.

    Parameters
    ----------
    R_bar : numpy.ndarray, shape (3, 3)

    Returns
    -------
    numpy.ndarray, shape (4,)
    """
    return np.array(_qbar(np.asarray(R_bar, dtype=float).tolist()))


def uncalibrated_homography(p_star: np.ndarray, p: np.ndarray, R_bar: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray]:
    """The pixel homography ``G`` with its scale, and the depth ratios, Appendix E.

    ``p_i = alpha_i G p_i*`` with ``G = g33 G_n = R_bar + x_h n^T`` (E-1)-(E-3). The
    four features give ``G_n`` (E-2); ``g33`` is the scale for which ``g33 G_n - R_bar``
    has rank one, which (E-4)-(E-8) solve through ``mu1, mu2, x1, x4``. Here the same
    condition is solved without dividing by elements of ``n``: ``W = R_bar^-1 G_n`` is
    similar to ``(I + a n^T) / g33`` (``a = R^T x_f / d*``), whose eigenvalues are
    ``1/g33`` (twice) and ``(1 + n^T a) / g33``; ``1/g33`` is found in closed form
    (see ``_inverse_g33``). Then ``alpha_i = 1 / (G p_i*)_3`` (E-2).

    Parameters
    ----------
    p_star, p : numpy.ndarray, shape (N, 2), N >= 4
        Reference and current pixels of the coplanar feature points.
    R_bar : numpy.ndarray, shape (3, 3)
        From :func:`rotation_bar_from_vanishing_points`.

    Returns
    -------
    G : numpy.ndarray, shape (3, 3)
    alpha : numpy.ndarray, shape (N,)

    Raises
    ------
    DecompositionError
        ``det(R_bar) != 1``, or a depth ratio is not positive (the features contradict
        ``R_bar``, or the homography maps a point behind the camera).
    DegenerateFeaturesError, InsufficientFeaturesError, InvalidMeasurementError
        From the homography estimate.
    """
    p_star = np.asarray(p_star, dtype=float)
    p = np.asarray(p, dtype=float)
    _check_pair(p_star, p)
    Rb = np.asarray(R_bar, dtype=float).tolist()
    det = _det3(Rb)
    if not abs(det - 1.0) <= 1e-6:
        raise DecompositionError(f"R_bar must have det(R_bar) = 1 (7-10), got {det:.6g}")
    G, alpha = _homography_and_alpha(_HomographyToReference(p_star), p_star.tolist(),
                                     p.tolist(), Rb)
    return np.array(G), np.array(alpha)


def _homography_and_alpha(hom: _HomographyToReference, p_star: list, p: list, Rb: list
                          ) -> tuple[list, list]:
    Gn = hom(p)  # (E-2), any scale
    k = 1.0 / _inverse_g33(Rb, Gn)
    G = [[v * k for v in r] for r in Gn]  # (E-3): G = g33 G_n
    g31, g32, g33 = G[2]
    z = [g31 * a + g32 * b + g33 for a, b in p_star]  # (G p_i*)_3
    if not min(z) > 0.0:
        raise DecompositionError(
            "non-positive depth ratio: the features and the vanishing points disagree")
    return G, [1.0 / x for x in z]  # (E-2): alpha_i


@dataclass(frozen=True)
class UncalibratedMeasurement:
    """What one image gives without calibration.

    Attributes
    ----------
    R_bar : numpy.ndarray, shape (3, 3)
        ``A R A^-1`` (7-8).
    q_bar : numpy.ndarray, shape (4,)
        Measurable quaternion (7-16), (7-17).
    G : numpy.ndarray, shape (3, 3)
        Pixel homography of the features with its scale (E-3).
    alpha : numpy.ndarray, shape (N,)
        Depth ratios ``z_i*/z_i`` (E-2).
    """

    R_bar: np.ndarray
    q_bar: np.ndarray
    G: np.ndarray
    alpha: np.ndarray


class UncalibratedReconstructor:
    """Measurements of Section 7.2 from an image of N features and M vanishing points.

    Parameters
    ----------
    p_star : numpy.ndarray, shape (N + M, 2)
        Reference (desired) image: feature pixels then vanishing-point pixels.
    n_features : int
        N (>= 4); the remaining M (>= 4) rows are vanishing points.

    Raises
    ------
    InsufficientFeaturesError, DegenerateFeaturesError, InvalidMeasurementError
        Bad reference image.
    """

    def __init__(self, p_star: np.ndarray, n_features: int):
        p_star = np.asarray(p_star, dtype=float)
        if p_star.ndim != 2 or p_star.shape[1] != 2:
            raise InvalidMeasurementError(f"p_star must be (N + M, 2), got {p_star.shape}")
        self.n = int(n_features)
        self.p_star_f = check_features(p_star[: self.n], "reference features")
        self.p_star_v = check_features(p_star[self.n:], "reference vanishing points")
        self.p_star = p_star
        self._hf = _HomographyToReference(self.p_star_f)
        self._hv = _HomographyToReference(self.p_star_v)
        self._pf = self.p_star_f.tolist()

    def measure(self, p: np.ndarray) -> UncalibratedMeasurement:
        """``R_bar``, ``q_bar`` and ``alpha_i`` of the current image.

        Parameters
        ----------
        p : numpy.ndarray, shape (N + M, 2)
            Current pixels, features then vanishing points (as the loop delivers them).

        Raises
        ------
        InvalidMeasurementError, DegenerateFeaturesError, DecompositionError
        """
        if p.shape != self.p_star.shape:
            raise InvalidMeasurementError(
                f"expected {self.p_star.shape} pixels (features then vanishing points), "
                f"got {p.shape}")
        rows = p.tolist()
        Rb = _rbar(self._hv(rows[self.n:]))  # (7-7)-(7-12)
        qb = _qbar(Rb)  # (7-16), (7-17)
        G, alpha = _homography_and_alpha(self._hf, self._pf, rows[: self.n], Rb)  # App. E
        return UncalibratedMeasurement(np.array(Rb), np.array(qb), np.array(G),
                                       np.array(alpha))
