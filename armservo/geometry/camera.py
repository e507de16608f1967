"""Pinhole camera with a full upper-triangular intrinsic matrix A, (2-6)-(2-7).

Camera frame: z along the optical axis, x right, y down. Pixels are (u, v); the image
is ``[0, w] x [0, h]``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from armservo._jit import kernel
from armservo.errors import (
    CameraParameterError,
    FeaturesOutOfViewError,
    InvalidMeasurementError,
    PointsBehindCameraError,
)
from armservo.geometry.linalg3 import all_finite
from armservo.status import BEHIND, NONFINITE, OK, OUT_OF_VIEW

__all__ = ["validate_intrinsics", "validate_resolution", "intrinsics_from_angles",
           "PinholeCamera", "project_2_6", "normalize_2_6", "in_image_kernel", "as_points"]


def validate_intrinsics(A: np.ndarray) -> np.ndarray:
    """Check that ``A`` has the form (2-7) and return it as a float array.

    Raises
    ------
    CameraParameterError
        If ``A`` is not 3x3, numeric and finite, not upper triangular, has a non-positive
        focal term on its diagonal, or ``A[2, 2] != 1``.
    """
    try:
        A = np.asarray(A, dtype=float)
    except (TypeError, ValueError) as exc:
        raise CameraParameterError(f"A is not numeric: {exc}") from exc
    if A.shape != (3, 3) or not np.all(np.isfinite(A)):
        raise CameraParameterError(f"A must be a finite 3x3 matrix, got shape {A.shape}")
    if A[1, 0] != 0.0 or A[2, 0] != 0.0 or A[2, 1] != 0.0:
        raise CameraParameterError(f"A must be upper triangular (2-7), got\n{A}")
    if A[0, 0] <= 0.0 or A[1, 1] <= 0.0:
        raise CameraParameterError(f"A must have a positive diagonal (2-7), got\n{A}")
    if A[2, 2] != 1.0:
        raise CameraParameterError(f"A[2, 2] must be 1 (2-7), got {A[2, 2]}")
    return np.ascontiguousarray(A)


def validate_resolution(resolution) -> tuple[int, int]:
    """``(width, height)`` as two positive ints.

    Raises
    ------
    CameraParameterError
        Otherwise.
    """
    try:
        w, h = int(resolution[0]), int(resolution[1])
        n = len(resolution)
    except (TypeError, ValueError, IndexError) as exc:
        raise CameraParameterError(f"resolution must be (width, height), got "
                                   f"{resolution!r}") from exc
    if w <= 0 or h <= 0 or n != 2:
        raise CameraParameterError(f"resolution must be positive, got {resolution}")
    return w, h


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


def as_points(x, n_cols: int, name: str) -> np.ndarray:
    """An array-like as a contiguous ``(N, n_cols)`` float array, or a typed error.

    Raises
    ------
    InvalidMeasurementError
        Non-numeric, complex, ragged or wrongly shaped input.
    """
    if isinstance(x, np.ndarray) and x.dtype == np.float64 and x.ndim == 2 \
            and x.shape[1] == n_cols:
        return np.ascontiguousarray(x)
    try:
        a = np.asarray(x)
        if a.dtype.kind not in "fiu":
            raise TypeError(f"dtype {a.dtype}")
        a = a.astype(float)
    except (TypeError, ValueError) as exc:
        raise InvalidMeasurementError(f"{name}: expected numbers, got {type(x).__name__}: "
                                      f"{exc}") from exc
    if a.ndim != 2 or a.shape[1] != n_cols:
        raise InvalidMeasurementError(f"{name}: expected an (N, {n_cols}) array, got shape "
                                      f"{a.shape}")
    return np.ascontiguousarray(a)


@kernel
def in_image_kernel(p: np.ndarray, width: float, height: float) -> bool:
    """Whether every pixel lies in ``[0, w] x [0, h]`` (False for NaN)."""
    for i in range(p.shape[0]):
        if not (0.0 <= p[i, 0] <= width and 0.0 <= p[i, 1] <= height):
            return False
    return True


@kernel
def project_2_6(A: np.ndarray, X: np.ndarray, width: float, height: float, min_depth: float,
                check_bounds: bool) -> tuple[int, np.ndarray]:
    """Pixels ``p = A m`` (2-6) of points ``X`` in the camera frame, ``m = X / z`` (2-3).

    Returns
    -------
    status : int
        ``OK``, ``NONFINITE``, ``BEHIND`` (``z <= min_depth``) or ``OUT_OF_VIEW``.
    p : numpy.ndarray, shape (N, 2)
    """
    n = X.shape[0]
    p = np.empty((n, 2))
    if not all_finite(X):
        return NONFINITE, p
    for i in range(n):
        z = X[i, 2]
        if not z > min_depth:
            return BEHIND, p
        x, y = X[i, 0] / z, X[i, 1] / z  # (2-3)
        p[i, 0] = A[0, 0] * x + A[0, 1] * y + A[0, 2]  # (2-6)
        p[i, 1] = A[1, 1] * y + A[1, 2]
    if check_bounds and not in_image_kernel(p, width, height):
        return OUT_OF_VIEW, p
    return OK, p


@kernel
def normalize_2_6(A_inv: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Normalized coordinates ``m = A^-1 [u, v, 1]^T`` of pixels (rows ``(x, y, 1)``)."""
    n = p.shape[0]
    m = np.empty((n, 3))
    for i in range(n):
        m[i, 0] = A_inv[0, 0] * p[i, 0] + A_inv[0, 1] * p[i, 1] + A_inv[0, 2]
        m[i, 1] = A_inv[1, 1] * p[i, 1] + A_inv[1, 2]
        m[i, 2] = 1.0
    return m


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
        self.resolution = validate_resolution(resolution)
        self.min_depth = float(min_depth)
        self.A_inv = np.linalg.inv(self.A)

    # -- projection ---------------------------------------------------------------
    def project(self, points: np.ndarray, check_bounds: bool = True,
                out: np.ndarray | None = None) -> np.ndarray:
        """Pixels of 3-D points expressed in the camera frame, (2-3) and (2-6).

        Parameters
        ----------
        points : numpy.ndarray, shape (N, 3)
            Euclidean coordinates ``m_bar_i`` in the camera frame, m.
        check_bounds : bool
            Raise if a feature falls outside the image.
        out : numpy.ndarray, shape (N, 2), optional

        Raises
        ------
        PointsBehindCameraError, FeaturesOutOfViewError, InvalidMeasurementError
        """
        X = as_points(points, 3, "points")
        w, h = self.resolution
        status, p = project_2_6(self.A, X, float(w), float(h), self.min_depth, check_bounds)
        if status != OK:
            self._raise(status, X, p)
        if out is None:
            return p
        out[...] = p
        return out

    def _raise(self, status: int, X: np.ndarray, p: np.ndarray) -> None:
        if status == NONFINITE:
            raise InvalidMeasurementError("points contain NaN or inf")
        if status == BEHIND:
            bad = np.flatnonzero(~(X[:, 2] > self.min_depth))
            raise PointsBehindCameraError(
                f"feature point(s) {(bad + 1).tolist()} behind the camera "
                f"(z = {X[bad, 2].tolist()} m)")
        self.check_in_image(p)

    def in_image(self, uv: np.ndarray) -> np.ndarray:
        """Boolean mask of the pixels that lie inside the image."""
        w, h = self.resolution
        return (uv[:, 0] >= 0.0) & (uv[:, 0] <= w) & (uv[:, 1] >= 0.0) & (uv[:, 1] <= h)

    def check_in_image(self, uv: np.ndarray) -> None:
        """Raise :class:`FeaturesOutOfViewError` if a pixel lies outside the image."""
        uv = as_points(uv, 2, "pixels")
        if not np.all(np.isfinite(uv)):
            raise InvalidMeasurementError("pixels contain NaN or inf")
        inside = self.in_image(uv)
        if not np.all(inside):
            w, h = self.resolution
            bad = np.flatnonzero(~inside)
            raise FeaturesOutOfViewError(
                f"feature point(s) {(bad + 1).tolist()} left the {w}x{h} image: "
                f"{np.round(uv[bad], 1).tolist()} px")

    def margin(self, uv: np.ndarray) -> float:
        """Smallest distance of the pixels to the image border, px (negative outside)."""
        w, h = self.resolution
        return float(np.min(np.minimum.reduce([uv[:, 0], w - uv[:, 0], uv[:, 1],
                                               h - uv[:, 1]])))

    # -- back-projection --------------------------------------------------------------
    def normalize(self, uv: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Normalized coordinates ``m = A^-1 p`` of pixels, rows ``(x/z, y/z, 1)``, (2-6)."""
        if np.ndim(uv) == 2 and np.shape(uv)[1] == 3:
            uv = np.asarray(uv)[:, :2]
        m = normalize_2_6(self.A_inv, as_points(uv, 2, "pixels"))
        if out is None:
            return m
        out[...] = m
        return out

    def corners(self) -> np.ndarray:
        """Pixel corners of the image, shape (4, 2), clockwise from the top left."""
        w, h = self.resolution
        return np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])

    def half_fov(self) -> float:
        """Largest angle off the optical axis seen in the image, rad."""
        m = self.normalize(self.corners())
        return float(np.max(np.arctan(np.hypot(m[:, 0], m[:, 1]))))

    def view_half_angle(self) -> float:
        """Smallest angle off the optical axis to the image border, rad: the half field
        of view within which a feature is seen in every direction."""
        w, h = self.resolution
        u0, v0 = self.A[0, 2], self.A[1, 2]
        edges = np.array([[0.0, v0], [w, v0], [u0, 0.0], [u0, h]])
        m = self.normalize(edges)
        return float(np.min(np.arctan(np.hypot(m[:, 0], m[:, 1]))))

    def __repr__(self) -> str:
        return f"PinholeCamera(A={self.A.tolist()}, resolution={self.resolution})"
