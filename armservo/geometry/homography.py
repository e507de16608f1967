"""Homographies of a planar patch: estimation, decomposition and Euclidean reconstruction.

Notation of Section 2.1: ``m_i = alpha_i H m_i*`` with the Euclidean homography
``H = R + (x_f / d*) n*^T`` (2-4), and in pixels ``p_i = alpha_i G p_i*`` with the
projective homography ``G = A H A^-1`` (2-8).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from armservo.errors import (
    DecompositionError,
    DegenerateFeaturesError,
    InsufficientFeaturesError,
    InvalidMeasurementError,
)
from armservo.geometry.rotations import project_to_so3

__all__ = [
    "check_features",
    "projective_homography",
    "euclidean_homography",
    "HomographySolution",
    "decompose_homography",
    "select_solution",
    "depth_ratios",
    "estimate_reference_normal",
    "Reconstruction",
    "EuclideanReconstructor",
]

_DUPLICATE_TOL = 1e-9  # relative to the spread of the points
_COLLINEAR_TOL = 1e-9  # relative triangle area


def check_features(p: np.ndarray, name: str = "features") -> np.ndarray:
    """Validate feature points for a homography and return them as (N, 2) floats.

    Raises
    ------
    InvalidMeasurementError
        Wrong shape, NaN or inf.
    InsufficientFeaturesError
        Fewer than 4 points.
    DegenerateFeaturesError
        Duplicate points, or no 4 points of which no 3 are collinear.
    """
    p = np.asarray(p, dtype=float)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise InvalidMeasurementError(f"{name}: expected an (N, 2) array, got shape {p.shape}")
    if p.shape[1] == 3:
        p = p[:, :2]
    n = p.shape[0]
    if n < 4:
        raise InsufficientFeaturesError(f"{name}: a homography needs at least 4 points, got {n}")
    pts = p.tolist()
    flat = [c for xy in pts for c in xy]
    if not all(map(math.isfinite, flat)):
        raise InvalidMeasurementError(f"{name}: NaN or inf in the measurements")
    cx, cy = sum(flat[0::2]) / n, sum(flat[1::2]) / n
    pts = [(x - cx, y - cy) for x, y in pts]
    scale2 = sum(x * x + y * y for x, y in pts) / n
    if scale2 <= 0.0:
        raise DegenerateFeaturesError(f"{name}: all points coincide")
    tol2 = _DUPLICATE_TOL * _DUPLICATE_TOL * scale2
    for i in range(n):
        xi, yi = pts[i]
        for j in range(i + 1, n):
            dx, dy = pts[j][0] - xi, pts[j][1] - yi
            if dx * dx + dy * dy <= tol2:
                raise DegenerateFeaturesError(f"{name}: points {i + 1} and {j + 1} coincide")
    # some 4 points with no 3 collinear must exist (first 4 tested first)
    area_tol = _COLLINEAR_TOL * scale2
    if not _general_quad(pts[:4], area_tol):
        from itertools import combinations

        if not any(_general_quad([pts[k] for k in idx], area_tol)
                   for idx in combinations(range(n), 4)):
            raise DegenerateFeaturesError(
                f"{name}: no 4 points in general position (three or more are collinear)"
            )
    return p


def _tri_area(a, b, c) -> float:
    return abs((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))


def _general_quad(q, tol: float) -> bool:
    a, b, c, d = q
    return min(_tri_area(a, b, c), _tri_area(a, b, d), _tri_area(a, c, d),
               _tri_area(b, c, d)) > tol


def _normalizing_transform(p: np.ndarray) -> np.ndarray:
    # Hartley: centroid to the origin, mean distance sqrt(2)
    c = p.mean(axis=0)
    d = np.sqrt(((p - c) ** 2).sum(axis=1)).mean()
    s = math.sqrt(2.0) / d
    return np.array([[s, 0.0, -s * c[0]], [0.0, s, -s * c[1]], [0.0, 0.0, 1.0]])


def projective_homography(p_ref: np.ndarray, p_cur: np.ndarray, check: bool = True) -> np.ndarray:
    """Projective homography ``G`` with ``p_cur ~ G p_ref`` by the normalized DLT, (2-8).

    Parameters
    ----------
    p_ref, p_cur : numpy.ndarray, shape (N, 2), N >= 4
        Pixel coordinates of the same points in the reference and current images.
    check : bool
        Validate both point sets (:func:`check_features`).

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        ``G`` up to scale, normalized so that ``||G||_F = 1``.
    """
    if check:
        p_ref = check_features(p_ref, "reference features")
        p_cur = check_features(p_cur, "current features")
        if p_ref.shape != p_cur.shape:
            raise InvalidMeasurementError(
                f"point sets differ in size: {p_ref.shape[0]} vs {p_cur.shape[0]}"
            )
    n = p_ref.shape[0]
    T1 = _normalizing_transform(p_ref)
    T2 = _normalizing_transform(p_cur)
    x = p_ref * T1[0, 0] + T1[:2, 2]
    y = p_cur * T2[0, 0] + T2[:2, 2]
    M = np.zeros((2 * n, 9))
    M[0::2, 0:2] = x
    M[0::2, 2] = 1.0
    M[0::2, 6:8] = -y[:, :1] * x
    M[0::2, 8] = -y[:, 0]
    M[1::2, 3:5] = x
    M[1::2, 5] = 1.0
    M[1::2, 6:8] = -y[:, 1:2] * x
    M[1::2, 8] = -y[:, 1]
    # null vector of M: eigenvector of the smallest eigenvalue of M^T M
    w, V = np.linalg.eigh(M.T @ M)
    if w[1] <= 1e-12 * w[8]:
        raise DegenerateFeaturesError("the DLT system is rank deficient: degenerate points")
    Gn = V[:, 0].reshape(3, 3)
    # denormalize: G = T2^-1 Gn T1
    s2, c2 = T2[0, 0], T2[:2, 2]
    T2inv = np.array([[1 / s2, 0.0, -c2[0] / s2], [0.0, 1 / s2, -c2[1] / s2], [0.0, 0.0, 1.0]])
    G = T2inv @ Gn @ T1
    return G / np.linalg.norm(G)


def euclidean_homography(G: np.ndarray, A: np.ndarray, A_inv: np.ndarray | None = None,
                         m_ref: np.ndarray | None = None) -> np.ndarray:
    """Euclidean homography ``H = A^-1 G A`` with its scale and sign fixed, (2-4), (2-8).

    The scale makes the middle singular value 1 (``H = R + t n^T`` has it), and the
    sign makes the depth ratios of ``m_ref`` positive.

    Parameters
    ----------
    G : numpy.ndarray, shape (3, 3)
        Projective homography, any scale.
    A : numpy.ndarray, shape (3, 3)
        Camera intrinsics.
    A_inv : numpy.ndarray, optional
        ``inv(A)`` if already known.
    m_ref : numpy.ndarray, shape (N, 3), optional
        Normalized reference coordinates used for the sign; the first row if omitted
        is ``(0, 0, 1)``.
    """
    if A_inv is None:
        A_inv = np.linalg.inv(A)
    H = A_inv @ G @ A
    if not np.all(np.isfinite(H)):
        raise DecompositionError("homography contains NaN or inf")
    _, w, _ = cv2.eigen(H.T @ H)
    s2 = float(w[1, 0])
    if s2 <= 1e-300:
        raise DecompositionError("singular homography")
    H /= math.sqrt(s2)
    z = H[2] @ (m_ref.T if m_ref is not None else np.array([0.0, 0.0, 1.0]))
    if np.all(z < 0.0):
        H = -H
    elif not np.all(z > 0.0):
        raise DecompositionError("the homography maps some reference points behind the camera")
    return H


@dataclass(frozen=True)
class HomographySolution:
    """One candidate of ``H = R + t n^T``: rotation, scaled translation and normal.

    Attributes
    ----------
    R : numpy.ndarray, shape (3, 3)
        Rotation of the reference frame F* relative to the current frame F.
    t : numpy.ndarray, shape (3,)
        ``x_f / d*``, expressed in F.
    n : numpy.ndarray, shape (3,)
        Unit normal ``n*`` of the plane, expressed in F*.
    visible : bool
        Whether the plane lies in front of the reference camera (``n^T m_i* > 0``).
    """

    R: np.ndarray
    t: np.ndarray
    n: np.ndarray
    visible: bool


def _decompose(H: np.ndarray, m_ref: list, eig: tuple | None = None) -> list[tuple]:
    """Candidates ``(R, t, n, visible)`` as nested lists; ``[]`` for a pure rotation.

    ``eig = (w, V)`` may give the eigen-decomposition of ``H^T H`` (descending, rows)."""
    if eig is None:
        _, w, V = cv2.eigen(H.T @ H)  # descending: s1^2 >= s2^2 = 1 >= s3^2
        w, V = w.ravel().tolist(), V.tolist()
    else:
        w, V = eig
    s1, s3 = max(w[0], 1.0), min(w[2], 1.0)
    if s1 - s3 < 1e-12:
        return []
    h = H.tolist()
    v1, v2, v3 = V
    a, b, c = math.sqrt(1.0 - s3), math.sqrt(s1 - 1.0), math.sqrt(s1 - s3)
    (h00, h01, h02), (h10, h11, h12), (h20, h21, h22) = h
    p0, p1, p2 = v2
    # H v2
    g0 = h00 * p0 + h01 * p1 + h02 * p2
    g1 = h10 * p0 + h11 * p1 + h12 * p2
    g2 = h20 * p0 + h21 * p1 + h22 * p2
    out = []
    for sb in (b, -b):
        u0, u1, u2 = (a * v1[0] + sb * v3[0]) / c, (a * v1[1] + sb * v3[1]) / c, \
            (a * v1[2] + sb * v3[2]) / c
        k0 = h00 * u0 + h01 * u1 + h02 * u2  # H u
        k1 = h10 * u0 + h11 * u1 + h12 * u2
        k2 = h20 * u0 + h21 * u1 + h22 * u2
        n0, n1, n2 = p1 * u2 - p2 * u1, p2 * u0 - p0 * u2, p0 * u1 - p1 * u0  # v2 x u
        w0, w1, w2 = g1 * k2 - g2 * k1, g2 * k0 - g0 * k2, g0 * k1 - g1 * k0  # Hv2 x Hu
        # R = W U^T with U = [v2, u, v2 x u], W = [H v2, H u, H v2 x H u]
        R = [[g * p0 + k * u0 + w * n0, g * p1 + k * u1 + w * n1, g * p2 + k * u2 + w * n2]
             for g, k, w in ((g0, k0, w0), (g1, k1, w1), (g2, k2, w2))]
        r0, r1, r2 = R
        # t = (H - R) n
        t = [(h00 - r0[0]) * n0 + (h01 - r0[1]) * n1 + (h02 - r0[2]) * n2,
             (h10 - r1[0]) * n0 + (h11 - r1[1]) * n1 + (h12 - r1[2]) * n2,
             (h20 - r2[0]) * n0 + (h21 - r2[1]) * n1 + (h22 - r2[2]) * n2]
        side = [m0 * n0 + m1 * n1 + m2 * n2 for m0, m1, m2 in m_ref]
        n = [n0, n1, n2]
        out.append((R, t, n, min(side) > 0.0))
        out.append((R, [-t[0], -t[1], -t[2]], [-n0, -n1, -n2], max(side) < 0.0))
    return out


def decompose_homography(H: np.ndarray, m_ref: np.ndarray,
                         normal_prior: np.ndarray | None = None) -> list[HomographySolution]:
    """All solutions ``(R, x_f/d*, n*)`` of a Euclidean homography, (2-4).

    Uses the SVD construction of Ma, Soatto, Kosecka and Sastry (Algorithm 5.2):
    four solutions, of which at most two put the plane in front of the reference
    camera. A pure rotation (``x_f = 0``) returns one solution ``R = H`` with
    ``t = 0`` and the normal prior (or NaN).

    Parameters
    ----------
    H : numpy.ndarray, shape (3, 3)
        Normalized Euclidean homography (middle singular value 1).
    m_ref : numpy.ndarray, shape (N, 3)
        Normalized reference coordinates ``m_i*``, for the visibility test.
    normal_prior : numpy.ndarray, shape (3,), optional
        Normal reported in the pure-rotation case.

    Returns
    -------
    list of HomographySolution
    """
    cands = _decompose(H, np.asarray(m_ref).tolist())
    if not cands:
        n = np.full(3, np.nan) if normal_prior is None else np.asarray(normal_prior, float)
        return [HomographySolution(project_to_so3(H), np.zeros(3), n, True)]
    return [HomographySolution(np.array(R), np.array(t), np.array(n), vis)
            for R, t, n, vis in cands]


def select_solution(solutions: list[HomographySolution], normal_prior: np.ndarray | None = None,
                    previous_R: np.ndarray | None = None) -> HomographySolution:
    """Pick the physical solution of a decomposition.

    Order of the tests: the plane in front of the reference camera (positive
    depths), then the normal closest to ``normal_prior`` (n* is constant), then the
    rotation closest to ``previous_R`` (continuity with the previous tick).

    Raises
    ------
    DecompositionError
        If no candidate is visible, or two remain and no prior decides.
    """
    cands = [s for s in solutions if s.visible]
    if not cands:
        raise DecompositionError("no solution puts the plane in front of the reference camera")
    if len(cands) == 1:
        return cands[0]
    if normal_prior is not None:
        return max(cands, key=lambda s: float(s.n @ normal_prior))
    if previous_R is not None:
        return max(cands, key=lambda s: float(np.trace(s.R @ previous_R.T)))
    raise DecompositionError(
        "two physically valid decompositions; give a normal prior or a second view"
    )


def depth_ratios(H: np.ndarray, m_ref: np.ndarray, m_cur: np.ndarray | None = None,
                 out: np.ndarray | None = None) -> np.ndarray:
    """Depth ratios ``alpha_i = z_i* / z_i`` from ``m_i = alpha_i H m_i*``, (2-4).

    With ``m_cur`` given, the least-squares ratio along each ray is returned; else
    ``1 / (H m_i*)_z``.
    """
    Hm = m_ref @ H.T
    if m_cur is None:
        return np.divide(1.0, Hm[:, 2], out=out)
    num = (m_cur * Hm).sum(axis=1)
    return np.divide(num, (Hm * Hm).sum(axis=1), out=out)


def estimate_reference_normal(A: np.ndarray, p_ref: np.ndarray, images: list[np.ndarray],
                              min_translation: float = 1e-3) -> np.ndarray:
    """The normal n* of the reference plane, common to several views, in F*.

    Each view's decomposition has two visible candidates; the true n* is shared by
    every view, the false ones are not.

    Parameters
    ----------
    A : numpy.ndarray, shape (3, 3)
    p_ref : numpy.ndarray, shape (N, 2)
        Reference pixels ``p*``.
    images : list of numpy.ndarray, shape (N, 2)
        Other views of the same points (e.g. the desired image sequence).
    min_translation : float
        Views whose ``||x_f / d*||`` is below this are uninformative and skipped.

    Raises
    ------
    DecompositionError
        Fewer than two informative views.
    """
    A_inv = np.linalg.inv(A)
    m_ref = _normalized(A_inv, p_ref)
    sets = []
    for p in images:
        H = euclidean_homography(projective_homography(p_ref, p), A, A_inv, m_ref)
        cands = [s for s in decompose_homography(H, m_ref) if s.visible]
        if len(cands) == 1 and np.isnan(cands[0].n).any():
            continue
        if min(np.linalg.norm(s.t) for s in cands) < min_translation:
            continue
        sets.append([s.n for s in cands])
    if len(sets) < 2:
        raise DecompositionError(
            "the plane normal is ambiguous: fewer than two views with translation; "
            "give a normal prior"
        )
    best, best_score = None, -np.inf
    for n in sets[0]:
        score = sum(max(float(n @ m) for m in others) for others in sets[1:])
        if score > best_score:
            best, best_score = n, score
    return np.asarray(best) / np.linalg.norm(best)


def _normalized(A_inv: np.ndarray, p: np.ndarray) -> np.ndarray:
    # m = A^-1 [u, v, 1]^T; A of (2-7) keeps the last row (0, 0, 1), so m_z = 1
    m = np.empty((p.shape[0], 3))
    np.matmul(p[:, :2], A_inv[:2, :2].T, out=m[:, :2])
    m[:, :2] += A_inv[:2, 2]
    m[:, 2] = 1.0
    return m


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
    """Reconstructs ``R``, ``x_f/d*`` and ``alpha_i`` of each new image against ``p*``.

    It keeps the physical branch of the decomposition: the known normal ``n*`` and
    the previous rotation select among the candidates every tick.

    Parameters
    ----------
    A : numpy.ndarray, shape (3, 3)
        Intrinsics used for the reconstruction (a best guess in Chapter 6).
    p_ref : numpy.ndarray, shape (N, 2)
        Reference pixels ``p*``.
    normal : numpy.ndarray, shape (3,), optional
        ``n*`` in F*, if known (see :func:`estimate_reference_normal`).
    """

    def __init__(self, A: np.ndarray, p_ref: np.ndarray, normal: np.ndarray | None = None):
        self.A = np.asarray(A, dtype=float)
        self.A_inv = np.linalg.inv(self.A)
        self.p_ref = check_features(p_ref, "reference features")
        self.m_ref = _normalized(self.A_inv, self.p_ref)
        self._m_ref_list = self.m_ref.tolist()
        self._C_ref = np.linalg.inv(_basis4(self.m_ref)) if len(self.p_ref) == 4 else None
        self._normal: np.ndarray | None = None
        self.normal = normal
        self.previous_R: np.ndarray | None = None

    @property
    def normal(self) -> np.ndarray | None:
        """The plane normal ``n*`` in F* (None until known)."""
        return self._normal

    @normal.setter
    def normal(self, n) -> None:
        if n is None:
            self._normal, self._plane_basis = None, None
            return
        n = np.asarray(n, dtype=float)
        n = n / np.linalg.norm(n)
        # an orthonormal basis (a1, a2, n) with a1 x a2 = n
        a1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        a1 /= np.linalg.norm(a1)
        a2 = np.cross(n, a1)
        self._normal = n
        self._plane_basis = (a1.tolist(), a2.tolist(), n.tolist())

    def homography(self, m: np.ndarray) -> np.ndarray:
        """Normalized Euclidean homography ``H`` with ``m_i ~ H m_i*``, (2-4)."""
        return self._homography(m)[0]

    def _homography(self, m: np.ndarray) -> tuple[np.ndarray, tuple]:
        if self._C_ref is not None:
            H = _basis4(m) @ self._C_ref  # exact for four points
        else:
            G = projective_homography(self.p_ref, self.p_ref_like(m), check=False)
            H = self.A_inv @ G @ self.A
        # scale: the middle singular value of R + t n^T is 1; sign: positive depths
        _, w, V = cv2.eigen(H.T @ H)
        w = w.ravel().tolist()
        if not (w[1] > 1e-300 and math.isfinite(w[0])):
            raise DecompositionError("singular homography")
        s2 = w[1]
        h20, h21, h22 = H[2].tolist()
        z = [h20 * a + h21 * b + h22 * c for a, b, c in self._m_ref_list]
        scale = 1.0 / math.sqrt(s2)
        if max(z) < 0.0:
            scale = -scale
        elif not min(z) > 0.0:
            raise DecompositionError("the homography maps some reference points behind the camera")
        H *= scale
        return H, ([x / s2 for x in w], V.tolist())

    def p_ref_like(self, m: np.ndarray) -> np.ndarray:
        """Pixels of normalized coordinates ``m`` (the inverse of the normalization)."""
        return m[:, :2] @ self.A[:2, :2].T + self.A[:2, 2]

    def reconstruct(self, p: np.ndarray, check: bool = True) -> Reconstruction:
        """Reconstruction of the view with pixels ``p`` (N, 2).

        Raises
        ------
        GeometryError
            On bad or degenerate input, or an ambiguous decomposition.
        """
        if check:
            p = check_features(p, "current features")
            if p.shape[0] != self.p_ref.shape[0]:
                raise InvalidMeasurementError(
                    f"expected {self.p_ref.shape[0]} feature points, got {p.shape[0]}"
                )
        m = _normalized(self.A_inv, p)
        if self._C_ref is not None and self.normal is not None:
            fast = self._known_normal(_basis4(m) @ self._C_ref)
            if fast is not None:
                H, R, t = fast
                return Reconstruction(R, t, self.normal, self._alpha(H, m), H, m)
        H, eig = self._homography(m)
        sol = self._select(H, eig)
        return Reconstruction(sol[0], sol[1], sol[2], self._alpha(H, m), H, m)

    def _alpha(self, H: np.ndarray, m: np.ndarray) -> np.ndarray:
        # (2-4): alpha_i = z_i*/z_i along each ray (least squares), m_i = alpha_i H m_i*
        (h00, h01, h02), (h10, h11, h12), (h20, h21, h22) = H.tolist()
        out = []
        for (a, b, c), (x, y, z) in zip(self._m_ref_list, m.tolist(), strict=True):
            u = h00 * a + h01 * b + h02 * c
            v = h10 * a + h11 * b + h12 * c
            w = h20 * a + h21 * b + h22 * c
            out.append((x * u + y * v + z * w) / (u * u + v * v + w * w))
        if not min(out) > 0.0:
            raise DecompositionError("non-positive depth ratio")
        return np.array(out)

    def _known_normal(self, H_raw: np.ndarray) -> tuple | None:
        """``(H, R, x_f/d*)`` from an unscaled homography when ``n*`` is known.

        For ``a`` orthogonal to ``n*``, ``H a = R a`` (2-4): two such directions fix R,
        their length fixes the scale of H, and positive depths its sign. The unique
        solution on the known normal is the physical branch, so no decomposition is
        needed. Returns None when ``H`` does not fit the normal (then the caller
        decomposes).
        """
        a1, a2, n = self._plane_basis
        (h00, h01, h02), (h10, h11, h12), (h20, h21, h22) = H_raw.tolist()
        g = [h00 * a1[0] + h01 * a1[1] + h02 * a1[2], h10 * a1[0] + h11 * a1[1] + h12 * a1[2],
             h20 * a1[0] + h21 * a1[1] + h22 * a1[2]]
        k = [h00 * a2[0] + h01 * a2[1] + h02 * a2[2], h10 * a2[0] + h11 * a2[1] + h12 * a2[2],
             h20 * a2[0] + h21 * a2[1] + h22 * a2[2]]
        lg = math.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])
        lk = math.sqrt(k[0] * k[0] + k[1] * k[1] + k[2] * k[2])
        if not (lg > 0.0 and lk > 0.0 and math.isfinite(lg + lk)):
            return None
        # H a1 and H a2 must be orthogonal and of equal length (a rotation of a1, a2)
        gk = g[0] * k[0] + g[1] * k[1] + g[2] * k[2]
        if abs(lg - lk) > 1e-6 * lg or abs(gk) > 1e-6 * lg * lk:
            return None
        z = [h20 * a + h21 * b + h22 * c for a, b, c in self._m_ref_list]
        lam = math.sqrt(lg * lk)
        if max(z) < 0.0:
            lam = -lam
        elif not min(z) > 0.0:
            return None
        b1 = [x / lg for x in g]
        d = b1[0] * k[0] + b1[1] * k[1] + b1[2] * k[2]
        b2 = [k[0] - d * b1[0], k[1] - d * b1[1], k[2] - d * b1[2]]
        l2 = math.sqrt(b2[0] * b2[0] + b2[1] * b2[1] + b2[2] * b2[2])
        b2 = [x / l2 for x in b2]
        if lam < 0.0:  # H a = R a after the sign flip
            b1, b2 = [-x for x in b1], [-x for x in b2]
        b3 = [b1[1] * b2[2] - b1[2] * b2[1], b1[2] * b2[0] - b1[0] * b2[2],
              b1[0] * b2[1] - b1[1] * b2[0]]
        # R = b1 a1^T + b2 a2^T + b3 n^T, so R n = b3
        R = np.array([[b1[0] * a1[0] + b2[0] * a2[0] + b3[0] * n[0],
                       b1[0] * a1[1] + b2[0] * a2[1] + b3[0] * n[1],
                       b1[0] * a1[2] + b2[0] * a2[2] + b3[0] * n[2]],
                      [b1[1] * a1[0] + b2[1] * a2[0] + b3[1] * n[0],
                       b1[1] * a1[1] + b2[1] * a2[1] + b3[1] * n[1],
                       b1[1] * a1[2] + b2[1] * a2[2] + b3[1] * n[2]],
                      [b1[2] * a1[0] + b2[2] * a2[0] + b3[2] * n[0],
                       b1[2] * a1[1] + b2[2] * a2[1] + b3[2] * n[1],
                       b1[2] * a1[2] + b2[2] * a2[2] + b3[2] * n[2]]])
        H = H_raw / lam
        # (2-4): (H - R) n* = x_f/d*, since n*^T n* = 1
        t = np.array(((h00 * n[0] + h01 * n[1] + h02 * n[2]) / lam - b3[0],
                      (h10 * n[0] + h11 * n[1] + h12 * n[2]) / lam - b3[1],
                      (h20 * n[0] + h21 * n[1] + h22 * n[2]) / lam - b3[2]))
        self.previous_R = R
        return H, R, t

    def _select(self, H: np.ndarray, eig: tuple | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cands = [c for c in _decompose(H, self._m_ref_list, eig) if c[3]]
        if not cands and np.linalg.norm(H - project_to_so3(H)) < 1e-9:
            # pure rotation: x_f = 0, the normal is unobservable
            n = self.normal if self.normal is not None else np.full(3, np.nan)
            R = project_to_so3(H)
            self.previous_R = R
            return R, np.zeros(3), n
        if not cands:
            raise DecompositionError("no solution puts the plane in front of the reference camera")
        if len(cands) > 1:
            if self.normal is not None:
                nn = self.normal.tolist()
                best = max(cands, key=lambda c: c[2][0] * nn[0] + c[2][1] * nn[1] + c[2][2] * nn[2])
            elif self.previous_R is not None:
                pr = self.previous_R
                best = max(cands, key=lambda c: float(np.sum(np.array(c[0]) * pr)))
            else:
                raise DecompositionError(
                    "two physically valid decompositions; give a normal prior or a second view"
                )
        else:
            best = cands[0]
        R, t, n = np.array(best[0]), np.array(best[1]), np.array(best[2])
        if self.normal is None:
            self.normal = n
        self.previous_R = R
        return R, t, n


_I3 = np.eye(3)


def _basis4(m: np.ndarray) -> np.ndarray:
    """Matrix ``B`` mapping the projective basis to four points: ``B = [l1 m1, l2 m2, l3 m3]``
    with ``[m1 m2 m3] l = m4``."""
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2), (d0, d1, d2) = m[:4].tolist()
    # Cramer's rule for [a b c] l = d
    det = a0 * (b1 * c2 - b2 * c1) - b0 * (a1 * c2 - a2 * c1) + c0 * (a1 * b2 - a2 * b1)
    if abs(det) < 1e-14:
        raise DegenerateFeaturesError("three of the four feature points are collinear")
    l1 = (d0 * (b1 * c2 - b2 * c1) - b0 * (d1 * c2 - d2 * c1) + c0 * (d1 * b2 - d2 * b1)) / det
    l2 = (a0 * (d1 * c2 - d2 * c1) - d0 * (a1 * c2 - a2 * c1) + c0 * (a1 * d2 - a2 * d1)) / det
    l3 = (a0 * (b1 * d2 - b2 * d1) - b0 * (a1 * d2 - a2 * d1) + d0 * (a1 * b2 - a2 * b1)) / det
    return np.array([[l1 * a0, l2 * b0, l3 * c0], [l1 * a1, l2 * b1, l3 * c1],
                     [l1 * a2, l2 * b2, l3 * c2]])
