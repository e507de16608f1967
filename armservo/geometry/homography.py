"""Homographies of a planar patch: validation, decomposition and Euclidean reconstruction.

Notation of Section 2.1: ``m_i = alpha_i H m_i*`` with the Euclidean homography
``H = R + (x_f / d*) n*^T`` (2-4), and in pixels ``p_i = alpha_i G p_i*`` with the
projective homography ``G = A H A^-1`` (2-8). The homography of the correspondences
comes from :mod:`armservo.geometry.projective`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo.errors import DecompositionError, InsufficientFeaturesError, InvalidMeasurementError
from armservo.geometry.camera import (
    as_matrix3,
    as_pixels,
    as_points,
    as_scalar,
    as_vector,
    normalize_2_6,
    validate_intrinsics,
)
from armservo.geometry.linalg3 import (
    all_finite,
    cross,
    dot,
    is_singular,
    mm,
    mv,
    outer,
    rows_dot,
    rows_mv,
)
from armservo.geometry.projective import (
    COLLINEAR_TOL,
    hartley_transform,
    homography_to_reference,
    point_homography,
    projective_basis,
    reference_basis,
)
from armservo.geometry.rotations import project_to_so3

__all__ = [
    "PURE_ROTATION_TOL",
    "NORMALIZED_TOL",
    "KNOWN_NORMAL_TOL",
    "check_features",
    "features_status",
    "projective_homography",
    "euclidean_homography",
    "scale_euclidean_2_4",
    "decompose_2_4",
    "known_normal_2_4",
    "select_candidate",
    "depth_ratios_2_4",
    "HomographySolution",
    "decompose_homography",
    "select_solution",
    "depth_ratios",
    "estimate_reference_normal",
    "shared_normal",
    "plane_basis",
    "Reconstruction",
    "EuclideanReconstructor",
]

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


# --- validation ---------------------------------------------------------------------
@kernel
def _general_four(x: np.ndarray) -> bool:
    return projective_basis(x)[0] == st.OK


@kernel
def features_status(p: np.ndarray) -> tuple[int, int, int]:
    """Whether pixels (N, 2) can define a homography.

    Hartley-normalized, no two points may lie within :data:`COLLINEAR_TOL` of each other
    and some four (the first four tried first) must pass the projective basis test.

    Returns
    -------
    status : int
        ``OK``, ``NONFINITE`` or ``DEGENERATE``.
    i, j : int
        A pair of coincident points (-1 if none).
    """
    n = p.shape[0]
    if not all_finite(p):
        return st.NONFINITE, -1, -1
    x = np.ones((n, 3))
    x[:, :2] = p
    x = rows_mv(hartley_transform(x), x)
    for i in range(n):
        for j in range(i + 1, n):
            if math.hypot(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1]) <= COLLINEAR_TOL:
                return st.DEGENERATE, i, j
    if _general_four(x[:4]):
        return st.OK, -1, -1
    q = np.empty((4, 3))
    for a in range(n):
        for b in range(a + 1, n):
            for c in range(b + 1, n):
                for d in range(c + 1, n):
                    q[0], q[1], q[2], q[3] = x[a], x[b], x[c], x[d]
                    if _general_four(q):
                        return st.OK, -1, -1
    return st.DEGENERATE, -1, -1


def check_features(p, name: str = "features") -> np.ndarray:
    """Validate feature points for a homography and return them as (N, 2) floats.

    Pixels are ``(N, 2)``, or homogeneous ``(N, 3)`` rows ``(u, v, 1)``
    (:func:`~armservo.geometry.camera.as_pixels`).

    Raises
    ------
    InvalidMeasurementError
        Non-numeric, boolean or complex input, wrong shape, a third column that is not 1,
        NaN, inf or out-of-range values.
    InsufficientFeaturesError
        Fewer than 4 points.
    DegenerateFeaturesError
        Coincident points, or no 4 points of which no 3 are collinear.
    """
    p = as_pixels(p, name)
    if p.shape[0] < 4:
        raise InsufficientFeaturesError(
            f"{name}: a homography needs at least 4 points, got {p.shape[0]}")
    status, i, j = features_status(p)
    if status == st.DEGENERATE and i >= 0:
        st.raise_for(status, name, f"points {i + 1} and {j + 1} coincide")
    if status == st.DEGENERATE:
        st.raise_for(status, name, "no 4 points in general position (three or more are "
                                   "collinear)")
    st.raise_for(status, name)
    return p


def projective_homography(p_ref: np.ndarray, p_cur: np.ndarray, check: bool = True) -> np.ndarray:
    """Projective homography ``G`` with ``p_cur ~ G p_ref``, (2-8), ``||G||_F = 1``.

    Exact from four points, the Hartley-normalized DLT from more. ``check = False`` skips
    the degeneracy tests of :func:`check_features` (the conversion is always done).

    Raises
    ------
    InvalidMeasurementError, InsufficientFeaturesError, DegenerateFeaturesError
        See :func:`check_features`; point sets of different sizes.
    """
    if check:
        p_ref = check_features(p_ref, "reference features")
        p_cur = check_features(p_cur, "current features")
    else:
        p_ref, p_cur = as_pixels(p_ref, "reference features"), as_pixels(p_cur, "current features")
        if p_ref.shape[0] < 4:
            raise InsufficientFeaturesError(
                f"a homography needs at least 4 points, got {p_ref.shape[0]}")
    if p_ref.shape != p_cur.shape:
        raise InvalidMeasurementError(
            f"point sets differ in size: {p_ref.shape[0]} vs {p_cur.shape[0]}")
    a, b = np.ones((len(p_ref), 3)), np.ones((len(p_cur), 3))
    a[:, :2], b[:, :2] = p_ref, p_cur
    status, G = point_homography(a, b, True)
    st.raise_for(status, "homography")
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        G = G / np.linalg.norm(G)
    if not (np.all(np.isfinite(G)) and G.any()):  # points too close together for doubles
        st.raise_for(st.DEGENERATE, "homography", "the points are too close together")
    return G


# --- kernels of (2-4) ------------------------------------------------------------------
@kernel
def scale_euclidean_2_4(H_raw: np.ndarray, m_ref: np.ndarray) -> tuple[int, np.ndarray]:
    """``H = R + t n^T`` from a homography up to scale: middle singular value 1 (which
    ``R + t n^T`` has), sign giving positive depths ``(H m_i*)_z`` of every point."""
    if not all_finite(H_raw):
        return st.NONFINITE, H_raw
    w = np.linalg.eigvalsh(mm(H_raw.T, H_raw))  # ascending
    if not w[1] > 1e-300 or is_singular(H_raw):
        return st.SINGULAR, H_raw
    H = H_raw / math.sqrt(w[1])
    z = rows_dot(m_ref, H[2])
    if z.max() < 0.0:
        H = -H
    elif not z.min() > 0.0:
        return st.NEGATIVE_DEPTH, H
    return st.OK, H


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
    w, V = np.linalg.eigh(mm(H.T, H))  # ascending: s3^2 <= 1 <= s1^2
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
def select_candidate(n: np.ndarray, R: np.ndarray, visible: np.ndarray,
                     normal_prior: np.ndarray, has_prior: bool, previous_R: np.ndarray,
                     has_previous: bool) -> tuple[int, int]:
    """The physical candidate: visible, then the normal closest to the prior, then the
    rotation closest to the previous one.

    Returns
    -------
    status : int
        ``OK``, ``NOT_VISIBLE`` or ``AMBIGUOUS``.
    index : int
    """
    best, count = -1, 0
    for k in range(4):
        if visible[k]:
            count += 1
            if best < 0:
                best = k
    if count == 0:
        return st.NOT_VISIBLE, -1
    if count == 1:
        return st.OK, best
    if not (has_prior or has_previous):
        return st.AMBIGUOUS, -1
    score = -np.inf
    for k in range(4):
        if visible[k]:
            s = dot(n[k], normal_prior) if has_prior else np.sum(R[k] * previous_R)
            if s > score:
                best, score = k, s
    return st.OK, best


@kernel
def depth_ratios_2_4(H: np.ndarray, m_ref: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``alpha_i = z_i*/z_i`` from ``m_i = alpha_i H m_i*`` (2-4), least squares along each
    ray: ``alpha_i = m_i . (H m_i*) / |H m_i*|^2``."""
    out = np.empty(m.shape[0])
    for i in range(m.shape[0]):
        Hm = mv(H, m_ref[i])
        out[i] = dot(m[i], Hm) / dot(Hm, Hm)
    return out


@kernel
def so3_projection(M: np.ndarray) -> np.ndarray:
    """The rotation nearest to ``M`` in the Frobenius norm (SVD projection)."""
    U, _, Vt = np.linalg.svd(M)
    D = np.eye(3)
    if np.linalg.det(U @ Vt) < 0.0:
        D[2, 2] = -1.0
    return U @ D @ Vt


@kernel
def reconstruct_2_4(m: np.ndarray, m_ref: np.ndarray, T_ref: np.ndarray, C_ref: np.ndarray,
                    basis: np.ndarray, has_normal: bool, previous_R: np.ndarray,
                    has_previous: bool):
    """``R``, ``x_f/d*``, ``n*``, ``alpha`` and ``H`` of a view against the reference (2-4).

    The homography of ``m`` (normalized coordinates) to ``m_ref`` (its reference part
    precomputed by :func:`~armservo.geometry.projective.reference_basis`); with the
    normal known (``basis`` rows ``a1, a2, n*``) the closed form of
    :func:`known_normal_2_4`; otherwise, or when ``H`` does not fit it, the decomposition
    :func:`decompose_2_4` and :func:`select_candidate`. A pure rotation keeps the normal.

    Returns
    -------
    status : int
    R : (3, 3), t : (3,), n : (3,), alpha : (N,), H : (3, 3)
    """
    N = m.shape[0]
    I3, z3, za = np.eye(3), np.zeros(3), np.zeros(N)
    status, H_raw = homography_to_reference(m_ref, T_ref, C_ref, m, True)
    if status != st.OK:
        return status, I3, z3, z3, za, I3
    if has_normal:
        status, H, R, t = known_normal_2_4(H_raw, basis[2], basis[0], basis[1], m_ref)
        if status == st.OK:
            alpha = depth_ratios_2_4(H, m_ref, m)
            if not alpha.min() > 0.0:
                return st.NEGATIVE_DEPTH, I3, z3, z3, za, I3
            return st.OK, R, t, basis[2].copy(), alpha, H
    status, H = scale_euclidean_2_4(H_raw, m_ref)
    if status != st.OK:
        return status, I3, z3, z3, za, I3
    count, Rs, ts, ns, vis = decompose_2_4(H, m_ref)
    if count == 0:  # pure rotation: x_f = 0, the normal is unobservable
        n = basis[2].copy() if has_normal else np.full(3, np.nan)
        R, t = so3_projection(H), z3
    else:
        status, k = select_candidate(ns, Rs, vis, basis[2], has_normal, previous_R,
                                     has_previous)
        if status != st.OK:
            return status, I3, z3, z3, za, I3
        R, t, n = Rs[k], ts[k], ns[k]
    alpha = depth_ratios_2_4(H, m_ref, m)
    if not alpha.min() > 0.0:
        return st.NEGATIVE_DEPTH, I3, z3, z3, za, I3
    return st.OK, R, t, n, alpha, H


# --- Python API ----------------------------------------------------------------------
def euclidean_homography(G: np.ndarray, A: np.ndarray, A_inv: np.ndarray | None = None,
                         m_ref: np.ndarray | None = None) -> np.ndarray:
    """Euclidean homography ``H = A^-1 G A`` with its scale and sign fixed, (2-4), (2-8).

    Parameters
    ----------
    G : numpy.ndarray, shape (3, 3)
        Projective homography, any scale.
    A : numpy.ndarray, shape (3, 3)
    A_inv : numpy.ndarray, optional
    m_ref : numpy.ndarray, shape (N, 3), optional
        Normalized reference coordinates for the sign (default the optical axis).

    Raises
    ------
    InvalidMeasurementError
        ``G``, ``A_inv`` or ``m_ref`` malformed (shape, dtype, NaN, inf, range).
    CameraParameterError
        Bad ``A``.
    DecompositionError
        A singular ``H`` or depths of both signs.
    """
    G = as_matrix3(G, "homography G")
    A = validate_intrinsics(A)
    A_inv = np.linalg.inv(A) if A_inv is None else as_matrix3(A_inv, "A_inv")
    H = A_inv @ G @ A
    m = np.array([[0.0, 0.0, 1.0]]) if m_ref is None else as_points(m_ref, 3, "m_ref")
    if not m.shape[0]:
        raise InvalidMeasurementError("m_ref: no reference points")
    status, H = scale_euclidean_2_4(np.ascontiguousarray(H), m)
    if status == st.NONFINITE:
        st.raise_for(st.SINGULAR, "homography", "homography contains NaN or inf")
    st.raise_for(status, "homography",
                 "the homography maps some reference points behind the camera"
                 if status == st.NEGATIVE_DEPTH else "")
    return H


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
        :func:`euclidean_homography` returns it.
    m_ref : numpy.ndarray, shape (N, 3)
        Reference points (rays or normalized coordinates), for the visibility test.
    normal_prior : numpy.ndarray, shape (3,), optional
        Nonzero; normalized.

    Raises
    ------
    InvalidMeasurementError
        ``H``, ``m_ref`` or the prior malformed: shape, dtype, NaN, inf, out of range
        (:data:`~armservo.geometry.camera.MATRIX_LIMIT`), a zero prior.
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


def select_solution(solutions: list[HomographySolution], normal_prior: np.ndarray | None = None,
                    previous_R: np.ndarray | None = None) -> HomographySolution:
    """Pick the physical solution: visible, then the normal prior, then continuity.

    Raises
    ------
    InvalidMeasurementError
        A malformed or zero prior.
    DecompositionError
        No visible candidate, or two remain and no prior decides.
    """
    if normal_prior is not None:
        normal_prior = as_vector(normal_prior, 3, "normal prior", unit=True)
    if previous_R is not None:
        previous_R = as_matrix3(previous_R, "previous rotation")
    return _select_solution(solutions, normal_prior, previous_R)


def _select_solution(solutions: list[HomographySolution], normal_prior: np.ndarray | None,
                     previous_R: np.ndarray | None) -> HomographySolution:
    """:func:`select_solution` with checked priors."""
    cands = [s for s in solutions if s.visible]
    if not cands:
        st.raise_for(st.NOT_VISIBLE, "decomposition")
    if len(cands) == 1:
        return cands[0]
    if normal_prior is not None:
        return max(cands, key=lambda s: float(s.n @ normal_prior))
    if previous_R is not None:
        return max(cands, key=lambda s: float(np.sum(s.R * previous_R)))
    st.raise_for(st.AMBIGUOUS, "decomposition")
    raise AssertionError  # unreachable


def depth_ratios(H: np.ndarray, m_ref: np.ndarray, m_cur: np.ndarray | None = None,
                 out: np.ndarray | None = None) -> np.ndarray:
    """Depth ratios ``alpha_i = z_i*/z_i`` from ``m_i = alpha_i H m_i*``, (2-4).

    With ``m_cur`` the least-squares ratio along each ray, else ``1 / (H m_i*)_z``.

    Raises
    ------
    InvalidMeasurementError
        Malformed arrays (rows of ``m_cur`` other than those of ``m_ref``).
    DecompositionError
        A point that ``H`` maps to infinity (an infinite ratio).
    """
    H = as_matrix3(H, "homography")
    m_ref = as_points(m_ref, 3, "reference points")
    if m_cur is not None:
        m_cur = as_points(m_cur, 3, "current points", rows=m_ref.shape[0])
    a = _depth_ratios(H, m_ref, m_cur)
    if out is None:
        return a
    out[:] = a
    return out


def _depth_ratios(H: np.ndarray, m_ref: np.ndarray, m_cur: np.ndarray | None) -> np.ndarray:
    """:func:`depth_ratios` of checked arrays."""
    try:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            a = 1.0 / (m_ref @ H[2]) if m_cur is None else depth_ratios_2_4(H, m_ref, m_cur)
    except ZeroDivisionError:  # the kernel's H m_i* = 0
        a = np.array([np.inf])
    if not np.all(np.isfinite(a)):
        raise DecompositionError("depth ratios: the homography maps a point to infinity")
    return a


def plane_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A right-handed orthonormal basis ``(a1, a2, n)`` with ``a1, a2`` in the plane of ``n``.

    Raises
    ------
    InvalidMeasurementError
        ``n`` not 3 finite numbers, or zero.
    """
    n = as_vector(n, 3, "plane normal", unit=True)
    a1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    a1 /= np.linalg.norm(a1)
    return a1, np.cross(n, a1), n


def estimate_reference_normal(A: np.ndarray, p_ref: np.ndarray, images: list[np.ndarray],
                              min_translation: float = 1e-3) -> np.ndarray:
    """The normal ``n*`` of the reference plane in F*, the one shared by several views.

    Each view's decomposition has two visible candidates; the true ``n*`` is common to
    all views, the false ones are not. Views with ``||x_f/d*|| < min_translation`` are
    uninformative and skipped.

    Raises
    ------
    DecompositionError
        Fewer than two informative views.
    InvalidMeasurementError, CameraParameterError, InsufficientFeaturesError,
    DegenerateFeaturesError
        Bad views, ``A`` or ``p_ref``.
    """
    min_translation = as_scalar(min_translation, "min_translation")
    rec = EuclideanReconstructor(A, p_ref)
    sets = []
    for p in images:
        H = rec.homography(rec.normalize(check_features(p, "view")))
        cands = [s for s in decompose_homography(H, rec.m_ref) if s.visible]
        if len(cands) == 1 and np.isnan(cands[0].n).any():
            continue
        if min(np.linalg.norm(s.t) for s in cands) < min_translation:
            continue
        sets.append([s.n for s in cands])
    return shared_normal(sets)


def shared_normal(sets: list[list[np.ndarray]]) -> np.ndarray:
    """The candidate normal of the first view closest to one candidate of every other view.

    Raises
    ------
    DecompositionError
        Fewer than two views.
    """
    if len(sets) < 2:
        st.raise_for(st.AMBIGUOUS, "plane normal",
                     "the plane normal is ambiguous: fewer than two views with translation; "
                     "give a normal prior")
    best, best_score = None, -np.inf
    for n in sets[0]:
        score = sum(max(float(n @ m) for m in others) for others in sets[1:])
        if score > best_score:
            best, best_score = n, score
    return np.asarray(best) / np.linalg.norm(best)


@dataclass
class Reconstruction:
    """Euclidean reconstruction of the current view relative to the reference, (2-4).

    Attributes
    ----------
    R : numpy.ndarray, shape (3, 3)
        Rotation of F* relative to F.
    t : numpy.ndarray, shape (3,)
        ``x_f / d*``.
    n : numpy.ndarray, shape (3,)
        ``n*`` in F*.
    alpha : numpy.ndarray, shape (N,)
        Depth ratios ``z_i* / z_i``.
    H : numpy.ndarray, shape (3, 3)
        Normalized Euclidean homography.
    m : numpy.ndarray, shape (N, 3)
        Normalized current coordinates ``m_i``.
    """

    R: np.ndarray
    t: np.ndarray
    n: np.ndarray
    alpha: np.ndarray
    H: np.ndarray
    m: np.ndarray


class EuclideanReconstructor:
    """``R``, ``x_f/d*`` and ``alpha_i`` of each new image against the reference ``p*``.

    With the normal ``n*`` known, :func:`known_normal_2_4` gives the physical branch
    directly; otherwise (or when ``H`` does not fit it) the decomposition's candidates
    are selected by visibility, the normal and continuity with the previous tick.

    Parameters
    ----------
    A : numpy.ndarray, shape (3, 3)
        Intrinsics used for the reconstruction (a best guess in Chapter 6).
    p_ref : numpy.ndarray, shape (N, 2)
        Reference pixels ``p*``.
    normal : numpy.ndarray, shape (3,), optional
        ``n*`` in F*, if known (see :func:`estimate_reference_normal`).

    Raises
    ------
    CameraParameterError
        Bad ``A``.
    InvalidMeasurementError, InsufficientFeaturesError, DegenerateFeaturesError
        Bad reference pixels (:func:`check_features`), or a bad normal (wrong shape, NaN,
        zero).
    """

    def __init__(self, A: np.ndarray, p_ref: np.ndarray, normal: np.ndarray | None = None):
        self.A = validate_intrinsics(A)
        self.A_inv = np.linalg.inv(self.A)
        self.p_ref = check_features(p_ref, "reference features")
        self.m_ref = self.normalize(self.p_ref)
        status, self._T_ref, self._C_ref = reference_basis(self.m_ref, True)
        st.raise_for(status, "reference features")
        self._normal: np.ndarray | None = None
        self._basis = np.zeros((3, 3))
        self.normal = normal
        self.previous_R: np.ndarray | None = None

    @property
    def normal(self) -> np.ndarray | None:
        """The plane normal ``n*`` in F* (None until known)."""
        return self._normal

    @normal.setter
    def normal(self, n) -> None:
        if n is None:
            self._normal = None
            return
        a1, a2, nn = plane_basis(n)
        self._normal = nn
        self._basis = np.vstack((a1, a2, nn))

    def reset(self) -> None:
        """Forget the previous rotation (the continuity prior)."""
        self.previous_R = None

    def state(self) -> tuple:
        """What a reconstruction may change: the continuity prior and the normal."""
        return (None if self.previous_R is None else self.previous_R.copy(), self._normal,
                self._basis)

    def restore(self, state: tuple) -> None:
        """Undo the reconstructions since :meth:`state` (bit for bit: the normal and its
        basis are put back, not recomputed)."""
        self.previous_R, self._normal, self._basis = state

    def normalize(self, p: np.ndarray) -> np.ndarray:
        """``m = A^-1 p`` of pixels (N, 2), rows ``(x, y, 1)``.

        Raises
        ------
        InvalidMeasurementError
            Not pixels (:func:`~armservo.geometry.camera.as_pixels`).
        """
        return normalize_2_6(self.A_inv, as_pixels(p))

    def raw_homography(self, m: np.ndarray) -> np.ndarray:
        """``H`` up to scale with ``m_i ~ H m_i*`` (normalized coordinates, (2-4)).

        Raises
        ------
        InvalidMeasurementError
            ``m`` not (N, 3) finite rows, N that of the reference.
        DegenerateFeaturesError
            Degenerate points.
        """
        m = as_points(m, 3, "normalized coordinates", rows=self.m_ref.shape[0])
        status, H = homography_to_reference(self.m_ref, self._T_ref, self._C_ref, m, True)
        st.raise_for(status, "current features")
        return H

    def homography(self, m: np.ndarray) -> np.ndarray:
        """The normalized Euclidean homography ``H`` with ``m_i ~ H m_i*``, (2-4).

        Raises
        ------
        GeometryError
            See :meth:`raw_homography`; a singular ``H`` or depths of both signs.
        """
        status, H = scale_euclidean_2_4(self.raw_homography(m), self.m_ref)
        st.raise_for(status, "homography",
                     "the homography maps some reference points behind the camera"
                     if status == st.NEGATIVE_DEPTH else "")
        return H

    def reconstruct(self, p: np.ndarray, check: bool = True) -> Reconstruction:
        """Reconstruction of the view with pixels ``p`` (N, 2), (2-4).

        ``check = False`` skips the degeneracy tests of :func:`check_features` (the
        homography kernel still refuses degenerate points); the conversion is always done.
        The continuity prior changes only when the reconstruction succeeds.

        Raises
        ------
        InvalidMeasurementError
            Malformed pixels, or a number of points other than the reference's.
        InsufficientFeaturesError, DegenerateFeaturesError, DecompositionError
            Too few or degenerate points, or no physical decomposition.
        """
        if check:
            p = check_features(p, "current features")
        else:
            p = as_pixels(p, "current features")
        if p.shape[0] != self.p_ref.shape[0]:
            raise InvalidMeasurementError(
                f"expected {self.p_ref.shape[0]} feature points, got {p.shape[0]}")
        m = normalize_2_6(self.A_inv, p)
        has_prev = self.previous_R is not None
        status, R, t, n, alpha, H = reconstruct_2_4(
            m, self.m_ref, self._T_ref, self._C_ref, self._basis, self._normal is not None,
            self.previous_R if has_prev else self._basis, has_prev)
        st.raise_for(status, "reconstruction",
                     "the homography maps some reference points behind the camera"
                     if status == st.NEGATIVE_DEPTH else "")
        if self._normal is None and np.all(np.isfinite(n)):
            self.normal = n
        self.previous_R = R
        return Reconstruction(R, t, n, alpha, H, m)

    @property
    def kernel_data(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(m_ref, T_ref, C_ref, basis)`` for :func:`reconstruct_2_4`."""
        return self.m_ref, self._T_ref, self._C_ref, self._basis
