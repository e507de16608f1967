"""Pinhole camera with a full upper-triangular intrinsic matrix A, (2-6)-(2-7).

Camera frame: z along the optical axis, x right, y down. Pixels are (u, v).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from armservo.errors import (
    CameraParameterError,
    FeaturesOutOfViewError,
    InvalidMeasurementError,
    PointsBehindCameraError,
)

__all__ = ["validate_intrinsics", "intrinsics_from_angles", "PinholeCamera"]


def validate_intrinsics(A: np.ndarray) -> np.ndarray:
    """Check that ``A`` has the form (2-7) and return it as a float array.

    Raises
    ------
    CameraParameterError
        If ``A`` is not 3x3 and finite, not upper triangular, has a non-positive
        focal term on its diagonal, or ``A[2, 2] != 1``.
    """
    A = np.asarray(A, dtype=float)
    if A.shape != (3, 3) or not np.all(np.isfinite(A)):
        raise CameraParameterError(f"A must be a finite 3x3 matrix, got shape {A.shape}")
    if A[1, 0] != 0.0 or A[2, 0] != 0.0 or A[2, 1] != 0.0:
        raise CameraParameterError(f"A must be upper triangular (2-7), got\n{A}")
    if A[0, 0] <= 0.0 or A[1, 1] <= 0.0:
        raise CameraParameterError(f"A must have a positive diagonal (2-7), got\n{A}")
    if A[2, 2] != 1.0:
        raise CameraParameterError(f"A[2, 2] must be 1 (2-7), got {A[2, 2]}")
    return A


def intrinsics_from_angles(alpha: float, beta: float, phi: float, u0: float,
                           v0: float) -> np.ndarray:
    """Intrinsic matrix from focal terms, skew angle and principal point, (2-7).

    Parameters
    ----------
    alpha, beta : float
        Products of the scale factors and the focal length, in pixels.
    phi : float
        Skew angle between the camera axes, rad (pi/2 means no skew).
    u0, v0 : float
        Principal point, pixels.
    """
    return validate_intrinsics(
        [
            [alpha, -alpha / math.tan(phi), u0],  # (2-7)
            [0.0, beta / math.sin(phi), v0],
            [0.0, 0.0, 1.0],
        ]
    )


class PinholeCamera:
    """A calibrated pinhole camera ``p = A m``, (2-6).

    Parameters
    ----------
    A : array_like, shape (3, 3)
        Intrinsic matrix (2-7), upper triangular with a positive diagonal.
    resolution : (int, int)
        Image width and height in pixels; features must lie in ``[0, w] x [0, h]``.
    min_depth : float
        Smallest depth accepted in front of the camera (the epsilon of (2-3)), m.
    """

    model = "pinhole"

    def __init__(self, A: np.ndarray, resolution: Sequence[int], min_depth: float = 1e-6):
        self.A = validate_intrinsics(A)
        w, h = int(resolution[0]), int(resolution[1])
        if w <= 0 or h <= 0:
            raise CameraParameterError(f"resolution must be positive, got {resolution}")
        self.resolution = (w, h)
        self.min_depth = float(min_depth)
        self.A_inv = np.linalg.inv(self.A)
        self._a11, self._a12, self._u0 = self.A[0, 0], self.A[0, 1], self.A[0, 2]
        self._a22, self._v0 = self.A[1, 1], self.A[1, 2]

    # -- projection ---------------------------------------------------------------
    def project(
        self, points: np.ndarray, check_bounds: bool = True, out: np.ndarray | None = None
    ) -> np.ndarray:
        """Pixels of 3-D points expressed in the camera frame, (2-3) and (2-6).

        Parameters
        ----------
        points : numpy.ndarray, shape (N, 3)
            Euclidean coordinates ``m_bar_i`` in the camera frame, m.
        check_bounds : bool
            Raise if a feature falls outside the image.
        out : numpy.ndarray, shape (N, 2), optional

        Returns
        -------
        numpy.ndarray, shape (N, 2)
            Pixel coordinates (u, v).

        Raises
        ------
        PointsBehindCameraError, FeaturesOutOfViewError, InvalidMeasurementError
        """
        z = points[:, 2]
        zl = z.tolist()
        if not (min(zl) > self.min_depth and math.isfinite(sum(zl))):
            if not np.all(np.isfinite(points)):
                raise InvalidMeasurementError("points contain NaN or inf")
            bad = np.flatnonzero(~(z > self.min_depth))
            raise PointsBehindCameraError(
                f"feature point(s) {(bad + 1).tolist()} behind the camera (z = {z[bad].tolist()} m)"
            )
        uv = np.empty((points.shape[0], 2)) if out is None else out
        np.divide(points[:, :2], z[:, None], out=uv)  # (2-3)
        y = uv[:, 1].copy()
        uv[:, 0] *= self._a11  # (2-6) p = A m
        uv[:, 0] += self._a12 * y + self._u0
        uv[:, 1] *= self._a22
        uv[:, 1] += self._v0
        if check_bounds:
            self.check_in_image(uv)
        return uv

    def in_image(self, uv: np.ndarray) -> np.ndarray:
        """Boolean mask of the pixels that lie inside the image."""
        w, h = self.resolution
        return (uv[:, 0] >= 0.0) & (uv[:, 0] <= w) & (uv[:, 1] >= 0.0) & (uv[:, 1] <= h)

    def check_in_image(self, uv: np.ndarray) -> None:
        """Raise :class:`FeaturesOutOfViewError` if a pixel lies outside the image."""
        w, h = self.resolution
        u, v = uv[:, 0].tolist(), uv[:, 1].tolist()
        # min/max of a list skip NaN depending on its position: the sum catches it
        if not (min(u) >= 0.0 and min(v) >= 0.0 and max(u) <= w and max(v) <= h
                and math.isfinite(sum(u) + sum(v))):
            if not np.all(np.isfinite(uv)):
                raise InvalidMeasurementError("pixels contain NaN or inf")
            bad = np.flatnonzero(~self.in_image(uv))
            raise FeaturesOutOfViewError(
                f"feature point(s) {(bad + 1).tolist()} left the {w}x{h} image: "
                f"{np.round(uv[bad], 1).tolist()} px"
            )

    # -- back-projection --------------------------------------------------------------
    def normalize(self, uv: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Normalized coordinates ``m = A^-1 p`` of pixels, (2-6).

        Parameters
        ----------
        uv : numpy.ndarray, shape (N, 2)
        out : numpy.ndarray, shape (N, 3), optional

        Returns
        -------
        numpy.ndarray, shape (N, 3)
            Rows ``(x/z, y/z, 1)``.
        """
        m = np.empty((uv.shape[0], 3)) if out is None else out
        y = m[:, 1]
        np.subtract(uv[:, 1], self._v0, out=y)
        y /= self._a22
        x = m[:, 0]
        np.subtract(uv[:, 0], self._u0, out=x)
        x -= self._a12 * y
        x /= self._a11
        m[:, 2] = 1.0
        return m

    def corners(self) -> np.ndarray:
        """Pixel corners of the image, shape (4, 2), clockwise from the top left."""
        w, h = self.resolution
        return np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])

    def half_fov(self) -> float:
        """Largest angle off the optical axis seen in the image, rad."""
        m = self.normalize(self.corners())
        return float(np.max(np.arctan(np.hypot(m[:, 0], m[:, 1]))))

    def __repr__(self) -> str:
        return f"PinholeCamera(A={self.A.tolist()}, resolution={self.resolution})"
