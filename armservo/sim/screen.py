"""The test bed of Section 3.6.1: a physical camera films a screen that shows the virtual
camera's view.

The virtual reality simulator renders what its virtual camera (intrinsics ``A``) sees:
that frame is the *screen image*, and the pixels the laws use are its pixels. A physical
camera films the screen; every screen point maps to one camera pixel through the
constant homography ``G_cs`` of Section 3.6.1. We read it as camera <- screen::

    p_c ~ G_cs p_s

(the printed matrix has no projective row, so ``~`` is ``=``). The vision software knows
a calibration of ``G_cs`` (:attr:`TestBed.G_cal`, by default the true one): it tracks the
features in the camera image and maps them back to screen pixels with ``G_cal^-1``,
which "effectively replaces the standard calibration of the physical camera".

A frame of the test bed (:meth:`TestBed.film`): the virtual frame is rendered
(:func:`armservo.vision.render.render`, on the textured default background that stands
for the virtual scene, 8-bit like a screen), shown by the screen with its black level and
contrast, warped onto the camera's sensor by ``G_cs`` (``cv2.warpPerspective``; beyond
the screen's edge the camera sees the dark room), blurred by the lens, and given the
camera's Gaussian noise (:func:`camera_noise`) and 8-bit rounding.

:class:`FilmedScreenCamera` is the composite camera ``G A`` (a pinhole camera whose
"intrinsics" are not upper triangular): the detector predicts and refines the corners
in the camera image with it. :class:`ScreenSensor` is the run's
:class:`~armservo.sim.sensor.Sensor` on the test bed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np
import pinocchio as pin

from armservo.errors import (
    ConfigError,
    FeaturesOutOfViewError,
    InvalidMeasurementError,
    PointsBehindCameraError,
)
from armservo.geometry.camera import PinholeCamera
from armservo.geometry.checks import as_pixels, as_points
from armservo.sim.sensor import Sensor, SensorOptions

__all__ = ["G_CS_PRINTED", "TestBed", "FilmedScreenCamera", "ScreenSensor", "apply_homography",
           "camera_noise"]

G_CS_PRINTED = np.array([[0.9141, 0.0039, -90.9065],
                         [-0.0375, 0.9358, -50.7003],
                         [0.0, 0.0, 1.0]])
"""The screen-camera calibration matrix printed in Section 3.6.1."""


def apply_homography(H: np.ndarray, uv) -> np.ndarray:
    """Pixels ``uv`` (N, 2) mapped by the homography ``H``: ``p' ~ H p``.

    Raises
    ------
    InvalidMeasurementError
        Not pixels, or a pixel mapped to infinity.
    """
    uv = as_pixels(uv)
    h = np.c_[uv, np.ones(len(uv))] @ np.asarray(H, float).T
    if not np.all(np.abs(h[:, 2]) > 1e-12):
        raise InvalidMeasurementError("homography: a pixel maps to infinity")
    return h[:, :2] / h[:, 2:]


_BANK, _PAD = 4, 96  # noise fields, and the largest offset drawn into them


@lru_cache(maxsize=2)
def _noise_bank(h: int, w: int) -> np.ndarray:
    bank = np.random.default_rng(3601).standard_normal((_BANK, h + _PAD, w + _PAD),
                                                        dtype=np.float32)
    bank.setflags(write=False)
    return bank


def camera_noise(shape: tuple[int, int], rng: np.random.Generator | None = None
                 ) -> np.ndarray:
    """A field of unit Gaussian noise, float32 ``shape``: a window of one of a few
    pre-drawn fields at an offset and with a sign drawn from ``rng`` (7.5 x 10^4 distinct
    fields, ten times cheaper than drawing a frame of normal numbers)."""
    gen = rng if rng is not None else np.random.default_rng()
    i, dy, dx, s = gen.integers((_BANK, _PAD + 1, _PAD + 1, 2))
    h, w = shape
    f = _noise_bank(h, w)[i, dy:dy + h, dx:dx + w]
    return f if s else -f


class FilmedScreenCamera:
    """The virtual camera seen through the screen: ``p_c ~ G A m``, a pinhole model with
    the 3x3 matrix ``A_eff = G A`` (not upper triangular) and the physical camera's
    resolution. It offers what :class:`~armservo.vision.features.CornerDetector` uses:
    ``model``, ``resolution``, ``normalize``, ``project``, ``in_image``, ``margin``.

    Parameters
    ----------
    A : array_like (3, 3)
        The virtual camera's intrinsics.
    G : array_like (3, 3)
        Camera <- screen homography.
    resolution : (int, int)
        The physical camera's width and height, px.
    """

    model = "pinhole"

    def __init__(self, A, G, resolution: Sequence[int], min_depth: float = 1e-6):
        virtual = PinholeCamera(A, (1, 1))  # validates A
        self.A = np.asarray(G, float) @ virtual.A
        self.A = self.A / self.A[2, 2]
        self.A_inv = np.linalg.inv(self.A)
        self.resolution = (int(resolution[0]), int(resolution[1]))
        self.min_depth = float(min_depth)

    def normalize(self, uv) -> np.ndarray:
        """Rays ``(x, y, 1)`` of camera pixels: ``A_eff^-1 p``, scaled to ``z = 1``."""
        h = np.c_[as_pixels(uv), np.ones(len(uv))] @ self.A_inv.T
        return h / h[:, 2:]

    def project(self, points, check_bounds: bool = True) -> np.ndarray:
        """Camera pixels of points in the virtual camera's frame.

        Raises
        ------
        PointsBehindCameraError, FeaturesOutOfViewError, InvalidMeasurementError
        """
        X = as_points(points, 3, "points")
        if not np.all(X[:, 2] > self.min_depth):
            bad = np.flatnonzero(~(X[:, 2] > self.min_depth))
            raise PointsBehindCameraError(f"point(s) {(bad + 1).tolist()} behind the camera")
        h = X @ self.A.T
        p = h[:, :2] / h[:, 2:]
        if check_bounds and not np.all(self.in_image(p)):
            raise FeaturesOutOfViewError(f"feature point(s) outside the {self.resolution[0]}x"
                                         f"{self.resolution[1]} camera image")
        return p

    def in_image(self, uv) -> np.ndarray:
        """Mask of the pixels inside the camera image."""
        uv = as_pixels(uv)
        w, h = self.resolution
        return (uv[:, 0] >= 0) & (uv[:, 0] <= w) & (uv[:, 1] >= 0) & (uv[:, 1] <= h)

    def margin(self, uv) -> float:
        """Smallest distance of the pixels to the camera image's border, px."""
        uv = as_pixels(uv)
        w, h = self.resolution
        return float(np.min(np.minimum.reduce([uv[:, 0], w - uv[:, 0], uv[:, 1],
                                               h - uv[:, 1]])))


@dataclass(frozen=True)
class TestBed:
    """The screen, the physical camera and the calibration the vision software knows.

    Attributes
    ----------
    A : numpy.ndarray (3, 3)
        The virtual camera's intrinsics (Section 3.6.1).
    screen_resolution : (int, int)
        The virtual frame (screen image), px; ``A``'s principal point is its centre.
    G_cs : numpy.ndarray (3, 3)
        The true camera <- screen homography.
    G_cal : numpy.ndarray (3, 3) or None
        The calibration of ``G_cs`` the software uses (None: exact).
    camera_resolution : (int, int)
        The physical camera (the Sony XCD-710CR's 1280 x 768 of Section 3.6.1), px.
    black, contrast : float
        The screen's grey ``black + contrast * g`` for a rendered grey ``g``, as the
        camera sees it.
    surround : float
        Grey of what the camera sees beyond the screen's edge.
    blur_sigma : float
        Lens blur of the camera, camera px.
    image_noise : float
        Gaussian noise of the camera, grey levels (then 8-bit rounding).
    supersample : int
        Supersampling of the virtual renderer (1: none, the screen's pixels are sampled
        from the texture bilinearly).
    """

    __test__ = False  # not a pytest class

    A: np.ndarray
    screen_resolution: tuple = (1280, 1024)
    G_cs: np.ndarray = field(default_factory=lambda: G_CS_PRINTED.copy())
    G_cal: np.ndarray | None = None
    camera_resolution: tuple = (1280, 768)
    black: float = 16.0
    contrast: float = 0.85
    surround: float = 8.0
    blur_sigma: float = 0.6
    image_noise: float = 1.5
    supersample: int = 1

    def __post_init__(self) -> None:
        for name in ("A", "G_cs", "G_cal"):
            M = getattr(self, name)
            if M is None:
                continue
            M = np.asarray(M, float)
            if M.shape != (3, 3) or not np.all(np.isfinite(M)) or \
                    abs(np.linalg.det(M)) < 1e-12:
                raise ConfigError(f"test bed: {name} must be a finite invertible 3x3 matrix")
            object.__setattr__(self, name, M / M[2, 2])
        for name in ("black", "contrast", "surround", "blur_sigma", "image_noise"):
            x = getattr(self, name)
            if not (math.isfinite(x) and x >= 0):
                raise ConfigError(f"test bed: {name} must be a finite number >= 0, got {x!r}")

    # -- geometry ------------------------------------------------------------------
    @property
    def calibration(self) -> np.ndarray:
        """The ``G_cs`` the software uses."""
        return self.G_cs if self.G_cal is None else self.G_cal

    @property
    def virtual_camera(self) -> PinholeCamera:
        """The virtual camera (the pixels the laws use)."""
        return PinholeCamera(self.A, self.screen_resolution)

    def detector_camera(self) -> FilmedScreenCamera:
        """The camera model the detector uses in the camera image: ``G_cal A``."""
        return FilmedScreenCamera(self.A, self.calibration, self.camera_resolution)

    def to_screen(self, uv_camera) -> np.ndarray:
        """Screen pixels of camera pixels, by the calibration: ``G_cal^-1 p_c``."""
        return apply_homography(np.linalg.inv(self.calibration), uv_camera)

    def to_camera(self, uv_screen) -> np.ndarray:
        """Camera pixels of screen pixels, by the calibration: ``G_cal p_s``."""
        return apply_homography(self.calibration, uv_screen)

    def visible_margin(self, uv_screen) -> float:
        """Smallest distance, in screen px, of screen pixels to the border of what the
        camera films of the screen (the screen and the camera image intersected); negative
        outside."""
        uv = as_pixels(uv_screen)
        w, h = self.screen_resolution
        m = np.minimum.reduce([uv[:, 0], w - uv[:, 0], uv[:, 1], h - uv[:, 1]])
        cw, ch = self.camera_resolution
        quad = apply_homography(np.linalg.inv(self.G_cs),  # the camera image on the screen
                                np.array([[0.0, 0.0], [cw, 0.0], [cw, ch], [0.0, ch]]))
        for a, b in zip(quad, np.roll(quad, -1, axis=0), strict=True):  # clockwise edges
            e = b - a
            d = (e[0] * (uv[:, 1] - a[1]) - e[1] * (uv[:, 0] - a[0])) / np.hypot(*e)
            m = np.minimum(m, d)  # inside: positive (y down, clockwise in the image)
        return float(m.min())

    # -- frames --------------------------------------------------------------------
    def film(self, screen_frame: np.ndarray, rng: np.random.Generator | None = None
             ) -> np.ndarray:
        """The camera's frame of a screen image (uint8 ``(h, w)`` of the screen's size)."""
        g = self.black + self.contrast * screen_frame.astype(np.float32)  # the screen
        w, h = self.camera_resolution
        img = cv2.warpPerspective(g, self.G_cs, (w, h), flags=cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_CONSTANT, borderValue=self.surround)
        if self.blur_sigma > 0:  # the lens
            img = cv2.GaussianBlur(img, (0, 0), self.blur_sigma, borderType=cv2.BORDER_REFLECT)
        if self.image_noise > 0:  # the sensor
            img += camera_noise(img.shape, rng) * np.float32(self.image_noise)
        return np.clip(np.rint(img), 0, 255).astype(np.uint8)

    def frame(self, T_camera_patch, target, rng: np.random.Generator | None = None
              ) -> np.ndarray:
        """The camera's frame with the virtual camera at ``T_camera_patch`` from the
        target (``m_bar = R O + t``)."""
        from armservo.vision.render import render

        screen = render(self.virtual_camera, T_camera_patch, target,
                        supersample=self.supersample)
        return self.film(screen, rng)

    def describe(self) -> dict:
        """The test bed as JSON-ready numbers (for the summary)."""
        return {"A": self.A.tolist(), "G_cs": self.G_cs.tolist(),
                "G_cal": self.calibration.tolist(),
                "screen_resolution": list(self.screen_resolution),
                "camera_resolution": list(self.camera_resolution),
                "screen_black_contrast": [self.black, self.contrast],
                "lens_blur_px": self.blur_sigma, "camera_noise_grey": self.image_noise}


class ScreenSensor(Sensor):
    """The run's camera on the test bed: frames at ``options.fps``, each rendered,
    shown and filmed (:meth:`TestBed.frame`), the features tracked in the camera image
    (``options.features``, ``"klt"`` or ``"detect"``) and mapped back to screen pixels
    (:meth:`TestBed.to_screen`): those reach the controller, ``options.latency`` after
    the exposure. ``options.image_noise`` is ignored (the test bed's camera noise is
    used); ``options.pixel_noise`` is added to the screen pixels.

    Parameters
    ----------
    bed : TestBed
    options : SensorOptions
    dt : float
    points_patch : numpy.ndarray (N, 3)
        The feature points in the patch frame.
    patch_pose : callable
        ``patch_pose(t, T_body) -> pinocchio.SE3``, the patch in the world.

    Raises
    ------
    ConfigError
        ``options.features == "exact"``.
    """

    def __init__(self, bed: TestBed, options: SensorOptions, dt: float, points_patch,
                 patch_pose):
        if options.features == "exact":
            raise ConfigError("the test bed's sensor renders frames: features 'klt' or "
                              "'detect'")
        super().__init__(bed.detector_camera(), options, dt, (points_patch, patch_pose))
        self.bed = bed

    def frame(self, t: float, T_wc: pin.SE3, T_body: pin.SE3) -> np.ndarray:
        """The camera's frame of the screen showing the virtual camera's view."""
        return self.bed.frame(T_wc.inverse() * self.patch_pose(t, T_body), self.target,
                              self.rng)

    def measured(self, uv: np.ndarray) -> np.ndarray:
        """Camera pixels back to screen pixels: the calibration replaces the camera's
        (3.6.1)."""
        return self.bed.to_screen(uv)

    def _write(self, frame: np.ndarray, measured, t: float) -> None:
        if self.video is None:
            return
        from armservo.vision.video import overlay

        desired = None if self.desired is None else self.bed.to_camera(self.desired)
        self.video.write(overlay(frame, measured, desired, text=f"t = {t:.3f} s",
                                 scale=1.6))

    def summary(self) -> dict:
        """The base summary, with the camera noise the frames had and the test bed."""
        return {**super().summary(), "image_noise": self.bed.image_noise,
                "testbed": self.bed.describe()}
