"""Central catadioptric camera: the unified sphere model of Chapter 5, (5-1)-(5-17).

A point ``m_bar = (x, y, z)`` in the frame F of the single effective viewpoint is
projected on the unit sphere, ``m_s = m_bar / L`` (5-1), (5-2), then from the
reprojection centre a distance ``xi`` behind the viewpoint on the optical axis onto
the normalized plane, ``m_p = (x, y) / (z + xi L)`` (5-3), (5-4), and into pixels by
``p = A m_p`` (5-17). ``lift`` inverts the map back onto the sphere (5-6).

Visible region (stated precisely)
---------------------------------
With ``theta`` the angle between a point's ray and the optical axis (``cos theta =
z / L``):

1. *Model condition* (5-6): the third element of ``m_bar_p`` must be positive,
   ``z / L + xi > 0``, that is ``theta < arccos(-xi)``. For ``0 < xi <= 1`` this is
   more than a hemisphere (``arccos(-0.8) = 143.1 deg``, ``arccos(-1) = 180 deg``):
   points with ``z < 0`` are imaged. A point outside it (or at the viewpoint) raises
   :class:`~armservo.errors.PointsBehindCameraError`. Inside it the map is a
   bijection: ``r = sin(theta) / (cos(theta) + xi)`` increases strictly with
   ``theta`` since ``dr/dtheta = (1 + xi cos theta) / (cos theta + xi)^2 > 0``.
2. *Image bounds* (our choice, the dissertation is silent): the mirror's rim limits
   the angle off the axis, ``theta <= rim_angle`` (a circle ``||m_p|| <= r_rim`` of
   normalized coordinates, an ellipse in pixels if ``A`` has unequal focal terms or a
   skew), and the sensor limits the pixels to the resolution rectangle
   ``[0, w] x [0, h]``. The visible image is the intersection of both; a point
   outside it raises :class:`~armservo.errors.FeaturesOutOfViewError`.
   ``rim_angle`` defaults to ``min(105 deg, arccos(-xi) - 1 deg)`` (a mirror that
   sees 15 deg above the horizon).

Homography on the sphere (5-16): ``m_s = alpha H m_s*`` with ``H = R + (x_f/d*) n*^T``
and ``alpha_i = L_i* / L_i``. It is estimated by a DLT on the sphere points taken as
homogeneous coordinates, scaled to a unit middle singular value, and decomposed by
:func:`armservo.geometry.homography.decompose_homography`. Since ``||m_s|| = 1`` the
depth ratio is ``alpha_i = 1 / ||H m_si*||``, and the pinhole depth ratio of the text
is ``beta_i = z_i* / z_i = alpha_i (z_i*/L_i*) / (z_i/L_i)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations

import cv2
import numpy as np

from armservo.errors import (
    CameraParameterError,
    DecompositionError,
    DegenerateFeaturesError,
    FeaturesOutOfViewError,
    InsufficientFeaturesError,
    InvalidMeasurementError,
    PointsBehindCameraError,
)
from armservo.geometry.camera import PinholeCamera, validate_intrinsics
from armservo.geometry.homography import decompose_homography
from armservo.geometry.rotations import project_to_so3

__all__ = [
    "DEFAULT_RIM_ANGLE",
    "validate_xi",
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
_SMALL = 16  # up to this many points, float math is faster than array math


def validate_xi(xi: float) -> float:
    """Check the mirror parameter ``0 < xi <= 1`` (Section 5.2) and return it as a float.

    Raises
    ------
    CameraParameterError
        If ``xi`` is not a finite number in ``(0, 1]``.
    """
    try:
        xi = float(xi)
    except (TypeError, ValueError) as exc:
        raise CameraParameterError(f"mirror parameter xi is not a number: {xi!r}") from exc
    if not math.isfinite(xi) or not 0.0 < xi <= 1.0:
        raise CameraParameterError(f"the mirror parameter needs 0 < xi <= 1 (5-6), got {xi!r}")
    return xi


class CatadioptricCamera:
    """A calibrated central catadioptric camera, unified sphere model (5-1)-(5-17).

    Same interface as :class:`armservo.geometry.camera.PinholeCamera` (``project``,
    ``A``, ``resolution``, ``in_image``, ``check_in_image``, ``half_fov``), plus
    :meth:`lift` back onto the unit sphere (5-6). See the module docstring for the
    visible region.

    Parameters
    ----------
    A : array_like, shape (3, 3)
        Intrinsics of the camera and mirror (5-17), upper triangular, positive diagonal.
    xi : float
        Mirror parameter, distance from the viewpoint to the reprojection centre on
        the unit sphere, ``0 < xi <= 1`` (1: parabolic mirror).
    resolution : (int, int)
        Sensor width and height in pixels.
    rim_angle : float, optional
        Largest angle off the optical axis the mirror's rim lets through, rad,
        ``0 < rim_angle < arccos(-xi)``. Default ``min(105 deg, arccos(-xi) - 1 deg)``.
    min_denominator : float
        Smallest ``z/L + xi`` accepted (model condition, relative), and smallest range
        ``L`` in metres.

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
        try:
            w, h = int(resolution[0]), int(resolution[1])
        except (TypeError, ValueError, IndexError) as exc:
            raise CameraParameterError(f"resolution must be (width, height), got {resolution!r}") \
                from exc
        if w <= 0 or h <= 0 or len(resolution) != 2:
            raise CameraParameterError(f"resolution must be positive, got {resolution}")
        self.resolution = (w, h)
        self.max_angle = math.acos(-self.xi)  # model limit (open bound)
        if rim_angle is None:
            rim_angle = min(DEFAULT_RIM_ANGLE, self.max_angle - math.radians(1.0))
        rim_angle = float(rim_angle)
        if not (math.isfinite(rim_angle) and 0.0 < rim_angle < self.max_angle):
            raise CameraParameterError(
                f"rim_angle must lie in (0, arccos(-xi)) = (0, {math.degrees(self.max_angle):.2f}"
                f" deg), got {math.degrees(rim_angle) if math.isfinite(rim_angle) else rim_angle}"
            )
        self.rim_angle = rim_angle
        self._cos_rim = math.cos(rim_angle)
        # normalized radius of the rim circle: r = sin / (cos + xi)
        self.rim_radius = math.sin(rim_angle) / (self._cos_rim + self.xi)
        self.min_denominator = float(min_denominator)
        self.A_inv = np.linalg.inv(self.A)
        self._pinhole = PinholeCamera(self.A, self.resolution)
        self._a11, self._a12, self._u0 = self.A[0, 0], self.A[0, 1], self.A[0, 2]
        self._a22, self._v0 = self.A[1, 1], self.A[1, 2]

    # -- projection ---------------------------------------------------------------
    def project(self, points: np.ndarray, check_bounds: bool = True,
                out: np.ndarray | None = None) -> np.ndarray:
        """Pixels of 3-D points expressed in the viewpoint frame F, (5-1)-(5-4), (5-17).

        Parameters
        ----------
        points : numpy.ndarray, shape (N, 3)
            Euclidean coordinates ``m_bar_i`` in F, m. ``z < 0`` is allowed.
        check_bounds : bool
            Raise if a feature falls outside the mirror rim or the sensor.
        out : numpy.ndarray, shape (N, 2), optional

        Returns
        -------
        numpy.ndarray, shape (N, 2)
            Pixel coordinates (u, v).

        Raises
        ------
        PointsBehindCameraError
            ``z/L + xi <= 0``: the ray cannot be imaged (model condition of (5-6)).
        FeaturesOutOfViewError
            Beyond the rim angle or outside the resolution rectangle.
        InvalidMeasurementError
            NaN, inf or a wrong shape.
        """
        points = np.asarray(points, dtype=float)
        if points.ndim != 2 or points.shape[1] != 3:
            raise InvalidMeasurementError(f"expected (N, 3) points, got shape {points.shape}")
        if points.shape[0] <= _SMALL:
            uv = self._project_small(points, check_bounds, out)
            if uv is not None:
                return uv  # else: some check failed; the array path below raises
        x, y, z = points[:, 0], points[:, 1], points[:, 2]
        L = np.sqrt(x * x + y * y + z * z)  # (5-2)
        den = z + self.xi * L  # (5-4): L (z/L + xi), the third element of (5-3) times L
        eps = self.min_denominator
        if not (np.all(den > eps * L) and np.all(L > eps)):
            if not np.all(np.isfinite(points)):
                raise InvalidMeasurementError("points contain NaN or inf")
            bad = np.flatnonzero(~((den > eps * L) & (L > eps)))
            ang = np.degrees(np.arccos(np.clip(z[bad] / np.maximum(L[bad], 1e-300), -1, 1)))
            raise PointsBehindCameraError(
                f"feature point(s) {(bad + 1).tolist()} outside the catadioptric model's "
                f"region z/L + xi > 0 (angle off axis {np.round(ang, 2).tolist()} deg >= "
                f"{math.degrees(self.max_angle):.2f} deg)"
            )
        uv = np.empty((points.shape[0], 2)) if out is None else out
        mx = x / den  # (5-4)
        my = y / den
        np.multiply(mx, self._a11, out=uv[:, 0])  # (5-17) p = A m_p
        uv[:, 0] += self._a12 * my + self._u0
        np.multiply(my, self._a22, out=uv[:, 1])
        uv[:, 1] += self._v0
        if check_bounds:
            if not np.all(z >= self._cos_rim * L):  # theta <= rim_angle
                bad = np.flatnonzero(~(z >= self._cos_rim * L))
                ang = np.degrees(np.arccos(np.clip(z[bad] / L[bad], -1.0, 1.0)))
                raise FeaturesOutOfViewError(
                    f"feature point(s) {(bad + 1).tolist()} beyond the mirror rim: "
                    f"{np.round(ang, 2).tolist()} deg off axis > "
                    f"{math.degrees(self.rim_angle):.2f} deg"
                )
            self._check_rectangle(uv)
        return uv

    def _project_small(self, points: np.ndarray, check_bounds: bool,
                       out: np.ndarray | None) -> np.ndarray | None:
        """:meth:`project` with float math for a few points; None if a check fails."""
        xi, eps, cr = self.xi, self.min_denominator, self._cos_rim
        a11, a12, u0, a22, v0 = self._a11, self._a12, self._u0, self._a22, self._v0
        w, h = self.resolution
        res = []
        for x, y, z in points.tolist():
            L = math.sqrt(x * x + y * y + z * z)  # (5-2)
            den = z + xi * L  # (5-4)
            if not (den > eps * L and L > eps):
                return None
            if check_bounds and not z >= cr * L:
                return None
            mx, my = x / den, y / den  # (5-4)
            u = mx * a11 + (a12 * my + u0)  # (5-17)
            v = my * a22 + v0
            if check_bounds and not (0.0 <= u <= w and 0.0 <= v <= h):
                return None
            res.append((u, v))
        if out is None:
            return np.array(res).reshape(-1, 2)
        out[:] = res
        return out

    def angle_off_axis(self, points: np.ndarray) -> np.ndarray:
        """Angle between each point's ray and the optical axis, rad, shape (N,)."""
        points = np.asarray(points, dtype=float)
        L = np.linalg.norm(points, axis=1)
        return np.arccos(np.clip(points[:, 2] / L, -1.0, 1.0))

    # -- image bounds -------------------------------------------------------------
    def _in_rectangle(self, uv: np.ndarray) -> np.ndarray:
        w, h = self.resolution
        return (uv[:, 0] >= 0.0) & (uv[:, 0] <= w) & (uv[:, 1] >= 0.0) & (uv[:, 1] <= h)

    def _check_rectangle(self, uv: np.ndarray) -> None:
        w, h = self.resolution
        u, v = uv[:, 0], uv[:, 1]
        if not (u.min() >= 0.0 and v.min() >= 0.0 and u.max() <= w and v.max() <= h):
            if not np.all(np.isfinite(uv)):
                raise InvalidMeasurementError("pixels contain NaN or inf")
            bad = np.flatnonzero(~self._in_rectangle(uv))
            raise FeaturesOutOfViewError(
                f"feature point(s) {(bad + 1).tolist()} left the {w}x{h} sensor: "
                f"{np.round(uv[bad], 1).tolist()} px"
            )

    def in_image(self, uv: np.ndarray) -> np.ndarray:
        """Boolean mask of the pixels inside the mirror rim and the sensor rectangle."""
        m = self.normalize(np.asarray(uv, dtype=float))
        r2 = m[:, 0] ** 2 + m[:, 1] ** 2
        return self._in_rectangle(uv) & (r2 <= self.rim_radius ** 2 * (1.0 + 1e-12))

    def check_in_image(self, uv: np.ndarray) -> None:
        """Raise :class:`FeaturesOutOfViewError` if a pixel lies outside the visible image."""
        uv = np.asarray(uv, dtype=float)
        if not np.all(np.isfinite(uv)):
            raise InvalidMeasurementError("pixels contain NaN or inf")
        self._check_rectangle(uv)
        inside = self.in_image(uv)
        if not np.all(inside):
            bad = np.flatnonzero(~inside)
            raise FeaturesOutOfViewError(f"pixel(s) {(bad + 1).tolist()} beyond the mirror rim")

    def corners(self) -> np.ndarray:
        """Pixel corners of the sensor, shape (4, 2), clockwise from the top left."""
        w, h = self.resolution
        return np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])

    def half_fov(self) -> float:
        """Largest angle off the optical axis seen in the image, rad.

        The angle grows with the normalized radius, whose maximum over the sensor is
        at a corner; the rim caps it. Assumes the principal point lies on the sensor.
        """
        s = self.lift(self.corners())
        return float(min(self.rim_angle, np.max(np.arccos(np.clip(s[:, 2], -1.0, 1.0)))))

    # -- back-projection ----------------------------------------------------------
    def normalize(self, uv: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Normalized coordinates ``m_p = A^-1 p`` of pixels, (5-17), rows ``(mx, my, 1)``."""
        uv = np.asarray(uv, dtype=float)
        if uv.ndim != 2 or uv.shape[1] not in (2, 3):
            raise InvalidMeasurementError(f"expected (N, 2) pixels, got shape {uv.shape}")
        return self._pinhole.normalize(uv, out=out)  # the same A^-1 as a pinhole camera

    def lift(self, uv: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Unit-sphere points ``m_s`` of pixels, (5-17) then (5-6).

        ``m_s = (lam mx, lam my, lam - xi)`` with
        ``lam = (xi + sqrt(1 + (1 - xi^2) r^2)) / (1 + r^2)`` and ``r^2 = mx^2 + my^2``:
        the root with ``z/L + xi = lam > 0`` (the other root is ``<= 0`` for xi <= 1).

        Parameters
        ----------
        uv : numpy.ndarray, shape (N, 2)
        out : numpy.ndarray, shape (N, 3), optional

        Returns
        -------
        numpy.ndarray, shape (N, 3)
            Unit vectors in F.

        Raises
        ------
        InvalidMeasurementError
            NaN, inf or a wrong shape.
        """
        uv = np.asarray(uv, dtype=float)
        if uv.ndim == 2 and uv.shape[1] == 2 and uv.shape[0] <= _SMALL:
            s = self._lift_small(uv, out)
            if s is not None:
                return s
        m = self.normalize(uv, out=out)
        mx, my = m[:, 0], m[:, 1]
        r2 = mx * mx + my * my
        if not np.all(np.isfinite(r2)):
            raise InvalidMeasurementError("pixels contain NaN or inf")
        xi = self.xi
        lam = (xi + np.sqrt(1.0 + (1.0 - xi * xi) * r2)) / (1.0 + r2)  # (5-6)
        mx *= lam
        my *= lam
        m[:, 2] = lam - xi
        return m

    def _lift_small(self, uv: np.ndarray, out: np.ndarray | None) -> np.ndarray | None:
        """:meth:`lift` with float math for a few pixels; None on NaN or inf."""
        xi = self.xi
        a11, a12, u0, a22, v0 = self._a11, self._a12, self._u0, self._a22, self._v0
        res = []
        for u, v in uv.tolist():
            my = (v - v0) / a22  # (5-17)
            mx = ((u - u0) - a12 * my) / a11
            r2 = mx * mx + my * my
            if not math.isfinite(r2):
                return None
            lam = (xi + math.sqrt(1.0 + (1.0 - xi * xi) * r2)) / (1.0 + r2)  # (5-6)
            res.append((lam * mx, lam * my, lam - xi))
        if out is None:
            return np.array(res).reshape(-1, 3)
        out[:] = res
        return out

    def __repr__(self) -> str:
        return (f"CatadioptricCamera(A={self.A.tolist()}, xi={self.xi}, "
                f"resolution={self.resolution}, rim_angle={math.degrees(self.rim_angle):.2f} deg)")


# --- homography on the sphere (5-16) -------------------------------------------------
_DUPLICATE_ANGLE = 1e-9  # rad
_DEPENDENT_TOL = 1e-9  # |det| of three unit rays


def check_sphere_points(s: np.ndarray, name: str = "sphere points") -> np.ndarray:
    """Validate unit-sphere feature points for a homography and return them (N, 3).

    Raises
    ------
    InvalidMeasurementError
        Wrong shape, NaN/inf, or rows that are not unit vectors.
    InsufficientFeaturesError
        Fewer than 4 points.
    DegenerateFeaturesError
        Two rays coincide, or no 4 rays of which no 3 are linearly dependent (three
        features collinear in space, seen from the viewpoint in one plane).
    """
    s = np.asarray(s, dtype=float)
    if s.ndim != 2 or s.shape[1] != 3:
        raise InvalidMeasurementError(f"{name}: expected an (N, 3) array, got shape {s.shape}")
    if not np.all(np.isfinite(s)):
        raise InvalidMeasurementError(f"{name}: NaN or inf")
    n = s.shape[0]
    if n < 4:
        raise InsufficientFeaturesError(f"{name}: a homography needs at least 4 points, got {n}")
    if np.abs(np.linalg.norm(s, axis=1) - 1.0).max() > 1e-9:
        raise InvalidMeasurementError(f"{name}: rows must be unit vectors (5-1)")
    pts = s.tolist()
    for i in range(n):
        a = pts[i]
        for j in range(i + 1, n):
            b = pts[j]
            d2 = (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2
            if d2 <= _DUPLICATE_ANGLE * _DUPLICATE_ANGLE:
                raise DegenerateFeaturesError(f"{name}: rays {i + 1} and {j + 1} coincide")

    def general(idx) -> bool:
        return all(abs(_det3(pts[i], pts[j], pts[k])) > _DEPENDENT_TOL
                   for i, j, k in combinations(idx, 3))

    if not general(range(4)) and not any(general(c) for c in combinations(range(n), 4)):
        raise DegenerateFeaturesError(
            f"{name}: no 4 rays in general position (three features collinear in space)"
        )
    return s


def _det3(a: list, b: list, c: list) -> float:
    return (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
            + a[2] * (b[0] * c[1] - b[1] * c[0]))


def sphere_homography(s_ref: np.ndarray, s_cur: np.ndarray, check: bool = True) -> np.ndarray:
    """Homography ``G`` with ``s_cur ~ G s_ref`` from sphere points by a DLT, (5-16).

    Each pair gives ``s_i x (G s_i*) = 0``: three equations, two independent (the text's
    "3 independent equations per feature point" count them all); the null vector of
    the stacked ``(3N, 9)`` system is found by SVD. Unit rays need no normalization.

    Parameters
    ----------
    s_ref, s_cur : numpy.ndarray, shape (N, 3), N >= 4
        Unit-sphere points ``m_si*`` and ``m_si``.
    check : bool
        Validate both sets (:func:`check_sphere_points`).

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        ``G`` up to scale, ``||G||_F = 1``.

    Raises
    ------
    GeometryError
        Bad or degenerate input.
    """
    if check:
        s_ref = check_sphere_points(s_ref, "reference sphere points")
        s_cur = check_sphere_points(s_cur, "current sphere points")
        if s_ref.shape != s_cur.shape:
            raise InvalidMeasurementError(
                f"point sets differ in size: {s_ref.shape[0]} vs {s_cur.shape[0]}")
    n = s_ref.shape[0]
    M = np.zeros((3 * n, 9))
    a, b, c = s_cur[:, 0:1], s_cur[:, 1:2], s_cur[:, 2:3]
    r = s_ref
    # rows of [s]x (I kron r^T) h = 0, h = row-major vec(G)
    M[0::3, 3:6] = -c * r
    M[0::3, 6:9] = b * r
    M[1::3, 0:3] = c * r
    M[1::3, 6:9] = -a * r
    M[2::3, 0:3] = -b * r
    M[2::3, 3:6] = a * r
    _, sv, Vt = np.linalg.svd(M)
    if sv[7] <= 1e-10 * sv[0]:
        raise DegenerateFeaturesError("the sphere DLT system is rank deficient: degenerate rays")
    G = Vt[8].reshape(3, 3)
    return G / np.linalg.norm(G)


def normalize_sphere_homography(G: np.ndarray, s_ref: np.ndarray,
                                s_cur: np.ndarray) -> np.ndarray:
    """Euclidean homography ``H = R + (x_f/d*) n*^T`` from ``G`` up to scale, (5-15), (5-16).

    Scale: unit middle singular value (``R + t n^T`` has it). Sign: positive depth
    ratios ``alpha_i = L_i*/L_i``, i.e. ``m_si . (H m_si*) > 0`` for every i. (The
    pinhole test ``(H m_i*)_z > 0`` does not apply: sphere points may have ``z < 0``.)

    Parameters
    ----------
    G : numpy.ndarray, shape (3, 3)
    s_ref, s_cur : numpy.ndarray, shape (N, 3)
        Reference and current sphere points.

    Raises
    ------
    DecompositionError
        Singular ``G``, or depth ratios of both signs.
    """
    if not np.all(np.isfinite(G)):
        raise DecompositionError("homography contains NaN or inf")
    _, w, _ = cv2.eigen(G.T @ G)  # descending squared singular values
    w0, w1, w2 = float(w[0, 0]), float(w[1, 0]), float(w[2, 0])
    if not w1 > 1e-300 or not w2 > 1e-24 * w0:
        raise DecompositionError("singular homography")
    H = G * (1.0 / math.sqrt(w1))
    h = H.tolist()
    pos = neg = 0
    for r, c in zip(s_ref.tolist(), s_cur.tolist(), strict=True):  # m_si . (H m_si*)
        side = sum(c[k] * (h[k][0] * r[0] + h[k][1] * r[1] + h[k][2] * r[2]) for k in range(3))
        pos += side > 0.0
        neg += side < 0.0
    n = len(s_ref)
    if neg == n:
        return -H
    if pos != n:
        raise DecompositionError("the homography gives depth ratios of both signs")
    return H


def sphere_depth_ratios(H: np.ndarray, s_ref: np.ndarray,
                        out: np.ndarray | None = None) -> np.ndarray:
    """Depth ratios ``alpha_i = L_i*/L_i = 1 / ||H m_si*||`` on the sphere, (5-16).

    ``m_si = alpha_i H m_si*`` and ``||m_si|| = 1`` give the norm form.
    """
    Hs = s_ref @ H.T
    return np.divide(1.0, np.sqrt((Hs * Hs).sum(axis=1)), out=out)


def pinhole_depth_ratios(alpha: np.ndarray, s_ref: np.ndarray, s_cur: np.ndarray) -> np.ndarray:
    """``beta_i = z_i*/z_i = alpha_i (z_i*/L_i*) / (z_i/L_i)`` (Section 5.5.1).

    Raises
    ------
    PointsBehindCameraError
        If some ``z_i/L_i`` or ``z_i*/L_i*`` is not positive (beta is then undefined).
    """
    if not (np.all(s_cur[:, 2] > 0.0) and np.all(s_ref[:, 2] > 0.0)):
        raise PointsBehindCameraError("beta_i = z_i*/z_i needs z_i > 0 and z_i* > 0")
    return alpha * s_ref[:, 2] / s_cur[:, 2]


def estimate_sphere_normal(camera: CatadioptricCamera, p_ref: np.ndarray,
                           images: list[np.ndarray], min_translation: float = 1e-3
                           ) -> np.ndarray:
    """The normal ``n*`` of the plane in F*, shared by several views (sphere version of
    :func:`armservo.geometry.homography.estimate_reference_normal`).

    Raises
    ------
    DecompositionError
        Fewer than two views with translation.
    """
    s_ref = camera.lift(np.asarray(p_ref, dtype=float))
    sets = []
    for p in images:
        s = camera.lift(np.asarray(p, dtype=float))
        H = normalize_sphere_homography(sphere_homography(s_ref, s), s_ref, s)
        cands = [c for c in decompose_homography(H, s_ref) if c.visible]
        if not cands or np.isnan(cands[0].n).any():
            continue
        if min(np.linalg.norm(c.t) for c in cands) < min_translation:
            continue
        sets.append([c.n for c in cands])
    if len(sets) < 2:
        raise DecompositionError(
            "the plane normal is ambiguous: fewer than two views with translation; "
            "give a normal prior")
    best, best_score = None, -np.inf
    for n in sets[0]:
        score = sum(max(float(n @ m) for m in others) for others in sets[1:])
        if score > best_score:
            best, best_score = n, score
    return np.asarray(best) / np.linalg.norm(best)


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
        Euclidean homography (unit middle singular value).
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
        Calibration used for the lift (5-6), (5-17).
    p_ref : numpy.ndarray, shape (N, 2)
        Reference pixels ``p*``.
    normal : numpy.ndarray, shape (3,), optional
        ``n*`` in F*, if known (see :func:`estimate_sphere_normal`).
    """

    def __init__(self, camera: CatadioptricCamera, p_ref: np.ndarray,
                 normal: np.ndarray | None = None):
        self.camera = camera
        self.p_ref = np.asarray(p_ref, dtype=float)
        self.s_ref = check_sphere_points(camera.lift(self.p_ref), "reference sphere points")
        self._C_ref = np.linalg.inv(_basis4(self.s_ref)) if len(self.s_ref) == 4 else None
        self.normal = None if normal is None else np.asarray(normal, float) / np.linalg.norm(normal)
        self.previous_R: np.ndarray | None = None

    def reconstruct(self, p: np.ndarray, check: bool = True) -> SphereReconstruction:
        """Reconstruction of the view with pixels ``p`` (N, 2).

        With four points the homography is the exact four-point construction
        ``H ~ B(m_s) B(m_s*)^-1`` (``B`` maps the projective basis to the rays), else
        the DLT of :func:`sphere_homography`.

        Parameters
        ----------
        p : numpy.ndarray, shape (N, 2)
        check : bool
            Run the full degeneracy test :func:`check_sphere_points` on the current
            rays (degenerate rays raise anyway, through a singular system).

        Raises
        ------
        GeometryError
            Bad or degenerate input, or no physical decomposition.
        """
        s = self.camera.lift(p)
        if s.shape[0] != self.s_ref.shape[0]:
            raise InvalidMeasurementError(
                f"expected {self.s_ref.shape[0]} feature points, got {s.shape[0]}")
        if check and self._C_ref is None:
            check_sphere_points(s, "current sphere points")
        if self._C_ref is not None:
            G = _basis4(s) @ self._C_ref  # exact for four pairs, (5-16)
        else:
            G = sphere_homography(self.s_ref, s, check=False)
        H = normalize_sphere_homography(G, self.s_ref, s)
        R, t, n = self._select(H)
        alpha = sphere_depth_ratios(H, self.s_ref)
        return SphereReconstruction(R, t, n, alpha, H, s)

    def _select(self, H: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        sols = decompose_homography(H, self.s_ref, self.normal)
        cands = [c for c in sols if c.visible]
        if len(sols) == 1 and not np.any(sols[0].t):  # pure rotation
            cands = sols
        if not cands and np.linalg.norm(H - project_to_so3(H)) < 1e-9:
            R = project_to_so3(H)  # pure rotation: x_f = 0, n unobservable
            self.previous_R = R
            n = self.normal if self.normal is not None else np.full(3, np.nan)
            return R, np.zeros(3), n
        if not cands:
            raise DecompositionError("no solution puts the plane in front of the reference view")
        if len(cands) > 1:
            if self.normal is not None:
                best = max(cands, key=lambda c: float(c.n @ self.normal))
            elif self.previous_R is not None:
                best = max(cands, key=lambda c: float(np.sum(c.R * self.previous_R)))
            else:
                raise DecompositionError(
                    "two physically valid decompositions; give a normal prior or a second view")
        else:
            best = cands[0]
        if self.normal is None and not np.isnan(best.n).any():
            self.normal = best.n
        self.previous_R = best.R
        return best.R, best.t, best.n


def _basis4(m: np.ndarray) -> np.ndarray:
    """``B = [l1 m1, l2 m2, l3 m3]`` with ``[m1 m2 m3] l = m4``: the matrix mapping the
    projective basis to four rays (homogeneous 3-vectors)."""
    a, b, c, d = m[:4].tolist()
    det = _det3(a, b, c)  # Cramer's rule for [a b c] l = d
    if abs(det) < 1e-12:
        raise DegenerateFeaturesError("three of the four feature rays are linearly dependent")
    l1, l2, l3 = _det3(d, b, c) / det, _det3(a, d, c) / det, _det3(a, b, d) / det
    if min(abs(l1), abs(l2), abs(l3)) < 1e-12:
        raise DegenerateFeaturesError("three of the four feature rays are linearly dependent")
    return np.array([[l1 * a[0], l2 * b[0], l3 * c[0]], [l1 * a[1], l2 * b[1], l3 * c[1]],
                     [l1 * a[2], l2 * b[2], l3 * c[2]]])
