"""The image sensor that both camera models share: pixels ``p = A m`` (2-6), (5-17) on the
rectangle ``[0, w] x [0, h]``.

Camera frame: z along the optical axis, x right, y down. Pixels are (u, v).
"""

from __future__ import annotations

import numpy as np

from armservo._jit import kernel
from armservo.errors import FeaturesOutOfViewError, InvalidMeasurementError
from armservo.geometry.checks import as_pixels
from armservo.status import OK

__all__ = ["in_image_kernel", "normalize_2_6", "ImageSensor"]


@kernel
def in_image_kernel(p: np.ndarray, width: float, height: float) -> bool:
    """Whether every pixel lies in ``[0, w] x [0, h]`` (False for NaN)."""
    for i in range(p.shape[0]):
        if not (0.0 <= p[i, 0] <= width and 0.0 <= p[i, 1] <= height):
            return False
    return True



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


class ImageSensor:
    """The sensor side of a camera: intrinsics ``A`` (2-7), ``A_inv`` and ``resolution``.

    A subclass sets those three attributes and ``_raise(status, X, p)``, which turns the
    status of its projection kernel into the typed error. ``sensor_word`` names the
    rectangle in error messages.
    """

    A: np.ndarray
    A_inv: np.ndarray
    resolution: tuple[int, int]
    sensor_word = "image"

    def _raise(self, status: int, X: np.ndarray, p: np.ndarray) -> None:
        raise NotImplementedError

    def _projected(self, status: int, X: np.ndarray, p: np.ndarray,
                   out: np.ndarray | None) -> np.ndarray:
        """The pixels ``p`` a projection kernel returned for ``X`` with ``status``: the
        typed error unless ``OK``, else ``p`` (written into ``out`` if given)."""
        if status != OK:
            self._raise(status, X, p)
        if out is None:
            return p
        out[...] = p
        return out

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
                f"feature point(s) {(bad + 1).tolist()} left the {w}x{h} {self.sensor_word}: "
                f"{np.round(uv[bad], 1).tolist()} px")

    def _rectangle_margin(self, uv: np.ndarray) -> np.ndarray:
        """Distance of each pixel to the nearest border of the rectangle (checked pixels,
        at least one)."""
        if not uv.shape[0]:
            raise InvalidMeasurementError("margin: no pixels")
        w, h = self.resolution
        return np.minimum.reduce([uv[:, 0], w - uv[:, 0], uv[:, 1], h - uv[:, 1]])

    def corners(self) -> np.ndarray:
        """Pixel corners of the sensor, shape (4, 2), clockwise from the top left."""
        w, h = self.resolution
        return np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])

    def _border_midpoints(self) -> np.ndarray:
        """Where the lines through the principal point meet the border, shape (4, 2)."""
        w, h = self.resolution
        u0, v0 = self.A[0, 2], self.A[1, 2]
        return np.array([[0.0, v0], [w, v0], [u0, 0.0], [u0, h]])

    # -- back-projection ----------------------------------------------------------
    def normalize(self, uv: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Normalized coordinates ``m = A^-1 p`` of pixels, rows ``(x, y, 1)``, (2-6), (5-17).

        Raises
        ------
        InvalidMeasurementError
            Not pixels (:func:`~armservo.geometry.checks.as_pixels`).
        """
        m = normalize_2_6(self.A_inv, as_pixels(uv))
        if out is None:
            return m
        out[...] = m
        return out
