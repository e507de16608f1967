"""Central catadioptric camera: the unified sphere model of Chapter 5, (5-1)-(5-17).

A point ``m_bar = (x, y, z)`` in the frame F of the single effective viewpoint is
projected on the unit sphere, ``m_s = m_bar / L`` (5-1), (5-2), then from the
reprojection centre a distance ``xi`` behind the viewpoint onto the normalized plane,
``m_p = (x, y) / (z + xi L)`` (5-3), (5-4), and into pixels by ``p = A m_p`` (5-17).
:meth:`CatadioptricCamera.lift` inverts the map back onto the sphere (5-6).

Visible region (stated precisely)
---------------------------------
With ``theta`` the angle between a point's ray and the optical axis (``cos theta =
z / L``):

1. *Model condition* (5-6): ``z / L + xi > 0``, that is ``theta < arccos(-xi)``; for
   ``0 < xi <= 1`` more than a hemisphere, so points with ``z < 0`` are imaged. Outside
   it (or at the viewpoint): :class:`~armservo.errors.PointsBehindCameraError`. Inside,
   the map is a bijection (``r = sin(theta) / (cos(theta) + xi)`` increases with theta).
2. *Image bounds* (our choice, the dissertation is silent): the mirror's rim,
   ``theta <= rim_angle``, and the sensor rectangle ``[0, w] x [0, h]``. Outside:
   :class:`~armservo.errors.FeaturesOutOfViewError`. ``rim_angle`` defaults to
   ``min(105 deg, arccos(-xi) - 1 deg)``.

Homography on the sphere (5-16): ``m_s = alpha H m_s*`` with ``H = R + (x_f/d*) n*^T``
and ``alpha_i = L_i* / L_i``: the four-point basis or the DLT of
:mod:`armservo.geometry.projective` on the rays, scaled to a unit middle singular
value, decomposed by :func:`~armservo.geometry.homography.decompose_2_4`. Since
``||m_s|| = 1``, ``alpha_i = 1 / ||H m_si*||``; the pinhole depth ratio is ``beta_i =
z_i*/z_i = alpha_i (z_i*/L_i*) / (z_i/L_i)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo.errors import (
    CameraParameterError,
    DecompositionError,
    FeaturesOutOfViewError,
    InsufficientFeaturesError,
    InvalidMeasurementError,
    PointsBehindCameraError,
)
from armservo.geometry.camera import (
    as_array,
    as_matrix3,
    as_pixels,
    as_points,
    as_scalar,
    in_image_kernel,
    normalize_2_6,
    validate_intrinsics,
    validate_resolution,
)
from armservo.geometry.homography import (
    _decompose_homography,
    _select_solution,
    decompose_homography,
    plane_basis,
    shared_normal,
)
from armservo.geometry.linalg3 import all_finite, dot
from armservo.geometry.projective import (
    COLLINEAR_TOL,
    ReferenceHomography,
    point_homography,
    projective_basis,
)
from armservo.geometry.rotations import project_to_so3

__all__ = [
    "DEFAULT_RIM_ANGLE",
    "validate_xi",
    "project_5_17",
    "lift_5_6",
    "CatadioptricCamera",
    "check_sphere_points",
    "sphere_homography",
    "normalize_sphere_homography",
    "sphere_depth_ratios",
    "pinhole_depth_ratios",
    "estimate_sphere_normal",
    "SphereReconstruction",
    "SphereReconstructor",
]

DEFAULT_RIM_ANGLE = math.radians(105.0)


def validate_xi(xi: float) -> float:
    """Check the mirror parameter ``0 < xi <= 1`` (Section 5.2) and return it as a float.

    Raises
    ------
    CameraParameterError
        If ``xi`` is not a finite number in ``(0, 1]``.
    """
    xi = as_scalar(xi, "mirror parameter xi", error=CameraParameterError)
    if not 0.0 < xi <= 1.0:
        raise CameraParameterError(f"the mirror parameter needs 0 < xi <= 1 (5-6), got {xi!r}")
    return xi


@kernel
def project_5_17(A: np.ndarray, xi: float, X: np.ndarray, cos_rim: float, width: float,
                 height: float, eps: float, check_bounds: bool) -> tuple[int, np.ndarray]:
    """Pixels of points in the viewpoint frame: ``m_p = (x, y) / (z + xi L)`` (5-4),
    ``p = A m_p`` (5-17).

    Returns
    -------
    status : int
        ``OK``, ``NONFINITE``, ``BEHIND`` (``z/L + xi <= eps`` or ``L <= eps``) or
        ``OUT_OF_VIEW`` (beyond the rim or off the sensor).
    p : numpy.ndarray, shape (N, 2)
    """
    n = X.shape[0]
    p = np.empty((n, 2))
    if not all_finite(X):
        return st.NONFINITE, p
    rim = False
    for i in range(n):
        x, y, z = X[i, 0], X[i, 1], X[i, 2]
        L = math.sqrt(x * x + y * y + z * z)  # (5-2)
        den = z + xi * L  # (5-4): L (z/L + xi)
        if not (den > eps * L and L > eps):
            return st.BEHIND, p
        rim = rim or not z >= cos_rim * L
        mx, my = x / den, y / den  # (5-4)
        p[i, 0] = A[0, 0] * mx + A[0, 1] * my + A[0, 2]  # (5-17)
        p[i, 1] = A[1, 1] * my + A[1, 2]
    if check_bounds and (rim or not in_image_kernel(p, width, height)):
        return st.OUT_OF_VIEW, p
    return st.OK, p


@kernel
def lift_5_6(A_inv: np.ndarray, xi: float, p: np.ndarray) -> tuple[int, np.ndarray]:
    """Unit-sphere points of pixels, (5-17) then (5-6): ``m_s = (lam mx, lam my, lam - xi)``,
    ``lam = (xi + sqrt(1 + (1 - xi^2) r^2)) / (1 + r^2)``, ``r^2 = mx^2 + my^2``."""
    if not all_finite(p):
        return st.NONFINITE, np.zeros((p.shape[0], 3))
    m = normalize_2_6(A_inv, p)
    for i in range(p.shape[0]):
        r2 = m[i, 0] * m[i, 0] + m[i, 1] * m[i, 1]
        lam = (xi + math.sqrt(1.0 + (1.0 - xi * xi) * r2)) / (1.0 + r2)  # (5-6)
        m[i, 0] *= lam
        m[i, 1] *= lam
        m[i, 2] = lam - xi
    return st.OK, m


class CatadioptricCamera:
    """A calibrated central catadioptric camera, unified sphere model (5-1)-(5-17).

    Same interface as :class:`armservo.geometry.camera.PinholeCamera`, plus
    :meth:`lift` back onto the unit sphere (5-6). See the module docstring for the
    visible region.

    Parameters
    ----------
    A : array_like, shape (3, 3)
        Intrinsics of camera and mirror (5-17).
    xi : float
        Mirror parameter, ``0 < xi <= 1`` (1: parabolic mirror).
    resolution : (int, int)
        Sensor width and height in pixels.
    rim_angle : float, optional
        Largest angle off the optical axis the rim lets through, rad,
        ``0 < rim_angle < arccos(-xi)``.
    min_denominator : float
        Smallest ``z/L + xi`` accepted (relative), and smallest range ``L`` (m).

    Raises
    ------
    CameraParameterError
        Bad ``A``, ``xi``, resolution or rim angle.
    """

    model = "catadioptric"

    def __init__(self, A: np.ndarray, xi: float, resolution: Sequence[int],
                 rim_angle: float | None = None, min_denominator: float = 1e-9):
        self.A = validate_intrinsics(A)
        self.xi = validate_xi(xi)
        self.resolution = validate_resolution(resolution)
        self.max_angle = math.acos(-self.xi)  # model limit (open bound)
        if rim_angle is None:
            rim_angle = min(DEFAULT_RIM_ANGLE, self.max_angle - math.radians(1.0))
        rim_angle = as_scalar(rim_angle, "rim_angle", error=CameraParameterError)
        if not 0.0 < rim_angle < self.max_angle:
            raise CameraParameterError(
                f"rim_angle must lie in (0, arccos(-xi)) = (0, {math.degrees(self.max_angle):.2f}"
                f" deg), got {math.degrees(rim_angle)}")
        self.rim_angle = rim_angle
        self._cos_rim = math.cos(rim_angle)
        self.rim_radius = math.sin(rim_angle) / (self._cos_rim + self.xi)  # r = sin/(cos + xi)
        self.min_denominator = as_scalar(min_denominator, "min_denominator", positive=True,
                                         error=CameraParameterError)
        self.A_inv = np.linalg.inv(self.A)

    # -- projection ---------------------------------------------------------------
    def project(self, points: np.ndarray, check_bounds: bool = True,
                out: np.ndarray | None = None) -> np.ndarray:
        """Pixels of 3-D points in the viewpoint frame, (5-1)-(5-4), (5-17).

        Raises
        ------
        PointsBehindCameraError
            ``z/L + xi <= 0``: the ray cannot be imaged (model condition of (5-6)).
        FeaturesOutOfViewError
            Beyond the rim angle or outside the sensor.
        InvalidMeasurementError
            NaN, inf or a wrong shape.
        """
        X = as_points(points, 3, "points")
        w, h = self.resolution
        status, p = project_5_17(self.A, self.xi, X, self._cos_rim, float(w), float(h),
                                 self.min_denominator, check_bounds)
        if status != st.OK:
            self._raise(status, X, p)
        if out is None:
            return p
        out[...] = p
        return out

    def _raise(self, status: int, X: np.ndarray, p: np.ndarray) -> None:
        if status == st.NONFINITE:
            raise InvalidMeasurementError("points contain NaN or inf")
        L = np.linalg.norm(X, axis=1)
        ang = np.degrees(np.arccos(np.clip(X[:, 2] / np.maximum(L, 1e-300), -1.0, 1.0)))
        if status == st.BEHIND:
            eps = self.min_denominator
            bad = np.flatnonzero(~((X[:, 2] + self.xi * L > eps * L) & (L > eps)))
            raise PointsBehindCameraError(
                f"feature point(s) {(bad + 1).tolist()} outside the catadioptric model's "
                f"region z/L + xi > 0 (angle off axis {np.round(ang[bad], 2).tolist()} deg >= "
                f"{math.degrees(self.max_angle):.2f} deg)")
        rim = np.flatnonzero(~(X[:, 2] >= self._cos_rim * L))
        if rim.size:
            raise FeaturesOutOfViewError(
                f"feature point(s) {(rim + 1).tolist()} beyond the mirror rim: "
                f"{np.round(ang[rim], 2).tolist()} deg off axis > "
                f"{math.degrees(self.rim_angle):.2f} deg")
        self._check_rectangle(p)

    def angle_off_axis(self, points: np.ndarray) -> np.ndarray:
        """Angle between each point's ray and the optical axis, rad, shape (N,).

        Raises
        ------
        InvalidMeasurementError
            Not (N, 3) finite points, or a point at the viewpoint (no ray).
        """
        points = as_points(points, 3, "points")
        L = np.linalg.norm(points, axis=1)
        if not np.all(L > 0.0):
            raise InvalidMeasurementError("points: a point at the viewpoint has no ray")
        return np.arccos(np.clip(points[:, 2] / L, -1.0, 1.0))

    # -- image bounds -------------------------------------------------------------
    def _in_rectangle(self, uv: np.ndarray) -> np.ndarray:
        w, h = self.resolution
        return (uv[:, 0] >= 0.0) & (uv[:, 0] <= w) & (uv[:, 1] >= 0.0) & (uv[:, 1] <= h)

    def _check_rectangle(self, uv: np.ndarray) -> None:
        inside = self._in_rectangle(uv)
        if not inside.all():
            w, h = self.resolution
            bad = np.flatnonzero(~inside)
            raise FeaturesOutOfViewError(
                f"feature point(s) {(bad + 1).tolist()} left the {w}x{h} sensor: "
                f"{np.round(uv[bad], 1).tolist()} px")

    def in_image(self, uv: np.ndarray) -> np.ndarray:
        """Boolean mask of the pixels inside the mirror rim and the sensor rectangle.

        Raises
        ------
        InvalidMeasurementError
            Not pixels (:func:`~armservo.geometry.camera.as_pixels`).
        """
        uv = as_pixels(uv)
        m = self.normalize(uv)
        r2 = m[:, 0] ** 2 + m[:, 1] ** 2
        return self._in_rectangle(uv) & (r2 <= self.rim_radius ** 2 * (1.0 + 1e-12))

    def check_in_image(self, uv: np.ndarray) -> None:
        """Raise :class:`FeaturesOutOfViewError` if a pixel lies outside the visible image.

        Raises
        ------
        FeaturesOutOfViewError, InvalidMeasurementError
        """
        uv = as_pixels(uv)
        self._check_rectangle(uv)
        inside = self.in_image(uv)
        if not np.all(inside):
            bad = np.flatnonzero(~inside)
            raise FeaturesOutOfViewError(f"pixel(s) {(bad + 1).tolist()} beyond the mirror rim")

    def margin(self, uv: np.ndarray) -> float:
        """Smallest distance of the pixels to the sensor border or the rim circle, px.

        Raises
        ------
        InvalidMeasurementError
            Not pixels, or none.
        """
        uv = as_pixels(uv)
        if not uv.shape[0]:
            raise InvalidMeasurementError("margin: no pixels")
        w, h = self.resolution
        rect = np.minimum.reduce([uv[:, 0], w - uv[:, 0], uv[:, 1], h - uv[:, 1]])
        m = self.normalize(uv)
        rim = (self.rim_radius - np.hypot(m[:, 0], m[:, 1])) * min(self.A[0, 0], self.A[1, 1])
        return float(np.min(np.minimum(rect, rim)))

    def corners(self) -> np.ndarray:
        """Pixel corners of the sensor, shape (4, 2), clockwise from the top left."""
        w, h = self.resolution
        return np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])

    def half_fov(self) -> float:
        """Largest angle off the optical axis seen in the image (the rim caps it), rad."""
        s = self.lift(self.corners())
        return float(min(self.rim_angle, np.max(np.arccos(np.clip(s[:, 2], -1.0, 1.0)))))

    def view_half_angle(self) -> float:
        """Smallest angle off the optical axis to the image border or the rim, rad."""
        w, h = self.resolution
        u0, v0 = self.A[0, 2], self.A[1, 2]
        s = self.lift(np.array([[0.0, v0], [w, v0], [u0, 0.0], [u0, h]]))
        return float(min(self.rim_angle, np.min(np.arccos(np.clip(s[:, 2], -1.0, 1.0)))))

    # -- back-projection ----------------------------------------------------------
    def normalize(self, uv: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Normalized coordinates ``m_p = A^-1 p`` of pixels, (5-17), rows ``(mx, my, 1)``.

        Raises
        ------
        InvalidMeasurementError
            Not pixels (:func:`~armservo.geometry.camera.as_pixels`).
        """
        m = normalize_2_6(self.A_inv, as_pixels(uv))
        if out is None:
            return m
        out[...] = m
        return out

    def lift(self, uv: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Unit-sphere points ``m_s`` of pixels, (5-17) then (5-6), shape (N, 3).

        Raises
        ------
        InvalidMeasurementError
            Not pixels (:func:`~armservo.geometry.camera.as_pixels`): NaN, inf, a wrong
            shape or dtype.
        """
        status, s = lift_5_6(self.A_inv, self.xi, as_pixels(uv))
        if status != st.OK:
            raise InvalidMeasurementError("pixels: NaN or inf")
        if out is None:
            return s
        out[...] = s
        return out

    def __repr__(self) -> str:
        return (f"CatadioptricCamera(A={self.A.tolist()}, xi={self.xi}, "
                f"resolution={self.resolution}, rim_angle={math.degrees(self.rim_angle):.2f} deg)")


# --- homography on the sphere (5-16) -------------------------------------------------
def check_sphere_points(s: np.ndarray, name: str = "sphere points") -> np.ndarray:
    """Validate unit-sphere feature points for a homography and return them (N, 3).

    Two rays closer than :data:`~armservo.geometry.projective.COLLINEAR_TOL` coincide;
    some four rays (the first four tried first) must pass the projective basis test,
    i.e. no three features collinear in space.

    Raises
    ------
    InvalidMeasurementError
        Wrong shape, NaN/inf, or rows that are not unit vectors.
    InsufficientFeaturesError
        Fewer than 4 points.
    DegenerateFeaturesError
        Coincident rays, or no 4 rays in general position.
    """
    s = as_points(s, 3, name)
    n = s.shape[0]
    if n < 4:
        raise InsufficientFeaturesError(f"{name}: a homography needs at least 4 points, got {n}")
    if np.abs(np.linalg.norm(s, axis=1) - 1.0).max() > 1e-9:
        raise InvalidMeasurementError(f"{name}: rows must be unit vectors (5-1)")
    d = np.linalg.norm(s[:, None] - s[None], axis=2) + 2.0 * np.eye(n)
    if d.min() <= COLLINEAR_TOL:
        i, j = np.unravel_index(np.argmin(d), d.shape)
        st.raise_for(st.DEGENERATE, name, f"rays {min(i, j) + 1} and {max(i, j) + 1} coincide")
    from itertools import combinations

    if projective_basis(s[:4])[0] != st.OK and not any(
            projective_basis(s[list(c)])[0] == st.OK for c in combinations(range(n), 4)):
        st.raise_for(st.DEGENERATE, name,
                     "no 4 rays in general position (three features collinear in space)")
    return s


def sphere_homography(s_ref: np.ndarray, s_cur: np.ndarray, check: bool = True) -> np.ndarray:
    """Homography ``G`` with ``s_cur ~ G s_ref`` from sphere points, (5-16), ``||G||_F = 1``.

    Four rays: the projective basis; more: the DLT on rays (no normalization needed).

    ``check = False`` skips the degeneracy tests of :func:`check_sphere_points` (the
    conversion is always done).

    Raises
    ------
    GeometryError
        Bad or degenerate input.
    """
    if check:
        s_ref = check_sphere_points(s_ref, "reference sphere points")
        s_cur = check_sphere_points(s_cur, "current sphere points")
    else:
        s_ref = as_points(s_ref, 3, "reference sphere points")
        s_cur = as_points(s_cur, 3, "current sphere points")
        if s_ref.shape[0] < 4:
            raise InsufficientFeaturesError(
                f"a homography needs at least 4 points, got {s_ref.shape[0]}")
    if s_ref.shape != s_cur.shape:
        raise InvalidMeasurementError(
            f"point sets differ in size: {s_ref.shape[0]} vs {s_cur.shape[0]}")
    status, G = point_homography(s_ref, s_cur, False)
    st.raise_for(status, "sphere homography")
    return G / np.linalg.norm(G)


@kernel
def scale_sphere_5_16(G: np.ndarray, s_ref: np.ndarray, s_cur: np.ndarray):
    """``H`` from ``G`` up to scale: unit middle singular value, and the sign that makes
    every depth ratio ``alpha_i`` positive, ``m_si . (H m_si*) > 0``. Returns
    ``(status, H)``."""
    if not all_finite(G):
        return st.NONFINITE, G
    w = np.linalg.eigvalsh(G.T @ G)  # ascending
    if not (w[1] > 1e-300 and w[0] > 1e-24 * w[2]):
        return st.SINGULAR, G
    H = G / math.sqrt(w[1])
    pos, neg = 0, 0
    for i in range(s_ref.shape[0]):
        side = dot(s_cur[i], H @ s_ref[i])
        pos += side > 0.0
        neg += side < 0.0
    if neg == s_ref.shape[0]:
        return st.OK, -H
    if pos != s_ref.shape[0]:
        return st.NEGATIVE_DEPTH, H
    return st.OK, H


def normalize_sphere_homography(G: np.ndarray, s_ref: np.ndarray,
                                s_cur: np.ndarray) -> np.ndarray:
    """Euclidean homography ``H = R + (x_f/d*) n*^T`` from ``G`` up to scale, (5-15), (5-16).

    Raises
    ------
    InvalidMeasurementError
        Malformed ``G`` (shape, dtype, NaN, inf, out of range) or sphere points (two sets
        of different sizes).
    DecompositionError
        Singular ``G``, or depth ratios of both signs.
    """
    G = as_matrix3(G, "sphere homography")
    s_ref = as_points(s_ref, 3, "reference sphere points")
    s_cur = as_points(s_cur, 3, "current sphere points", rows=s_ref.shape[0])
    return _normalize_sphere_homography(G, s_ref, s_cur)


def _normalize_sphere_homography(G: np.ndarray, s_ref: np.ndarray,
                                 s_cur: np.ndarray) -> np.ndarray:
    """:func:`normalize_sphere_homography` of checked arrays."""
    status, H = scale_sphere_5_16(G, s_ref, s_cur)
    st.raise_for(status, "sphere homography", "the homography gives depth ratios of both "
                 "signs" if status == st.NEGATIVE_DEPTH else "")
    return H


def sphere_depth_ratios(H: np.ndarray, s_ref: np.ndarray,
                        out: np.ndarray | None = None) -> np.ndarray:
    """Depth ratios ``alpha_i = L_i*/L_i = 1 / ||H m_si*||`` on the sphere, (5-16).

    Raises
    ------
    InvalidMeasurementError
        Malformed ``H`` or ``s_ref``.
    DecompositionError
        A ray that ``H`` maps to zero (an infinite ratio).
    """
    H = as_matrix3(H, "sphere homography")
    return _sphere_depth_ratios(H, as_points(s_ref, 3, "reference sphere points"), out)


def _sphere_depth_ratios(H: np.ndarray, s_ref: np.ndarray,
                         out: np.ndarray | None = None) -> np.ndarray:
    """:func:`sphere_depth_ratios` of checked arrays."""
    Hs = s_ref @ H.T
    L = np.sqrt((Hs * Hs).sum(axis=1))
    if not np.all((L > 0.0) & np.isfinite(L)):
        raise DecompositionError("sphere depth ratios: the homography maps a ray to zero")
    return np.divide(1.0, L, out=out)


def pinhole_depth_ratios(alpha: np.ndarray, s_ref: np.ndarray, s_cur: np.ndarray) -> np.ndarray:
    """``beta_i = z_i*/z_i = alpha_i (z_i*/L_i*) / (z_i/L_i)`` (Section 5.5.1).

    Raises
    ------
    PointsBehindCameraError
        If some ``z_i/L_i`` or ``z_i*/L_i*`` is not positive.
    InvalidMeasurementError
        Malformed arrays, or arrays of different lengths.
    """
    s_ref = as_points(s_ref, 3, "reference sphere points")
    s_cur = as_points(s_cur, 3, "current sphere points", rows=s_ref.shape[0])
    alpha = as_array(alpha, "alpha", ndim=1)
    if alpha.shape[0] != s_ref.shape[0]:
        raise InvalidMeasurementError(f"alpha: expected {s_ref.shape[0]} ratios, got "
                                      f"{alpha.shape[0]}")
    if not (np.all(s_cur[:, 2] > 0.0) and np.all(s_ref[:, 2] > 0.0)):
        raise PointsBehindCameraError("beta_i = z_i*/z_i needs z_i > 0 and z_i* > 0")
    return alpha * s_ref[:, 2] / s_cur[:, 2]


def estimate_sphere_normal(camera: CatadioptricCamera, p_ref: np.ndarray,
                           images: list[np.ndarray], min_translation: float = 1e-3
                           ) -> np.ndarray:
    """The normal ``n*`` in F*, shared by several views (the sphere version of
    :func:`armservo.geometry.homography.estimate_reference_normal`).

    Raises
    ------
    DecompositionError
        Fewer than two views with translation.
    InvalidMeasurementError
        Malformed pixels.
    """
    min_translation = as_scalar(min_translation, "min_translation")
    s_ref = camera.lift(p_ref)
    sets = []
    for p in images:
        s = camera.lift(p)
        H = normalize_sphere_homography(sphere_homography(s_ref, s), s_ref, s)
        cands = [c for c in decompose_homography(H, s_ref) if c.visible]
        if not cands or np.isnan(cands[0].n).any():
            continue
        if min(np.linalg.norm(c.t) for c in cands) < min_translation:
            continue
        sets.append([c.n for c in cands])
    return shared_normal(sets)


@dataclass
class SphereReconstruction:
    """Euclidean reconstruction of one catadioptric view against the reference, (5-16).

    Attributes
    ----------
    R : numpy.ndarray, shape (3, 3)
        Rotation of F* relative to F.
    t : numpy.ndarray, shape (3,)
        ``x_f / d*`` in F.
    n : numpy.ndarray, shape (3,)
        ``n*`` in F*.
    alpha : numpy.ndarray, shape (N,)
        ``L_i*/L_i``.
    H : numpy.ndarray, shape (3, 3)
    s : numpy.ndarray, shape (N, 3)
        Current sphere points ``m_si``.
    """

    R: np.ndarray
    t: np.ndarray
    n: np.ndarray
    alpha: np.ndarray
    H: np.ndarray
    s: np.ndarray


class SphereReconstructor:
    """``R``, ``x_f/d*`` and ``alpha_i`` of each catadioptric image against ``p*``, (5-16).

    The physical decomposition is kept by the plane in front of the reference
    viewpoint, the known normal ``n*`` and continuity with the previous rotation.

    Parameters
    ----------
    camera : CatadioptricCamera
    p_ref : numpy.ndarray, shape (N, 2)
        Reference pixels ``p*``.
    normal : numpy.ndarray, shape (3,), optional
        ``n*`` in F*, if known (see :func:`estimate_sphere_normal`).

    Raises
    ------
    InvalidMeasurementError, InsufficientFeaturesError, DegenerateFeaturesError
        Bad reference pixels, or a bad normal (wrong shape, NaN, zero).
    """

    def __init__(self, camera: CatadioptricCamera, p_ref: np.ndarray,
                 normal: np.ndarray | None = None):
        self.camera = camera
        self.p_ref = as_pixels(p_ref, "reference pixels")
        self.s_ref = check_sphere_points(camera.lift(self.p_ref), "reference sphere points")
        self.reference = ReferenceHomography(self.s_ref, False, "reference sphere points")
        self.normal = None if normal is None else plane_basis(normal)[2]
        self.previous_R: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the previous rotation (the continuity prior)."""
        self.previous_R = None

    def state(self) -> tuple:
        """What a reconstruction may change: the continuity prior and the normal."""
        return (None if self.previous_R is None else self.previous_R.copy(), self.normal)

    def restore(self, state: tuple) -> None:
        """Undo the reconstructions since :meth:`state`."""
        self.previous_R, self.normal = state

    def reconstruct(self, p: np.ndarray, check: bool = True) -> SphereReconstruction:
        """Reconstruction of the view with pixels ``p`` (N, 2).

        The continuity prior (and an unknown normal) change only when the reconstruction
        succeeds.

        Raises
        ------
        InvalidMeasurementError
            Malformed pixels, or a number other than the reference's.
        GeometryError
            Degenerate input, or no physical decomposition.
        """
        s = self.camera.lift(p)
        if s.shape[0] != self.s_ref.shape[0]:
            raise InvalidMeasurementError(
                f"expected {self.s_ref.shape[0]} feature points, got {s.shape[0]}")
        if check and s.shape[0] > 4:
            check_sphere_points(s, "current sphere points")
        # s is checked (lift): the unchecked steps of the same functions
        H = _normalize_sphere_homography(self.reference.homography(s, "current sphere points"),
                                         self.s_ref, s)
        R, t, n = self._select(H)
        alpha = _sphere_depth_ratios(H, self.s_ref)
        if self.normal is None and not np.isnan(n).any():  # accepted: learn the normal
            self.normal = n
        self.previous_R = R
        return SphereReconstruction(R, t, n, alpha, H, s)

    def _select(self, H: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        sols = _decompose_homography(H, self.s_ref, self.normal)  # H normalized above
        if len(sols) == 1:  # pure rotation: x_f = 0, n unobservable
            n = self.normal if self.normal is not None else np.full(3, np.nan)
            return project_to_so3(H), np.zeros(3), n
        best = _select_solution(sols, self.normal, self.previous_R)
        return best.R, best.t, best.n
