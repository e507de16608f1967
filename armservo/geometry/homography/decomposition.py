"""The decomposition of a Euclidean homography ``H = R + (x_f / d*) n*^T`` (2-4): its four
candidates, or the one of a known normal ``n*``."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo._values import array_of, mat3, mat3_of, vec3
from armservo.errors import DecompositionError, InvalidMeasurementError
from armservo.geometry.checks import as_matrix3, as_points, as_vector
from armservo.geometry.linalg3 import cross, dot, mm, mv, outer, rows_dot
from armservo.geometry.rotations import project_to_so3

__all__ = ["PURE_ROTATION_TOL", "NORMALIZED_TOL", "KNOWN_NORMAL_TOL", "decompose_2_4",
           "known_normal_2_4", "so3_projection", "HomographySolution", "decompose_homography",
           "plane_basis", "plane_basis_rows"]


PURE_ROTATION_TOL = 1e-12
"""``s1^2 - s3^2 <= PURE_ROTATION_TOL`` (squared extreme singular values of a normalized
``H``): no translation, ``H = R``, and the normal is unobservable."""

NORMALIZED_TOL = 1e-6
""":func:`decompose_homography` takes a normalized ``H``: its middle singular value is 1
to this relative tolerance."""

KNOWN_NORMAL_TOL = 1e-6
"""With a known normal, ``H a1`` and ``H a2`` (``a_k`` orthonormal in the plane) must be
orthogonal and of equal length to this relative tolerance, else the full decomposition
decides."""


@kernel
def decompose_2_4(H: np.ndarray, m_ref: np.ndarray):
    """The four solutions ``(R, t, n)`` of ``H = R + t n^T``, (2-4).

    The SVD construction of Ma, Soatto, Kosecka and Sastry (Algorithm 5.2): with
    ``H^T H = V diag(s1^2, 1, s3^2) V^T`` and ``u = (sqrt(1 - s3^2) v1 +- sqrt(s1^2 - 1) v3)
    / sqrt(s1^2 - s3^2)``, ``R = [H v2, H u, H v2 x H u] [v2, u, v2 x u]^T``,
    ``n = v2 x u``, ``t = (H - R) n``; and ``(R, -t, -n)``.

    Returns
    -------
    count : int
        4, or 0 for a pure rotation (:data:`PURE_ROTATION_TOL`).
    R : (4, 3, 3), t : (4, 3), n : (4, 3)
    visible : (4,) bool
        The plane in front of the reference camera, ``n^T m_i* > 0`` for every i.
    """
    R = np.zeros((4, 3, 3))
    t = np.zeros((4, 3))
    n = np.zeros((4, 3))
    visible = np.zeros(4, dtype=np.bool_)
    w, V = np.linalg.eigh(array_of(mm(H.T, H)))  # ascending: s3^2 <= 1 <= s1^2
    s1, s3 = max(w[2], 1.0), min(w[0], 1.0)
    if s1 - s3 <= PURE_ROTATION_TOL:
        return 0, R, t, n, visible
    v1, v2, v3 = V[:, 2], V[:, 1], V[:, 0]
    a, b, c = math.sqrt(1.0 - s3), math.sqrt(s1 - 1.0), math.sqrt(s1 - s3)
    Hv2 = mv(H, v2)
    for k in range(2):
        u = (a * v1 + (b if k == 0 else -b) * v3) / c
        Hu = mv(H, u)
        U = np.empty((3, 3))
        W = np.empty((3, 3))
        nk = cross(v2, u)
        U[:, 0], U[:, 1], U[:, 2] = v2, u, nk
        W[:, 0], W[:, 1], W[:, 2] = Hv2, Hu, cross(Hv2, Hu)
        Rk = mm(W, U.T)
        tk = mv(H - Rk, nk)
        side = rows_dot(m_ref, nk)
        R[2 * k], t[2 * k], n[2 * k], visible[2 * k] = Rk, tk, nk, side.min() > 0.0
        R[2 * k + 1], t[2 * k + 1], n[2 * k + 1] = Rk, -tk, -nk
        visible[2 * k + 1] = side.max() < 0.0
    return 4, R, t, n, visible


@kernel
def known_normal_2_4(H_raw: np.ndarray, n: np.ndarray, a1: np.ndarray, a2: np.ndarray,
                     m_ref: np.ndarray, tol: float = KNOWN_NORMAL_TOL):
    """``(H, R, t)`` from a homography up to scale when ``n*`` is known, (2-4).

    For ``a`` orthogonal to ``n*``, ``H a = R a``: the images ``lam R a1``, ``lam R a2`` of
    the plane basis fix ``R`` and the scale ``lam``; positive depths fix its sign; then
    ``t = H n* - R n*``. The unique solution on the known normal is the physical one.

    Returns
    -------
    status : int
        ``OK``, or ``INCONSISTENT`` when ``H`` does not fit the normal to the relative
        tolerance ``tol`` (:data:`KNOWN_NORMAL_TOL`), ``NEGATIVE_DEPTH`` when depths have
        both signs.
    H, R : (3, 3), t : (3,)
    """
    H_raw = mat3_of(H_raw)
    g, k = mv(H_raw, a1), mv(H_raw, a2)
    lg, lk = math.sqrt(dot(g, g)), math.sqrt(dot(k, k))
    if not (lg > 0.0 and lk > 0.0 and math.isfinite(lg + lk)):
        return st.INCONSISTENT, H_raw, H_raw, g
    if abs(lg - lk) > tol * lg or abs(dot(g, k)) > tol * lg * lk:
        return st.INCONSISTENT, H_raw, H_raw, g
    z_min, z_max = np.inf, -np.inf
    for i in range(m_ref.shape[0]):  # depths (H m_i*)_z
        z = dot(H_raw[2], m_ref[i])
        z_min, z_max = min(z_min, z), max(z_max, z)
    lam = math.sqrt(lg * lk)
    if z_max < 0.0:
        lam = -lam
    elif not z_min > 0.0:
        return st.NEGATIVE_DEPTH, H_raw, H_raw, g
    b1 = g / lg
    b2 = k - dot(b1, k) * b1
    b2 = b2 / math.sqrt(dot(b2, b2))
    if lam < 0.0:
        b1, b2 = -b1, -b2
    b3 = cross(b1, b2)
    R = outer(b1, a1) + outer(b2, a2) + outer(b3, n)  # R a_k = b_k, R n = b3
    H = H_raw / lam
    return st.OK, H, R, mv(H, n) - b3


@kernel
def so3_projection(M: np.ndarray) -> np.ndarray:
    """The rotation nearest to ``M`` in the Frobenius norm (SVD projection)."""
    U, _, Vt = np.linalg.svd(array_of(M))
    D = np.eye(3)
    if np.linalg.det(U @ Vt) < 0.0:
        D[2, 2] = -1.0
    return U @ D @ Vt


@dataclass(frozen=True)
class HomographySolution:
    """One candidate of ``H = R + t n^T``.

    Attributes
    ----------
    R : numpy.ndarray, shape (3, 3)
        Rotation of the reference frame F* relative to the current frame F.
    t : numpy.ndarray, shape (3,)
        ``x_f / d*``, expressed in F.
    n : numpy.ndarray, shape (3,)
        Unit normal ``n*`` of the plane, in F*.
    visible : bool
        Whether the plane lies in front of the reference camera.
    """

    R: np.ndarray
    t: np.ndarray
    n: np.ndarray
    visible: bool


def decompose_homography(H: np.ndarray, m_ref: np.ndarray,
                         normal_prior: np.ndarray | None = None) -> list[HomographySolution]:
    """All solutions ``(R, x_f/d*, n*)`` of a normalized Euclidean homography, (2-4).

    A pure rotation returns one solution ``R = H`` with ``t = 0`` and the normal prior
    (or NaN, the documented "unobservable"). See :func:`decompose_2_4`.

    Parameters
    ----------
    H : numpy.ndarray, shape (3, 3)
        Normalized: middle singular value 1 (:data:`NORMALIZED_TOL`), as
        :func:`~armservo.geometry.homography.estimation.euclidean_homography` returns it.
    m_ref : numpy.ndarray, shape (N, 3)
        Reference points (rays or normalized coordinates), for the visibility test.
    normal_prior : numpy.ndarray, shape (3,), optional
        Nonzero; normalized.

    Raises
    ------
    InvalidMeasurementError
        ``H``, ``m_ref`` or the prior malformed: shape, dtype, NaN, inf, out of range
        (:data:`~armservo.geometry.checks.MATRIX_LIMIT`), a zero prior.
    DecompositionError
        ``H`` not normalized.
    """
    H = as_matrix3(H, "homography")
    m_ref = as_points(m_ref, 3, "reference points")
    if not m_ref.shape[0]:
        raise InvalidMeasurementError("decomposition: no reference points")
    prior = None if normal_prior is None else as_vector(normal_prior, 3, "normal prior",
                                                         unit=True)
    s = np.linalg.svd(H, compute_uv=False)
    if not abs(s[1] - 1.0) <= NORMALIZED_TOL:
        raise DecompositionError(f"decomposition: the homography must be normalized (middle "
                                 f"singular value 1), got {s[1]:.6g}")
    return _decompose_homography(H, m_ref, prior)


def _decompose_homography(H: np.ndarray, m_ref: np.ndarray,
                          prior: np.ndarray | None) -> list[HomographySolution]:
    """:func:`decompose_homography` of inputs already checked (a normalized ``H`` of a
    reconstruction, the reference rays, a unit prior)."""
    count, R, t, n, vis = decompose_2_4(H, m_ref)
    if count == 0:
        nn = np.full(3, np.nan) if prior is None else prior
        return [HomographySolution(project_to_so3(H), np.zeros(3), nn, True)]
    return [HomographySolution(R[k], t[k], n[k], bool(vis[k])) for k in range(4)]


def plane_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A right-handed orthonormal basis ``(a1, a2, n)`` with ``a1, a2`` in the plane of ``n``.

    Raises
    ------
    InvalidMeasurementError
        ``n`` not 3 finite numbers, or zero.
    """
    B = plane_basis_rows(as_vector(n, 3, "plane normal", unit=True))
    return B[0], B[1], B[2]


@kernel
def plane_basis_rows(n: np.ndarray) -> np.ndarray:
    """:func:`plane_basis` of a unit normal, as the rows ``a1, a2, n`` of a (3, 3) array."""
    e = vec3(1.0, 0.0, 0.0) if abs(n[0]) < 0.9 else vec3(0.0, 1.0, 0.0)
    a1 = cross(n, e)
    a1 = a1 / math.sqrt(dot(a1, a1))
    return mat3(a1, cross(n, a1), n)
