"""Camera calibration from views of a printed board (OpenCV).

A user films a printed chessboard or ChArUco board (:mod:`armservo.vision.boards`) with
the camera; :func:`calibrate` detects the board in every frame and runs
``cv2.calibrateCamera``; the :class:`CalibrationResult` gives the ``[camera]`` block of an
armservo robot config (``robots/ur5.toml``): intrinsics ``A`` (pixels, OpenCV's
convention: pixel centres at integers) and the lens ``distortion = [k1, k2, p1, p2, k3]``
(:class:`~armservo.geometry.camera.lens.Lens`). The boards' names are re-exported here.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import cv2
import numpy as np

from armservo.errors import CameraParameterError, ConfigError, InvalidMeasurementError
from armservo.geometry.camera.lens import Lens
from armservo.vision.boards import (
    BOARD_FORMS,
    Board,
    _check_resolution,
    detect_board,
    render_board,
)

__all__ = ["Board", "CalibrationResult", "render_board", "calibrate", "detect_board",
           "MIN_VIEWS", "BOARD_FORMS"]

MIN_VIEWS = 5
"""The fewest views with the board found that :func:`calibrate` accepts."""

_CALIB = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 200, 1e-12)


@dataclass(frozen=True)
class CalibrationResult:
    """What :func:`calibrate` found.

    Attributes
    ----------
    A : numpy.ndarray, shape (3, 3)
        Intrinsics ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``, pixels.
    distortion : tuple of float
        OpenCV's ``(k1, k2, p1, p2, k3)`` (or 4 or 8 coefficients).
    resolution : (int, int)
        Width and height of the frames, pixels.
    rms_px : float
        RMS reprojection error over every corner of the views used, pixels
        (``cv2.calibrateCamera``'s).
    views_used, views_total : int
        Frames with the board found (and used), frames read.
    board : str
        The board's spec.
    per_view_rms_px : tuple of float
        RMS reprojection error of each view used, pixels.
    """

    A: np.ndarray
    distortion: tuple[float, ...]
    resolution: tuple[int, int]
    rms_px: float
    views_used: int
    views_total: int
    board: str = ""
    per_view_rms_px: tuple[float, ...] = field(default=(), repr=False)

    @property
    def lens(self) -> Lens:
        """The distortion as a :class:`Lens`."""
        return Lens(self.distortion)

    def summary(self) -> dict:
        """A JSON-ready dict: fx, fy, cx, cy, distortion, resolution, rms_px, views_used,
        views_total, board."""
        A = self.A
        return {"fx": float(A[0, 0]), "fy": float(A[1, 1]), "cx": float(A[0, 2]),
                "cy": float(A[1, 2]), "distortion": [float(x) for x in self.distortion],
                "resolution": list(self.resolution), "rms_px": float(self.rms_px),
                "views_used": self.views_used, "views_total": self.views_total,
                "board": self.board}

    def camera_block(self) -> str:
        """The ``[camera]`` table of an armservo robot config (``robots/ur5.toml``), TOML
        text ending in a newline; numbers are written so they read back exactly."""
        A = self.A
        w, h = self.resolution
        dist = ", ".join(repr(float(x)) for x in self.distortion)
        board = f" with {self.board}" if self.board else ""
        return (
            "[camera]\n"
            f"# calibrated by `armservo calibrate`{board}: RMS reprojection error "
            f"{self.rms_px:.4f} px over {self.views_used} views ({self.views_total} frames "
            f"read)\n"
            'model = "pinhole"\n'
            f"fx = {float(A[0, 0])!r}\n"
            f"fy = {float(A[1, 1])!r}\n"
            f"cx = {float(A[0, 2])!r}\n"
            f"cy = {float(A[1, 2])!r}\n"
            f"skew = {float(A[0, 1])!r}\n"
            f"resolution = [{w}, {h}]             # width, height in pixels\n"
            f"distortion = [{dist}]   # k1, k2, p1, p2, k3 (OpenCV's order)\n")



def calibrate(frames: Iterable[np.ndarray], board: Board, *,
              resolution: tuple[int, int] | None = None, coefficients: int = 5,
              min_views: int = MIN_VIEWS) -> CalibrationResult:
    """Calibrate a camera from frames showing a board.

    Frames where the board is not found are skipped; the others go to
    ``cv2.calibrateCamera`` (skew 0).

    Parameters
    ----------
    frames : iterable of numpy.ndarray
        ``uint8`` grey ``(h, w)`` or BGR ``(h, w, 3)`` images, all the same size (read
        one at a time: a video's iterator is fine).
    board : Board
    resolution : (int, int), optional
        The frames' expected (width, height); by default the first frame's.
    coefficients : int
        Distortion coefficients to estimate: 4 ``(k1, k2, p1, p2)``, 5 (with k3) or 8
        (OpenCV's rational model).
    min_views : int
        The fewest views with the board found that are accepted (at least 3).

    Returns
    -------
    CalibrationResult

    Raises
    ------
    ConfigError
        No frames; frames of different sizes (or not of ``resolution``); fewer than
        ``min_views`` frames with the board found (the message says how many were read
        and how many showed it); bad arguments.
    InvalidMeasurementError
        A frame that is not a ``uint8`` grey or BGR image.
    CameraParameterError
        The estimate is not a valid camera (not finite, non-positive focal lengths).
    """
    if not isinstance(board, Board):
        raise ConfigError(f"calibrate: expected a Board, got {type(board).__name__}")
    if coefficients not in (4, 5, 8):
        raise ConfigError(f"calibrate: coefficients must be 4, 5 or 8, got {coefficients!r}")
    if not isinstance(min_views, int) or min_views < 3:
        raise ConfigError(f"calibrate: min_views must be an integer >= 3, got {min_views!r}")
    size = None if resolution is None else _check_resolution(resolution)
    obj_pts: list[np.ndarray] = []
    img_pts: list[np.ndarray] = []
    total = 0
    for frame in frames:
        img = np.asarray(frame)
        if img.dtype != np.uint8 or not (img.ndim == 2 or (img.ndim == 3
                                                            and img.shape[2] in (3, 4))):
            raise InvalidMeasurementError(f"calibrate: frame {total} is not a uint8 grey or "
                                          f"BGR image (got {img.dtype} of shape {img.shape})")
        wh = (img.shape[1], img.shape[0])
        if size is None:
            size = wh
        elif wh != size:
            what = "the first frame's" if resolution is None else "the resolution asked for"
            raise ConfigError(f"calibrate: frame {total} is {wh[0]}x{wh[1]}, {what} is "
                              f"{size[0]}x{size[1]}: every frame must have the same size")
        gray = img if img.ndim == 2 else cv2.cvtColor(
            img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
        total += 1
        found = detect_board(gray, board)
        if found is not None:
            obj_pts.append(found[0])
            img_pts.append(found[1])
    if total == 0:
        raise ConfigError("calibrate: no frames to calibrate from")
    if len(obj_pts) < min_views:
        raise ConfigError(f"calibrate: the board {board.spec} was found in {len(obj_pts)} of "
                          f"{total} frames read; at least {min_views} views are needed (film "
                          f"the whole board from several angles, check the board spec)")
    flags = {4: cv2.CALIB_FIX_K3, 5: 0, 8: cv2.CALIB_RATIONAL_MODEL}[coefficients]
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
        obj_pts, img_pts, size, None, None, flags=flags, criteria=_CALIB)
    K = np.asarray(K, float)
    dist = np.asarray(dist, float).ravel()[:coefficients]
    if not (np.isfinite(K).all() and np.isfinite(dist).all() and K[0, 0] > 0 and K[1, 1] > 0
            and math.isfinite(rms)):
        raise CameraParameterError(f"calibrate: cv2.calibrateCamera gave no valid camera "
                                   f"(A = {K.tolist()}, distortion = {dist.tolist()})")
    per_view = []
    for o, p, rv, tv in zip(obj_pts, img_pts, rvecs, tvecs, strict=True):
        q, _ = cv2.projectPoints(o, rv, tv, K, dist)
        per_view.append(float(np.sqrt(np.mean(np.sum((q.reshape(-1, 2) - p) ** 2, axis=1)))))
    A = np.array([[K[0, 0], 0.0, K[0, 2]], [0.0, K[1, 1], K[1, 2]], [0.0, 0.0, 1.0]])
    return CalibrationResult(A=A, distortion=tuple(float(x) for x in dist),
                             resolution=(int(size[0]), int(size[1])), rms_px=float(rms),
                             views_used=len(obj_pts), views_total=total, board=board.spec,
                             per_view_rms_px=tuple(per_view))
