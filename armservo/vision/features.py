"""Feature points from camera frames: X-corner detection and KLT tracking.

:class:`CornerDetector` finds the target's ArUco marker, which gives the homography of
the target's plane roughly (on the camera's rays, so it serves the catadioptric camera
too), predicts every X-corner from it, and refines each with ``cv2.cornerSubPix`` in a
window sized from the predicted local scale so that it stays inside the corner's 2x2
checker block. Each refined corner is checked: it moved little from its prediction and
its four quadrants alternate dark and light. :class:`KLTTracker` follows the corners
frame to frame with pyramidal Lucas-Kanade and a forward-backward check, refines them
the same way, and re-detects when a point is lost.

Pixels are OpenCV's (centres at integers), the convention of ``camera.project``; the
points come back in the target's order, whatever the in-plane rotation.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from armservo.errors import (
    ConfigError,
    FeaturesOutOfViewError,
    InvalidMeasurementError,
    PointsBehindCameraError,
)
from armservo.vision.errors import FeatureLostError
from armservo.vision.target import Target

__all__ = ["CornerDetector", "KLTTracker", "ray_homography", "as_gray"]

_SUBPIX = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-3)


def as_gray(frame) -> np.ndarray:
    """A frame as a contiguous ``uint8`` grey image (BGR frames are converted).

    Raises
    ------
    InvalidMeasurementError
        Not an ``(h, w)`` or ``(h, w, 3)`` ``uint8`` image.
    """
    img = np.asarray(frame)
    if img.dtype != np.uint8:
        raise InvalidMeasurementError(f"frame: expected uint8 pixels, got {img.dtype}")
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    elif img.ndim == 3 and img.shape[2] == 1:
        img = img[..., 0]
    if img.ndim != 2 or min(img.shape) < 8:
        raise InvalidMeasurementError(f"frame: expected a grey or BGR image, got shape "
                                      f"{img.shape}")
    return np.ascontiguousarray(img)


def ray_homography(xy: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """``G`` with ``rays_i ~ G (x_i, y_i, 1)``, positive scale, ``||G||_F = 1`` (DLT).

    Raises
    ------
    FeatureLostError
        Fewer than 4 correspondences, or a degenerate configuration.
    """
    n = len(xy)
    if n < 4:
        raise FeatureLostError(f"a homography needs 4 points, got {n}")
    sc = max(float(np.abs(xy[:, :2]).max()), 1e-300)  # conditioning: x, y of order 1
    D = np.diag([1.0 / sc, 1.0 / sc, 1.0])
    X = np.c_[xy[:, :2] / sc, np.ones(n)]
    z = np.zeros(3)
    rows = []
    for (a, b, c), P in zip(rays, X, strict=True):  # [r]_x G P = 0 (rank 2 of 3 rows)
        rows += [np.r_[z, -c * P, b * P], np.r_[c * P, z, -a * P], np.r_[-b * P, a * P, z]]
    _, sv, Vt = np.linalg.svd(np.array(rows))
    if not sv[-2] > 1e-9 * sv[0]:
        raise FeatureLostError("the feature points do not determine the target's plane")
    G = Vt[-1].reshape(3, 3) @ D
    if np.einsum("ij,ij->", rays, np.c_[xy[:, :2], np.ones(n)] @ G.T) < 0.0:
        G = -G  # the rays point at the plane, not away
    return G / np.linalg.norm(G)


class CornerDetector:
    """X-corners of a :class:`Target` in a frame, in the target's point order.

    Parameters
    ----------
    target : Target
    camera : PinholeCamera or CatadioptricCamera
        Its ``lift`` (catadioptric) or ``normalize`` (pinhole) gives the rays, its
        ``project`` the predicted pixels.
    max_window : int
        Largest half side of the ``cornerSubPix`` window, px.
    min_window : int
        Smallest half side: a corner smaller than this in the frame is lost.
    min_contrast : float
        Least difference between the mean grey of the light and of the dark quadrants of
        a corner (sampled near it and half a square away), grey levels.
    max_shift : float, optional
        Largest distance a corner may move from its prediction during refinement, px
        (default: 0.35 of the window's half side, at least 3 px; the marker predicts the
        corners within 2 px, blurred and noisy frames included).

    Raises
    ------
    ConfigError
        A target that is not a :class:`Target`.
    """

    def __init__(self, target: Target, camera, *, max_window: int = 15, min_window: int = 2,
                 min_contrast: float = 20.0, max_shift: float | None = None):
        if not isinstance(target, Target):
            raise ConfigError(f"CornerDetector: target must be a Target, got "
                              f"{type(target).__name__}")
        if not 1 <= int(min_window) <= int(max_window):
            raise ConfigError(f"CornerDetector: need 1 <= min_window <= max_window, got "
                              f"{min_window}, {max_window}")
        self.target, self.camera = target, camera
        self.max_window, self.min_window = int(max_window), int(min_window)
        self.min_contrast = float(min_contrast)
        self.max_shift = max_shift
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        self._aruco = cv2.aruco.ArucoDetector(target.dictionary, params)
        q = target.square
        # offsets in the patch plane from a point: its block's corners (the edges bound
        # the refinement window) and quadrant samples (the contrast check)
        self._block = np.array([[q, q], [q, -q], [-q, -q], [-q, q]])
        # quadrant samples at 0.2 q and 0.5 q along the diagonals: (dark, dark, light, light)
        quads = np.array([[-1.0, 1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, -1.0]])
        self._quadrants = np.vstack([0.2 * q * quads, 0.5 * q * quads])
        self.G: np.ndarray | None = None  # the last plane homography (rays ~ G (x, y, 1))

    # -- geometry -------------------------------------------------------------------
    def rays(self, uv: np.ndarray) -> np.ndarray:
        """Rays of pixels ``uv`` (N, 2) of the camera (through its lens, if any)."""
        if getattr(self.camera, "model", "pinhole") == "catadioptric":
            return self.camera.lift(uv)
        lens = getattr(self.camera, "lens", None)
        return self.camera.normalize(uv if lens is None else lens.undistort(uv, self.camera.A))

    def project_plane(self, G: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """Pixels of patch points ``(x, y)`` through the plane homography ``G``.

        Raises
        ------
        FeaturesOutOfViewError
            A point the camera cannot image (behind it).
        """
        r = np.c_[xy[:, :2], np.ones(len(xy))] @ G.T
        try:
            p = self.camera.project(r, check_bounds=False)
            lens = getattr(self.camera, "lens", None)
            return p if lens is None else lens.distort(p, self.camera.A)
        except (PointsBehindCameraError, InvalidMeasurementError) as exc:  # no image
            raise FeaturesOutOfViewError(f"feature point(s) outside the camera's view: "
                                         f"{exc}") from exc

    def marker(self, frame) -> np.ndarray:
        """Pixel corners of the target's marker (4, 2), ArUco order.

        Raises
        ------
        FeatureLostError
            The marker is not found.
        """
        img = as_gray(frame)
        corners, ids, _ = self._aruco.detectMarkers(img)
        if ids is None:
            raise FeatureLostError(f"the target's marker ({self.target.dictionary_name} "
                                   f"#{self.target.marker_id}) is not in the frame")
        found = [c.reshape(4, 2) for c, i in zip(corners, ids.ravel(), strict=True)
                 if i == self.target.marker_id]
        if not found:
            raise FeatureLostError(f"the target's marker ({self.target.dictionary_name} "
                                   f"#{self.target.marker_id}) is not in the frame "
                                   f"(other ids: {sorted(set(ids.ravel().tolist()))})")
        return max(found, key=lambda c: cv2.contourArea(c.astype(np.float32))).astype(float)

    def predict(self, frame) -> tuple[np.ndarray, np.ndarray]:
        """Predicted pixels of the points (N, 2) and the plane homography, from the marker.

        Raises
        ------
        FeatureLostError, FeaturesOutOfViewError
        """
        m = self.marker(frame)
        G = ray_homography(self.target.marker_corners, self.rays(m))
        return self.project_plane(G, self.target.points), G

    # -- refinement -----------------------------------------------------------------
    def windows(self, G: np.ndarray, uv: np.ndarray) -> np.ndarray:
        """Half sides of the refinement windows at pixels ``uv`` (N,), px: the largest
        axis-aligned square (with a pixel and a half to spare) that fits in the disc
        inscribed in each corner's checker block, capped at ``max_window``."""
        P = self.target.points[:, :2]
        out = np.empty(len(P))
        for i, (O, p) in enumerate(zip(P, uv, strict=True)):
            c = self.project_plane(G, O + self._block)
            e = np.roll(c, -1, axis=0) - c  # the block's 4 edges
            f = p - c
            d = np.abs(e[:, 0] * f[:, 1] - e[:, 1] * f[:, 0]) / np.maximum(
                np.hypot(e[:, 0], e[:, 1]), 1e-12)
            out[i] = min(math.floor((d.min() - 2.5) / math.sqrt(2.0)), self.max_window)
        return out

    def refine(self, frame, guess: np.ndarray, G: np.ndarray) -> np.ndarray:
        """Sub-pixel X-corners near ``guess`` (N, 2), checked, in the same order.

        Raises
        ------
        FeaturesOutOfViewError
            A corner's window leaves the frame.
        FeatureLostError
            A corner too small to refine, moved too far, or without the checker's
            contrast.
        """
        img = as_gray(frame)
        h, w = img.shape
        guess = np.asarray(guess, float)
        win = self.windows(G, guess)
        out = np.empty_like(guess)
        for i, (p, r) in enumerate(zip(guess, win, strict=True)):
            if r < self.min_window:
                raise FeatureLostError(f"feature point {i + 1}: its checker block is too "
                                       f"small in the frame to refine (window {r:.0f} px)")
            # the window inside the frame, with a pixel for the gradient
            room = min(p[0] - 1.0, w - 2.0 - p[0], p[1] - 1.0, h - 2.0 - p[1])
            if not room >= self.min_window:
                raise FeaturesOutOfViewError(f"feature point {i + 1} at {p.round(2).tolist()}"
                                             f" outside or at the border of the {w}x{h} frame")
            r = int(min(r, math.floor(room)))
            c = cv2.cornerSubPix(img, p.astype(np.float32).reshape(1, 1, 2), (r, r), (-1, -1),
                                 _SUBPIX).reshape(2).astype(float)
            shift = float(np.hypot(*(c - p)))
            limit = max(3.0, 0.35 * r) if self.max_shift is None else float(self.max_shift)
            if not shift <= limit:
                raise FeatureLostError(f"feature point {i + 1}: the corner moved {shift:.2f} "
                                       f"px from its prediction (> {limit:.2f} px)")
            out[i] = c
        self.check_contrast(img, out, G)
        return out

    def check_contrast(self, img: np.ndarray, uv: np.ndarray, G: np.ndarray) -> None:
        """Raise :class:`FeatureLostError` unless, near each corner (a fifth of a square
        along the diagonals) and half a square away, both dark quadrants (those of the
        ink squares) are darker than both light ones by ``min_contrast``, and the two of
        each kind agree to half the contrast: a quadrant hidden by something else (an
        arm, an obstacle) breaks one of the two."""
        P = self.target.points[:, :2]
        for i, (O, p) in enumerate(zip(P, uv, strict=True)):
            q = self.project_plane(G, np.vstack([O, O + self._quadrants]))
            q = q[1:] - q[0] + p  # about the refined corner
            g = cv2.remap(img, q[:, 0:1].astype(np.float32), q[:, 1:2].astype(np.float32),
                          cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(-1, 4)
            g = g.astype(float)
            contrast = float(np.min(np.minimum(g[:, 2], g[:, 3]) - np.maximum(g[:, 0],
                                                                             g[:, 1])))
            if not contrast >= self.min_contrast:
                raise FeatureLostError(f"feature point {i + 1}: no checker corner there "
                                       f"(contrast {contrast:.1f} < {self.min_contrast:g} "
                                       f"grey levels)")
            mean = 0.5 * (g[:, 2] + g[:, 3] - g[:, 0] - g[:, 1])
            odd = np.maximum(np.abs(g[:, 0] - g[:, 1]), np.abs(g[:, 2] - g[:, 3]))
            if not np.all(odd <= 0.5 * mean):
                k = int(np.argmax(odd / mean))
                raise FeatureLostError(f"feature point {i + 1}: its checker quadrants "
                                       f"disagree ({odd[k]:.0f} grey levels between two of a"
                                       f" kind, contrast {mean[k]:.0f}): partly hidden")

    def detect(self, frame) -> np.ndarray:
        """X-corners of the target (N, 2), in the target's order.

        Raises
        ------
        InvalidMeasurementError
            Not a ``uint8`` image.
        FeatureLostError
            No marker, or a corner that fails its checks.
        FeaturesOutOfViewError
            A corner outside (or at the border of) the frame.
        """
        img = as_gray(frame)
        guess, G = self.predict(img)
        uv = self.refine(img, guess, G)
        if self.target.n >= 4:  # the plane from all the corners: better for the tracker
            try:
                G = ray_homography(self.target.points, self.rays(uv))
            except FeatureLostError:
                pass
        self.G = G
        return uv


class KLTTracker:
    """Feature points followed frame to frame: pyramidal Lucas-Kanade, a forward-backward
    check, ``cornerSubPix`` refinement, and re-detection when a point is lost.

    Parameters
    ----------
    detector : CornerDetector
    win_size : int
        Lucas-Kanade window side, px.
    max_level : int
        Pyramid levels above the frame.
    fb_threshold : float
        Largest forward-backward distance of a tracked point, px.
    refine : bool
        Refine the tracked points as X-corners (and check them).

    Attributes
    ----------
    points : numpy.ndarray or None
        The last points (N, 2).
    detections : int
        Full detections so far (the first one included).
    """

    def __init__(self, detector: CornerDetector, *, win_size: int = 21, max_level: int = 3,
                 fb_threshold: float = 0.5, refine: bool = True):
        self.detector = detector
        self.win_size, self.max_level = int(win_size), int(max_level)
        self.fb_threshold, self.refine = float(fb_threshold), bool(refine)
        self._criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)
        self.detections = 0
        self.reset()

    def reset(self) -> None:
        """Forget the track: the next frame is detected afresh."""
        self.points: np.ndarray | None = None
        self._prev: np.ndarray | None = None
        self.lost: str | None = None  # why the last re-detection happened

    def _detect(self, img: np.ndarray) -> np.ndarray:
        self.detections += 1
        try:
            uv = self.detector.detect(img)
        except (FeatureLostError, FeaturesOutOfViewError):
            self.reset()
            raise
        self.points, self._prev = uv, img
        return uv.copy()

    def track(self, frame) -> np.ndarray:
        """The points in this frame (N, 2), in the target's order.

        Raises
        ------
        InvalidMeasurementError
            Not a ``uint8`` image, or one of another size.
        FeatureLostError, FeaturesOutOfViewError
            A point lost and no re-detection (the track is reset).
        """
        img = as_gray(frame)
        if self._prev is None:
            return self._detect(img)
        if img.shape != self._prev.shape:
            raise InvalidMeasurementError(f"frame: size {img.shape} differs from the track's "
                                          f"{self._prev.shape}")
        p0 = self.points.astype(np.float32).reshape(-1, 1, 2)
        lk = dict(winSize=(self.win_size, self.win_size), maxLevel=self.max_level,
                  criteria=self._criteria)
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(self._prev, img, p0, None, **lk)
        p0b, st0, _ = cv2.calcOpticalFlowPyrLK(img, self._prev, p1, None, **lk)
        fb = np.linalg.norm((p0b - p0).reshape(-1, 2), axis=1)
        good = (st1.ravel() == 1) & (st0.ravel() == 1) & (fb <= self.fb_threshold)
        uv = p1.reshape(-1, 2).astype(float)
        if not good.all():
            self.lost = (f"point(s) {(np.flatnonzero(~good) + 1).tolist()} lost by the "
                         f"optical flow")
            return self._detect(img)
        if self.refine:
            try:
                G = self.detector.G
                if self.target_n >= 4:
                    G = ray_homography(self.detector.target.points, self.detector.rays(uv))
                uv = self.detector.refine(img, uv, G)
                self.detector.G = G
            except (FeatureLostError, FeaturesOutOfViewError) as exc:
                self.lost = str(exc)
                return self._detect(img)
        self.points, self._prev = uv, img
        return uv.copy()

    @property
    def target_n(self) -> int:
        """Number of points tracked."""
        return self.detector.target.n
