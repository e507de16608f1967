"""Homographies of point correspondences: the 4-point projective basis and the DLT.

Points are rows of homogeneous 3-vectors: normalized coordinates ``m = (x, y, 1)``,
pixels ``(u, v, 1)`` or unit rays of a catadioptric camera. A homography ``H`` maps a
reference set onto a current set up to scale, ``x_i ~ H x_i*``.

- Four points: exact, ``H = B(x) B(x*)^-1`` with the projective basis ``B`` (the matrix
  that maps ``e1, e2, e3`` and ``(1, 1, 1)`` onto the four points).
- More: the DLT, ``x_i x (H x_i*) = 0`` stacked and solved for its null vector, on
  Hartley-normalized points when the rows are affine (third element 1).

Tolerances: :data:`COLLINEAR_TOL` (the basis) and :data:`RANK_TOL` (the DLT).
"""

from __future__ import annotations

import math

import numpy as np

from armservo._jit import kernel
from armservo._values import eye3, mat3, mat3_of, vec3
from armservo.geometry.checks import as_pixels, as_points
from armservo.geometry.linalg3 import adjugate, all_finite, det3, dot, mm, mv, rows_mv
from armservo.status import DEGENERATE, NONFINITE, OK

__all__ = ["COLLINEAR_TOL", "RANK_TOL", "projective_basis", "hartley_transform", "dlt",
           "point_homography", "reference_basis", "homography_to_reference",
           "ReferenceHomography", "homogeneous"]

COLLINEAR_TOL = 1e-9
"""Four points are degenerate when three of them are collinear: ``|det[x1 x2 x3]| <=
COLLINEAR_TOL |x1| |x2| |x3|``, or when the fourth lies on a line through two of the
others (a coefficient ``|l_k x_k| <= COLLINEAR_TOL |x4|`` of ``x4 = sum l_k x_k``)."""

RANK_TOL = 1e-6
"""The DLT system ``M h = 0`` is rank deficient when its second smallest singular value is
at most ``RANK_TOL`` times its largest (a second null vector: degenerate points)."""


@kernel
def projective_basis(x: np.ndarray) -> tuple[int, np.ndarray]:
    """``B = [l1 x1, l2 x2, l3 x3]`` with ``[x1 x2 x3] l = x4``, from the first four rows.

    Returns
    -------
    status : int
        ``OK``, ``NONFINITE`` or ``DEGENERATE`` (see :data:`COLLINEAR_TOL`).
    B : numpy.ndarray, shape (3, 3)
    """
    X = mat3_of(x).T  # columns x1, x2, x3
    Z = 0.0 * eye3()
    if not all_finite(x[:4]):
        return NONFINITE, Z
    n = vec3(math.sqrt(dot(x[0], x[0])), math.sqrt(dot(x[1], x[1])),
             math.sqrt(dot(x[2], x[2])))
    d = det3(X)
    if not abs(d) > COLLINEAR_TOL * n[0] * n[1] * n[2]:
        return DEGENERATE, Z
    l = mv(adjugate(X), x[3]) / d  # Cramer's rule
    n4 = math.sqrt(dot(x[3], x[3]))
    for k in range(3):
        if not abs(l[k]) * n[k] > COLLINEAR_TOL * n4:
            return DEGENERATE, Z
    return OK, mat3(X[0] * l, X[1] * l, X[2] * l)  # column k: l_k x_k


@kernel
def hartley_transform(x: np.ndarray) -> np.ndarray:
    """``T`` moving affine points (rows ``(x, y, 1)``) to their centroid at the origin and
    a mean distance ``sqrt(2)`` (Hartley's normalization); the identity if they coincide."""
    n = x.shape[0]
    cx, cy = 0.0, 0.0
    for i in range(n):
        cx, cy = cx + x[i, 0], cy + x[i, 1]
    cx, cy = cx / n, cy / n
    d = 0.0
    for i in range(n):
        d += math.hypot(x[i, 0] - cx, x[i, 1] - cy)
    d /= n
    s = math.sqrt(2.0) / d if d > 0.0 else 1.0
    return mat3(vec3(s, 0.0, -s * cx), vec3(0.0, s, -s * cy), vec3(0.0, 0.0, 1.0))


@kernel
def dlt(x_ref: np.ndarray, x_cur: np.ndarray) -> tuple[int, np.ndarray]:
    """``H`` with ``x_cur x (H x_ref) = 0`` for every row, in the least-squares sense.

    Three equations per pair (two independent), ``M h = 0`` with ``h`` the rows of
    ``H``; ``h`` is the right singular vector of the smallest singular value of ``M``
    (not an eigenvector of ``M^T M``, which squares the condition number).

    Returns
    -------
    status : int
        ``OK``, ``NONFINITE`` or ``DEGENERATE`` (see :data:`RANK_TOL`).
    H : numpy.ndarray, shape (3, 3)
        ``||H||_F = 1``.
    """
    n = x_ref.shape[0]
    if not (all_finite(x_ref) and all_finite(x_cur)):
        return NONFINITE, 0.0 * eye3()
    M = np.zeros((3 * n, 9))
    for i in range(n):
        r, a = x_ref[i], x_cur[i]  # [a]x (I kron r^T) h = 0
        M[3 * i, 3:6] = -a[2] * r
        M[3 * i, 6:9] = a[1] * r
        M[3 * i + 1, 0:3] = a[2] * r
        M[3 * i + 1, 6:9] = -a[0] * r
        M[3 * i + 2, 0:3] = -a[1] * r
        M[3 * i + 2, 3:6] = a[0] * r
    _, sv, Vt = np.linalg.svd(M, False)  # descending
    if not sv[7] > RANK_TOL * sv[0]:
        return DEGENERATE, 0.0 * eye3()
    h = Vt[8]
    return OK, mat3(vec3(h[0], h[1], h[2]), vec3(h[3], h[4], h[5]), vec3(h[6], h[7], h[8]))


@kernel
def point_homography(x_ref: np.ndarray, x_cur: np.ndarray,
                     affine: bool) -> tuple[int, np.ndarray]:
    """``H`` with ``x_cur ~ H x_ref``: exact from four points, the DLT from more.

    ``affine`` rows ``(x, y, 1)`` are Hartley-normalized first (both sets); rays are used
    as given.

    Returns
    -------
    status : int
    H : numpy.ndarray, shape (3, 3)
        Any scale.
    """
    T_ref, T_cur = eye3(), eye3()
    if affine:
        T_ref, T_cur = hartley_transform(x_ref), hartley_transform(x_cur)
    a, b = rows_mv(T_ref, x_ref), rows_mv(T_cur, x_cur)
    if x_ref.shape[0] == 4:
        s1, B_ref = projective_basis(a)
        s2, B_cur = projective_basis(b)
        if s1 != OK:
            return s1, B_ref
        if s2 != OK:
            return s2, B_cur
        Hn = mm(B_cur, adjugate(B_ref))  # B(x) B(x*)^-1 up to scale
    else:
        s, Hn = dlt(a, b)
        if s != OK:
            return s, Hn
    return OK, mm(mm(adjugate(T_cur), Hn), T_ref)  # T_cur^-1 Hn T_ref up to scale


@kernel
def reference_basis(x_ref: np.ndarray, affine: bool) -> tuple[int, np.ndarray, np.ndarray]:
    """What :func:`homography_to_reference` needs of a fixed reference set.

    Returns
    -------
    status : int
    T_ref : numpy.ndarray, shape (3, 3)
        Hartley normalization of the reference (identity unless ``affine``).
    C_ref : numpy.ndarray, shape (3, 3)
        ``adj(B(T_ref x*)) T_ref`` for four points (``~ B^-1 T_ref``); unused otherwise.
    """
    T_ref = hartley_transform(x_ref) if affine else eye3()
    C = eye3()
    if x_ref.shape[0] == 4:
        s, B = projective_basis(rows_mv(T_ref, x_ref))
        if s != OK:
            return s, T_ref, C
        C = mm(adjugate(B), T_ref)
    elif not all_finite(x_ref):
        return NONFINITE, T_ref, C
    return OK, T_ref, C


@kernel
def homography_to_reference(x_ref: np.ndarray, T_ref: np.ndarray, C_ref: np.ndarray,
                            x_cur: np.ndarray, affine: bool) -> tuple[int, np.ndarray]:
    """:func:`point_homography` with the reference's part precomputed by
    :func:`reference_basis` (the per-tick path of a fixed reference image)."""
    T_cur = hartley_transform(x_cur) if affine else eye3()
    b = rows_mv(T_cur, x_cur)
    if x_ref.shape[0] == 4:
        s, B_cur = projective_basis(b)
        if s != OK:
            return s, B_cur
        return OK, mm(mm(adjugate(T_cur), B_cur), C_ref)
    s, Hn = dlt(rows_mv(T_ref, x_ref), b)
    if s != OK:
        return s, Hn
    return OK, mm(mm(adjugate(T_cur), Hn), T_ref)


class ReferenceHomography:
    """``x ~ H x*`` for a fixed reference set ``x*``, its part computed once.

    Parameters
    ----------
    x_ref : numpy.ndarray, shape (N, 3)
        Homogeneous reference points (N >= 4).
    affine : bool
        Rows are ``(x, y, 1)`` (pixels or normalized coordinates): Hartley-normalize.
    name : str
        Named in error messages.

    Raises
    ------
    InvalidMeasurementError
        Not an (N, 3) array of finite numbers (:func:`~armservo.geometry.checks.as_points`).
    InsufficientFeaturesError
        Fewer than 4 points.
    GeometryError
        Degenerate reference points.
    """

    def __init__(self, x_ref: np.ndarray, affine: bool = True, name: str = "reference points"):
        from armservo.errors import InsufficientFeaturesError
        from armservo.status import raise_for

        self.x_ref = as_points(x_ref, 3, name)
        if self.x_ref.shape[0] < 4:
            raise InsufficientFeaturesError(f"{name}: a homography needs at least 4 points, "
                                            f"got {self.x_ref.shape[0]}")
        self.affine = bool(affine)
        self.name = name
        status, self.T_ref, self.C_ref = reference_basis(self.x_ref, self.affine)
        raise_for(status, name)

    @property
    def n(self) -> int:
        """Number of reference points."""
        return self.x_ref.shape[0]

    def __call__(self, x: np.ndarray, name: str = "current points") -> np.ndarray:
        """``H`` (any scale) with ``x_i ~ H x_i*``.

        Raises
        ------
        InvalidMeasurementError
            Not an (N, 3) array of finite numbers with the reference's N.
        DegenerateFeaturesError
            Degenerate points.
        """
        return self.homography(as_points(x, 3, name, rows=self.n), name)

    def homography(self, x: np.ndarray, name: str = "current points") -> np.ndarray:
        """:meth:`__call__` of points already converted: a contiguous (N, 3) float array
        of finite numbers, N that of the reference (the per-tick path of the laws)."""
        from armservo.status import raise_for

        status, H = homography_to_reference(self.x_ref, self.T_ref, self.C_ref, x, self.affine)
        raise_for(status, name)
        if not np.all(np.isfinite(H)):  # points too close together for double precision
            raise_for(DEGENERATE, name, "the points are too close together")
        return H


def homogeneous(p: np.ndarray) -> np.ndarray:
    """Rows ``(u, v, 1)`` of pixels (N, 2) (:func:`~armservo.geometry.checks.as_pixels`).

    Raises
    ------
    InvalidMeasurementError
        Not pixels.
    """
    return _homogeneous(as_pixels(p))


@kernel
def _homogeneous(p: np.ndarray) -> np.ndarray:
    """:func:`homogeneous` of checked pixels (compiled: the laws' steps call it too)."""
    x = np.ones((p.shape[0], 3))
    x[:, :2] = p
    return x


def _normalized_coordinates(A_inv: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``A^-1 (u, v, 1)`` scaled to a last coordinate of 1, of checked pixels (N, 2) and any
    invertible ``A^-1`` (a best guess ``A_hat^-1`` of (6-1), the intrinsics of (4-31))."""
    m = _homogeneous(p) @ A_inv.T
    return m / m[:, 2:3]
