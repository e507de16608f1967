"""The pinhole camera: central projection ``m = X / z`` (2-3) and ``p = A m`` (2-6)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from armservo._jit import kernel
from armservo.errors import CameraParameterError, InvalidMeasurementError, PointsBehindCameraError
from armservo.geometry.camera.intrinsics import validate_intrinsics, validate_resolution
from armservo.geometry.camera.lens import Lens
from armservo.geometry.camera.sensor import ImageSensor, in_image_kernel
from armservo.geometry.checks import as_pixels, as_points, as_scalar
from armservo.geometry.linalg3 import all_finite
from armservo.status import BEHIND, NONFINITE, OK, OUT_OF_VIEW

__all__ = ["project_2_6", "PinholeCamera"]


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



class PinholeCamera(ImageSensor):
    """A calibrated pinhole camera ``p = A m``, (2-6).

    Parameters
    ----------
    A : array_like, shape (3, 3)
        Intrinsic matrix (2-7), upper triangular with a positive diagonal.
    resolution : (int, int)
        Image width and height in pixels; features must lie in ``[0, w] x [0, h]``.
    min_depth : float
        Smallest depth accepted in front of the camera (the epsilon of (2-3)), m.
    lens : Lens, optional
        The lens's distortion (:mod:`~armservo.geometry.camera.lens`): it shapes the
        rendered frames and is undone on their measured features; :meth:`project` stays
        the pinhole's, as Hu's laws assume. None or all zeros: no lens.

    Raises
    ------
    CameraParameterError
        Bad ``A`` (:func:`validate_intrinsics`), resolution, ``min_depth``, or a lens that
        is not one-to-one over the image.
    """

    model = "pinhole"

    def __init__(self, A: np.ndarray, resolution: Sequence[int], min_depth: float = 1e-6,
                 lens: Lens | None = None):
        self.A = validate_intrinsics(A)
        self.resolution = validate_resolution(resolution)
        self.min_depth = as_scalar(min_depth, "min_depth", error=CameraParameterError)
        if self.min_depth < 0.0:
            raise CameraParameterError(f"min_depth must not be negative, got {min_depth}")
        self.A_inv = np.linalg.inv(self.A)
        if lens is not None and not isinstance(lens, Lens):
            raise CameraParameterError(f"lens must be a Lens, got {type(lens).__name__}")
        self.lens = None if lens is None or lens.is_identity else lens
        if self.lens is not None:
            self.lens.check_invertible(self.A, self.resolution)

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
        return self._projected(status, X, p, out)

    def _raise(self, status: int, X: np.ndarray, p: np.ndarray) -> None:
        if status == NONFINITE:  # as_points refuses NaN: only an overflow in the kernel
            raise InvalidMeasurementError("points: NaN or inf in the projection")
        if status == BEHIND:
            bad = np.flatnonzero(~(X[:, 2] > self.min_depth))
            raise PointsBehindCameraError(
                f"feature point(s) {(bad + 1).tolist()} behind the camera "
                f"(z = {X[bad, 2].tolist()} m)")
        self.check_in_image(p)


    def in_image(self, uv: np.ndarray) -> np.ndarray:
        """Boolean mask of the pixels that lie inside the image.

        Raises
        ------
        InvalidMeasurementError
            Not pixels (:func:`~armservo.geometry.checks.as_pixels`).
        """
        return self._in_rectangle(as_pixels(uv))

    def check_in_image(self, uv: np.ndarray) -> None:
        """Raise :class:`~armservo.errors.FeaturesOutOfViewError` if a pixel lies outside the
        image.

        Raises
        ------
        FeaturesOutOfViewError, InvalidMeasurementError
        """
        self._check_rectangle(as_pixels(uv))

    def margin(self, uv: np.ndarray) -> float:
        """Smallest distance of the pixels to the image border, px (negative outside).

        Raises
        ------
        InvalidMeasurementError
            Not pixels, or none (:func:`~armservo.geometry.checks.as_pixels`).
        """
        return float(np.min(self._rectangle_margin(as_pixels(uv))))

    # -- back-projection --------------------------------------------------------------
    def half_fov(self) -> float:
        """Largest angle off the optical axis seen in the image, rad."""
        m = self.normalize(self.corners())
        return float(np.max(np.arctan(np.hypot(m[:, 0], m[:, 1]))))

    def view_half_angle(self) -> float:
        """Smallest angle off the optical axis to the image border, rad: the half field
        of view within which a feature is seen in every direction."""
        m = self.normalize(self._border_midpoints())
        return float(np.min(np.arctan(np.hypot(m[:, 0], m[:, 1]))))

    def __repr__(self) -> str:
        lens = "" if self.lens is None else f", lens={self.lens}"
        return f"PinholeCamera(A={self.A.tolist()}, resolution={self.resolution}{lens})"
