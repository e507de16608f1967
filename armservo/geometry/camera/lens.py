"""A lens: OpenCV's distortion model in front of the pinhole ``p = A m`` (2-6).

Hu's laws assume the pinhole. A real lens maps the normalized point ``m = (x, y, 1)`` of
(2-3) to the distorted point ``m_d`` (OpenCV's model, ``r^2 = x^2 + y^2``)::

    radial  = (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6)
    x_d = x radial + 2 p1 x y + p2 (r^2 + 2 x^2)
    y_d = y radial + p1 (r^2 + 2 y^2) + 2 p2 x y

and the camera sees ``p_d = A m_d``. :meth:`Lens.undistort` inverts it for measured
pixels (``cv2.undistortPoints``, iterated to convergence, in pixel units through ``A``);
:meth:`Lens.image_map` gives, for every pixel of a distorted frame, the pinhole pixel it
shows (the renderer's ``cv2.remap``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from armservo.errors import CameraParameterError

__all__ = ["Lens", "DISTORTION_SIZES"]

DISTORTION_SIZES = (4, 5, 8)
"""How many coefficients a distortion vector may have: ``(k1, k2, p1, p2[, k3[, k4, k5,
k6]])``, OpenCV's order."""

_CRITERIA = (1 + 2, 100, 1e-14)  # cv2.TERM_CRITERIA_COUNT + EPS: to convergence
_ROUND_TRIP_PX = 1e-3  # an invertible lens: distort(undistort(p)) = p over the image


@dataclass(frozen=True)
class Lens:
    """OpenCV's distortion coefficients ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``.

    Parameters
    ----------
    coefficients : sequence of float
        4, 5 or 8 finite numbers, as ``cv2.calibrateCamera`` returns them.

    Raises
    ------
    CameraParameterError
        Another count, or a number that is not finite.
    """

    coefficients: tuple[float, ...]

    def __post_init__(self) -> None:
        c = self.coefficients
        if isinstance(c, str) or not isinstance(c, Sequence | np.ndarray):
            raise CameraParameterError(f"distortion: expected a list of {DISTORTION_SIZES} "
                                       f"numbers (k1, k2, p1, p2[, k3[, k4, k5, k6]]), got {c!r}")
        vals = list(c)
        if len(vals) not in DISTORTION_SIZES or not all(
                isinstance(x, int | float | np.floating | np.integer) and not isinstance(x, bool)
                and math.isfinite(x) for x in vals):
            raise CameraParameterError(
                f"distortion: expected 4, 5 or 8 finite numbers (k1, k2, p1, p2[, k3[, k4, "
                f"k5, k6]]), got {c!r}")
        object.__setattr__(self, "coefficients", tuple(float(x) for x in vals))

    @property
    def dist(self) -> np.ndarray:
        """The coefficients as OpenCV's ``distCoeffs``, shape (8,) (zeros appended)."""
        return np.array(self.coefficients + (0.0,) * (8 - len(self.coefficients)))

    @property
    def is_identity(self) -> bool:
        """Whether every coefficient is 0 (the pinhole)."""
        return not any(self.coefficients)

    def distort_normalized(self, m: np.ndarray) -> np.ndarray:
        """The distorted normalized points ``m_d`` of pinhole points ``m`` (N, 2)."""
        k1, k2, p1, p2, k3, k4, k5, k6 = self.dist
        x, y = m[:, 0], m[:, 1]
        r2 = x * x + y * y
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.column_stack([xd, yd])

    def distort(self, uv: np.ndarray, A: np.ndarray) -> np.ndarray:
        """The pixels ``A m_d`` a camera with this lens sees for pinhole pixels ``uv``."""
        return _pixels(A, self.distort_normalized(_normalized(A, uv)))

    def undistort(self, uv: np.ndarray, A: np.ndarray) -> np.ndarray:
        """The pinhole pixels ``A m`` of measured (distorted) pixels ``uv`` (N, 2):
        ``cv2.undistortPoints`` iterated to convergence."""
        import cv2  # light to import without a lens

        md = _normalized(A, uv).reshape(-1, 1, 2)
        m = cv2.undistortPoints(md, np.eye(3), self.dist, criteria=_CRITERIA)
        return _pixels(A, m.reshape(-1, 2))

    def image_map(self, A: np.ndarray, resolution: tuple[int, int]
                  ) -> tuple[np.ndarray, np.ndarray]:
        """``(map_u, map_v)``, float32 of shape ``(h, w)``: the pinhole pixel each pixel of
        the distorted frame shows (``cv2.remap``'s maps).

        Raises
        ------
        CameraParameterError
            The lens folds over inside the image (not invertible there).
        """
        mu, mv = _image_map(self.coefficients, np.asarray(A, float).tobytes(),
                            int(resolution[0]), int(resolution[1]))
        return mu, mv

    def ideal_view(self, A: np.ndarray, resolution: tuple[int, int]):
        """The pinhole view a distorted frame is remapped from.

        Returns
        -------
        A_ideal : numpy.ndarray, shape (3, 3)
            ``A`` with the principal point shifted so the view covers every ray the
            distorted frame shows (barrel distortion sees beyond the pinhole's border).
        resolution : (int, int)
        map_u, map_v : numpy.ndarray, float32, shape (h, w)
            :meth:`image_map` in the pixels of that view.
        """
        mu, mv = self.image_map(A, resolution)
        pad_u = max(0, math.ceil(-float(mu.min()))) + 2
        pad_v = max(0, math.ceil(-float(mv.min()))) + 2
        w = max(int(resolution[0]), math.ceil(float(mu.max()))) + pad_u + 3
        h = max(int(resolution[1]), math.ceil(float(mv.max()))) + pad_v + 3
        Ai = np.array(A, float)
        Ai[0, 2] += pad_u
        Ai[1, 2] += pad_v
        return Ai, (w, h), mu + np.float32(pad_u), mv + np.float32(pad_v)

    def check_invertible(self, A: np.ndarray, resolution: tuple[int, int]) -> None:
        """Raise unless the lens is one-to-one over the image.

        Raises
        ------
        CameraParameterError
            Undistorting then distorting the image's border does not return it (to 1e-3 px).
        """
        self.image_map(A, resolution)


def _normalized(A: np.ndarray, uv: np.ndarray) -> np.ndarray:
    A = np.asarray(A, float)
    uv = np.asarray(uv, float).reshape(-1, 2)
    y = (uv[:, 1] - A[1, 2]) / A[1, 1]
    x = (uv[:, 0] - A[0, 2] - A[0, 1] * y) / A[0, 0]
    return np.column_stack([x, y])


def _pixels(A: np.ndarray, m: np.ndarray) -> np.ndarray:
    A = np.asarray(A, float)
    return np.column_stack([A[0, 0] * m[:, 0] + A[0, 1] * m[:, 1] + A[0, 2],
                            A[1, 1] * m[:, 1] + A[1, 2]])


@lru_cache(maxsize=8)
def _image_map(coefficients: tuple, A_bytes: bytes, w: int, h: int):
    lens, A = Lens(coefficients), np.frombuffer(A_bytes).reshape(3, 3)
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    uv = np.column_stack([u.ravel(), v.ravel()])
    ideal = lens.undistort(uv, A)
    back = lens.distort(ideal, A)
    err = np.abs(back - uv).max(axis=1)
    if not np.all(err < _ROUND_TRIP_PX) or not np.isfinite(ideal).all():
        i = int(np.argmax(np.where(np.isfinite(err), err, np.inf)))
        raise CameraParameterError(
            f"distortion {list(coefficients)} is not invertible over the {w}x{h} image: "
            f"pixel ({uv[i, 0]:g}, {uv[i, 1]:g}) does not come back from undistortion "
            f"(off by {err[i]:.3g} px); is a coefficient's sign or scale wrong?")
    mu = ideal[:, 0].reshape(h, w).astype(np.float32)
    mv = ideal[:, 1].reshape(h, w).astype(np.float32)
    mu.flags.writeable = mv.flags.writeable = False
    return mu, mv
