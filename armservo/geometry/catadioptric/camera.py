"""The central catadioptric camera: the unified sphere model of Chapter 5, (5-1)-(5-17).

A point ``m_bar = (x, y, z)`` in the frame F of the single effective viewpoint is
projected on the unit sphere, ``m_s = m_bar / L`` (5-1), (5-2), then from the
reprojection centre a distance ``xi`` behind the viewpoint onto the normalized plane,
``m_p = (x, y) / (z + xi L)`` (5-3), (5-4), and into pixels by ``p = A m_p`` (5-17).
:meth:`CatadioptricCamera.lift` inverts the map back onto the sphere (5-6). The visible
region is stated in :mod:`armservo.geometry.catadioptric`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo.errors import (
    CameraParameterError,
    FeaturesOutOfViewError,
    InvalidMeasurementError,
    PointsBehindCameraError,
)
from armservo.geometry.camera.intrinsics import validate_intrinsics, validate_resolution
from armservo.geometry.camera.sensor import ImageSensor, in_image_kernel, normalize_2_6
from armservo.geometry.checks import as_pixels, as_points, as_scalar
from armservo.geometry.linalg3 import all_finite

__all__ = ["DEFAULT_RIM_ANGLE", "validate_xi", "project_5_17", "lift_5_6", "CatadioptricCamera"]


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


class CatadioptricCamera(ImageSensor):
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
    sensor_word = "sensor"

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
        return self._projected(status, X, p, out)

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
    def in_image(self, uv: np.ndarray) -> np.ndarray:
        """Boolean mask of the pixels inside the mirror rim and the sensor rectangle.

        Raises
        ------
        InvalidMeasurementError
            Not pixels (:func:`~armservo.geometry.checks.as_pixels`).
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
        rect = self._rectangle_margin(uv)
        m = self.normalize(uv)
        rim = (self.rim_radius - np.hypot(m[:, 0], m[:, 1])) * min(self.A[0, 0], self.A[1, 1])
        return float(np.min(np.minimum(rect, rim)))

    def half_fov(self) -> float:
        """Largest angle off the optical axis seen in the image (the rim caps it), rad."""
        s = self.lift(self.corners())
        return float(min(self.rim_angle, np.max(np.arccos(np.clip(s[:, 2], -1.0, 1.0)))))

    def view_half_angle(self) -> float:
        """Smallest angle off the optical axis to the image border or the rim, rad."""
        s = self.lift(self._border_midpoints())
        return float(min(self.rim_angle, np.min(np.arccos(np.clip(s[:, 2], -1.0, 1.0)))))

    # -- back-projection ----------------------------------------------------------
    def lift(self, uv: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Unit-sphere points ``m_s`` of pixels, (5-17) then (5-6), shape (N, 3).

        Raises
        ------
        InvalidMeasurementError
            Not pixels (:func:`~armservo.geometry.checks.as_pixels`): NaN, inf, a wrong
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
