"""Printed calibration boards: chessboards and ChArUco boards, their specs, their corners
found in a frame, and the frames a camera with a lens sees of them.

:func:`render_board` draws the frame a camera ``A`` with a lens sees of a board at a pose:
the synthetic views the tests (and the README) calibrate from.

Board coordinates: x to the right along the board's columns, y down along its rows,
z = 0 on the board (into it). A chessboard's origin is its first inner corner; a ChArUco
board's is the outer top-left corner of its squares (OpenCV's).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from armservo.errors import CameraParameterError, ConfigError, InvalidMeasurementError
from armservo.geometry.camera.lens import Lens

__all__ = ["Board", "render_board", "detect_board", "BOARD_FORMS"]

BOARD_FORMS = ("chessboard:COLSxROWS:SQUARE (inner corners, square side in m), e.g. "
               "chessboard:9x6:0.025",
               "charuco:COLSxROWS:SQUARE:MARKER[:DICT] (squares, square and marker sides in "
               "m, an ArUco dictionary, default DICT_4X4_50), e.g. charuco:7x5:0.04:0.03")
"""The accepted forms of a board spec (:meth:`Board.parse`)."""

_MIN_CHARUCO_CORNERS = 6  # a ChArUco view with fewer corners is not used
_MAX_BOARD_PX = 6000  # the largest side of a board image render_board draws
_SUBPIX = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
_NUM = r"(\d+(?:\.\d*)?(?:[eE][-+]?\d+)?|\.\d+(?:[eE][-+]?\d+)?)"


@dataclass(frozen=True)
class Board:
    """A printed calibration board.

    Parameters
    ----------
    kind : str
        ``"chessboard"`` or ``"charuco"``.
    cols, rows : int
        A chessboard's inner corners per row and per column (``9x6``: 10 x 7 squares); a
        ChArUco board's squares.
    square : float
        Side of a square, m.
    marker : float or None
        Side of a ChArUco marker, m (``0 < marker < square``); None for a chessboard.
    dictionary : str
        The ArUco dictionary of a ChArUco board's markers (``cv2.aruco.DICT_*``).

    Raises
    ------
    ConfigError
        Sizes out of range, an unknown kind or dictionary.
    """

    kind: str
    cols: int
    rows: int
    square: float
    marker: float | None = None
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self) -> None:
        if self.kind not in ("chessboard", "charuco"):
            raise ConfigError(f"board: unknown kind {self.kind!r}; {_forms()}")
        least = 3
        for name in ("cols", "rows"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or not least <= v <= 100:
                raise ConfigError(f"board: {name} must be an integer in [{least}, 100], got "
                                  f"{v!r}; {_forms()}")
        if not _positive(self.square):
            raise ConfigError(f"board: the square side must be a number > 0 (m), got "
                              f"{self.square!r}")
        if self.kind == "chessboard":
            if self.marker is not None:
                raise ConfigError("board: a chessboard has no marker size")
            if self.cols == self.rows:  # a square grid: OpenCV's corner order is ambiguous
                raise ConfigError(f"board: a chessboard needs different cols and rows (its "
                                  f"corner order is ambiguous otherwise), got "
                                  f"{self.cols}x{self.rows}")
            return
        if not _positive(self.marker) or not self.marker < self.square:
            raise ConfigError(f"board: the marker side must lie in (0, square = "
                              f"{self.square:g}) m, got {self.marker!r}")
        ok = isinstance(self.dictionary, str) and self.dictionary.startswith("DICT_")
        d = getattr(cv2.aruco, self.dictionary, None) if ok else None
        if not isinstance(d, int):
            raise ConfigError(f"board: unknown ArUco dictionary {self.dictionary!r} (e.g. "
                              f"DICT_4X4_50, DICT_5X5_100, DICT_6X6_250)")
        need = (self.cols * self.rows) // 2
        have = cv2.aruco.getPredefinedDictionary(d).bytesList.shape[0]
        if need > have:
            raise ConfigError(f"board: a {self.cols}x{self.rows} ChArUco board needs {need} "
                              f"markers, {self.dictionary} has {have}")

    @classmethod
    def parse(cls, text: str) -> Board:
        """A board from its spec: ``chessboard:9x6:0.025`` or
        ``charuco:7x5:0.04:0.03[:DICT_4X4_50]``.

        Raises
        ------
        ConfigError
            Not one of :data:`BOARD_FORMS` (the message shows them), or sizes out of range.
        """
        if not isinstance(text, str):
            raise ConfigError(f"board: expected a spec string, got {text!r}; {_forms()}")
        s = text.strip()
        m = re.fullmatch(rf"chessboard:(\d+)[xX](\d+):{_NUM}", s)
        if m:
            return cls("chessboard", int(m[1]), int(m[2]), float(m[3]))
        m = re.fullmatch(rf"charuco:(\d+)[xX](\d+):{_NUM}:{_NUM}(?::(\w+))?", s)
        if m:
            return cls("charuco", int(m[1]), int(m[2]), float(m[3]), float(m[4]),
                       m[5] or "DICT_4X4_50")
        raise ConfigError(f"board: cannot read {text!r}; {_forms()}")

    @property
    def spec(self) -> str:
        """The spec :meth:`parse` reads back."""
        if self.kind == "chessboard":
            return f"chessboard:{self.cols}x{self.rows}:{self.square:g}"
        return f"charuco:{self.cols}x{self.rows}:{self.square:g}:{self.marker:g}:{self.dictionary}"

    @property
    def pattern_size(self) -> tuple[int, int]:
        """Inner corners ``(per row, per column)``, OpenCV's ``patternSize``."""
        if self.kind == "chessboard":
            return self.cols, self.rows
        return self.cols - 1, self.rows - 1

    def object_points(self) -> np.ndarray:
        """The inner corners in board coordinates, m, shape ``(N, 3)``, z = 0, row by row
        (OpenCV's order: ``findChessboardCorners``'s, ChArUco's corner ids)."""
        if self.kind == "charuco":
            return np.asarray(self.charuco().getChessboardCorners(), float).reshape(-1, 3)
        c, r = self.pattern_size
        j, i = np.mgrid[0:r, 0:c]
        return np.column_stack([i.ravel() * self.square, j.ravel() * self.square,
                                np.zeros(c * r)])

    def charuco(self) -> cv2.aruco.CharucoBoard:
        """OpenCV's ``CharucoBoard`` (a ChArUco board only)."""
        if self.kind != "charuco":
            raise ConfigError(f"board: {self.spec} is not a ChArUco board")
        return _charuco(self.cols, self.rows, self.square, self.marker, self.dictionary)

    def _squares_extent(self) -> tuple[float, float, int, int]:
        """``(x0, y0, nx, ny)``: the top-left outer corner of the squares, m, and how many
        squares across and down."""
        if self.kind == "chessboard":
            return -self.square, -self.square, self.cols + 1, self.rows + 1
        return 0.0, 0.0, self.cols, self.rows

    def _layout(self, px_per_m: float) -> tuple[int, int]:
        """``(square_px, margin_px)`` of the image drawn at about ``px_per_m``."""
        if not _positive(px_per_m):
            raise ConfigError(f"board: px per metre must be a number > 0, got {px_per_m!r}")
        sq = max(8, round(self.square * float(px_per_m)))
        return sq, sq // 2

    def image(self, px_per_m: float) -> np.ndarray:
        """The board's printable image: grey ``uint8``, black squares on white, with a white
        margin of half a square.

        Parameters
        ----------
        px_per_m : float
            Resolution, pixels per metre (a square gets ``round(square px_per_m)`` pixels,
            at least 8); print at that resolution for the sizes of the spec.

        Returns
        -------
        numpy.ndarray, uint8, shape (h, w)
        """
        sq, margin = self._layout(px_per_m)
        return _board_image(self, sq, margin)

    def image_homography(self, px_per_m: float) -> np.ndarray:
        """The homography from the pixels of :meth:`image` (centres at integers) to board
        coordinates ``(x, y, 1)``, m."""
        sq, margin = self._layout(px_per_m)
        x0, y0, _, _ = self._squares_extent()
        s = self.square / sq  # metres per pixel
        return np.array([[s, 0.0, x0 - margin * s + 0.5 * s],
                         [0.0, s, y0 - margin * s + 0.5 * s],
                         [0.0, 0.0, 1.0]])


@lru_cache(maxsize=8)
def _charuco(cols: int, rows: int, square: float, marker: float, dictionary: str):
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    return cv2.aruco.CharucoBoard((cols, rows), square, marker, d)


@lru_cache(maxsize=4)
def _board_image(board: Board, sq: int, margin: int) -> np.ndarray:
    _, _, nx, ny = board._squares_extent()
    w, h = nx * sq + 2 * margin, ny * sq + 2 * margin
    if board.kind == "charuco":
        img = board.charuco().generateImage((w, h), marginSize=margin, borderBits=1)
    else:
        j, i = np.mgrid[0:ny, 0:nx]
        cells = np.where((i + j) % 2 == 0, 0, 255).astype(np.uint8)  # top-left black
        img = np.full((h, w), 255, np.uint8)
        img[margin:margin + ny * sq, margin:margin + nx * sq] = np.kron(
            cells, np.ones((sq, sq), np.uint8))
    img.flags.writeable = False
    return img


def render_board(A, resolution, lens: Lens | None, T_camera_board, board: Board, *,
                 supersample: int = 4, rng: np.random.Generator | None = None,
                 noise_sigma: float = 0.0) -> np.ndarray:
    """The grey frame a camera sees of a board.

    The pinhole view (intrinsics ``A_ideal`` of :meth:`Lens.ideal_view`) is drawn on a
    canvas ``supersample`` times finer by warping :meth:`Board.image` with the homography
    ``A_canvas [r1 r2 t] H_board_image``, averaged down (``cv2.INTER_AREA``) and then
    remapped through the lens. Around the board's white margin: mid-grey (128).

    Parameters
    ----------
    A : array_like, shape (3, 3)
        Intrinsics, pixels: upper triangular, positive diagonal, ``A[2, 2] = 1``.
    resolution : (int, int)
        Width and height, pixels.
    lens : Lens or None
        The lens; None: the pinhole.
    T_camera_board : array_like, shape (4, 4)
        Pose of the board in the camera frame (board -> camera).
    board : Board
    supersample : int
        Canvas pixels per image pixel along each axis, 1 to 8.
    rng : numpy.random.Generator, optional
        Source of the noise (a fresh default generator if None).
    noise_sigma : float
        Standard deviation of added Gaussian noise, grey levels (0: none).

    Returns
    -------
    numpy.ndarray, uint8, shape (h, w)

    Raises
    ------
    CameraParameterError
        ``A`` or ``resolution`` invalid, or a lens not invertible over the image.
    InvalidMeasurementError
        A pose that is not a finite 4x4 rigid transform, or a board not in front of the
        camera.
    ConfigError
        ``supersample`` or ``noise_sigma`` out of range.
    """
    A = _check_A(A)
    w, h = _check_resolution(resolution)
    if not isinstance(supersample, int) or isinstance(supersample, bool) \
            or not 1 <= supersample <= 8:
        raise ConfigError(f"render_board: supersample must be an integer in [1, 8], got "
                          f"{supersample!r}")
    if not (isinstance(noise_sigma, int | float) and math.isfinite(noise_sigma)
            and noise_sigma >= 0):
        raise ConfigError(f"render_board: noise_sigma must be a number >= 0, got "
                          f"{noise_sigma!r}")
    T = np.asarray(T_camera_board, dtype=float)
    if T.shape != (4, 4) or not np.isfinite(T).all() or not np.allclose(
            T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6) or not np.allclose(
            T[3], [0, 0, 0, 1]):
        raise InvalidMeasurementError(f"render_board: T_camera_board must be a finite 4x4 "
                                      f"rigid transform, got shape {T.shape}")
    if lens is not None and not lens.is_identity:
        A_ideal, (wi, hi), map_u, map_v = lens.ideal_view(A, (w, h))
    else:
        A_ideal, (wi, hi), map_u, map_v = A, (w, h), None, None

    # the board's outline (with its margin) in the camera frame: in front of the camera
    x0, y0, nx, ny = board._squares_extent()
    pad = board.square / 2
    outline = np.array([[x0 - pad, y0 - pad], [x0 + nx * board.square + pad, y0 - pad],
                        [x0 + nx * board.square + pad, y0 + ny * board.square + pad],
                        [x0 - pad, y0 + ny * board.square + pad]])
    z = (T[:3, :2] @ outline.T + T[:3, 3:4])[2]
    if not np.all(z > 1e-3):
        raise InvalidMeasurementError(f"render_board: the board is not in front of the camera "
                                      f"(depths {np.round(z, 4).tolist()} m)")

    # canvas pixel of image pixel u: k u + (k - 1) / 2 (pixel centres at integers)
    k = supersample
    S = np.array([[k, 0.0, (k - 1) / 2], [0.0, k, (k - 1) / 2], [0.0, 0.0, 1.0]])
    A_canvas = S @ A_ideal
    # the board image about as fine as the canvas where the board is nearest
    ppm = k * max(A_ideal[0, 0], A_ideal[1, 1]) / float(z.min())
    ppm = min(ppm, _MAX_BOARD_PX / ((max(nx, ny) + 1) * board.square))
    img = board.image(ppm)
    Hb = board.image_homography(ppm)
    H = A_canvas @ np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]]) @ Hb
    canvas = cv2.warpPerspective(img, H, (wi * k, hi * k), flags=cv2.INTER_LINEAR,
                                 borderMode=cv2.BORDER_CONSTANT, borderValue=128)
    if map_u is not None:
        # the lens on the canvas: the (smooth) map interpolated to the canvas pixels of the
        # distorted frame, in canvas pixels; then averaged down like the pinhole view
        if k > 1:
            map_u = cv2.resize(map_u, (w * k, h * k), interpolation=cv2.INTER_LINEAR)
            map_v = cv2.resize(map_v, (w * k, h * k), interpolation=cv2.INTER_LINEAR)
            map_u, map_v = map_u * k + (k - 1) / 2, map_v * k + (k - 1) / 2
        canvas = cv2.remap(canvas, map_u.astype(np.float32), map_v.astype(np.float32),
                           cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=128)
    view = cv2.resize(canvas, (w, h), interpolation=cv2.INTER_AREA) if k > 1 else canvas
    if noise_sigma > 0:
        rng = np.random.default_rng() if rng is None else rng
        view = np.clip(view + rng.normal(0.0, noise_sigma, view.shape), 0, 255)
        view = np.round(view).astype(np.uint8)
    return np.ascontiguousarray(view, dtype=np.uint8)


def detect_board(gray: np.ndarray, board: Board) -> tuple[np.ndarray, np.ndarray] | None:
    """The board's corners in a grey frame.

    Parameters
    ----------
    gray : numpy.ndarray, uint8, shape (h, w)
    board : Board

    Returns
    -------
    (object_points, image_points) or None
        Matched corners, ``(N, 3)`` m and ``(N, 2)`` pixels (float32), or None if the
        board is not found (a ChArUco view needs 6 corners, not all on one line).
    """
    if board.kind == "chessboard":
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        found, corners = cv2.findChessboardCorners(gray, board.pattern_size, flags=flags)
        if not found:
            return None
        corners = corners.reshape(-1, 2)
        # refine within a window of about a third of the smallest corner spacing
        c, r = board.pattern_size
        grid = corners.reshape(r, c, 2)
        step = min(np.linalg.norm(np.diff(grid, axis=0), axis=2).min(),
                   np.linalg.norm(np.diff(grid, axis=1), axis=2).min())
        win = int(np.clip(step / 3, 2, 11))
        corners = cv2.cornerSubPix(gray, corners.reshape(-1, 1, 2).astype(np.float32),
                                   (win, win), (-1, -1), _SUBPIX)
        return board.object_points().astype(np.float32), corners.reshape(-1, 2)
    detector = _charuco_detector(board)
    corners, ids, _, _ = detector.detectBoard(gray)
    if ids is None or len(ids) < _MIN_CHARUCO_CORNERS:
        return None
    obj = board.object_points()[ids.ravel()]
    # all on one line: no homography, no use to calibration
    centred = obj[:, :2] - obj[:, :2].mean(axis=0)
    if np.linalg.svd(centred, compute_uv=False)[-1] < 1e-6 * board.square:
        return None
    # refine (the detector's own refinement is coarser): within a window of 0.8 of the
    # white gap between a corner and the nearest marker, at the smallest corner spacing
    uv = corners.reshape(-1, 2).astype(np.float32)
    d = np.linalg.norm(uv[:, None] - uv[None], axis=2)
    np.fill_diagonal(d, np.inf)
    gap = float(d.min()) * (board.square - board.marker) / (2 * board.square)
    win = int(np.clip(0.8 * gap, 2, 11))
    uv = cv2.cornerSubPix(gray, uv.reshape(-1, 1, 2), (win, win), (-1, -1), _SUBPIX)
    return obj.astype(np.float32), uv.reshape(-1, 2)


@lru_cache(maxsize=4)
def _charuco_detector(board: Board) -> cv2.aruco.CharucoDetector:
    return cv2.aruco.CharucoDetector(board.charuco())


def _forms() -> str:
    return "accepted forms: " + "; ".join(BOARD_FORMS)


def _positive(x) -> bool:
    return (isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
            and x > 0)


def _check_A(A) -> np.ndarray:
    a = np.asarray(A, dtype=float)
    if a.shape != (3, 3) or not np.isfinite(a).all() or a[0, 0] <= 0 or a[1, 1] <= 0 \
            or a[1, 0] != 0 or a[2, 0] != 0 or a[2, 1] != 0 or a[2, 2] != 1:
        raise CameraParameterError(f"A must be 3x3 upper triangular with a positive diagonal "
                                   f"and A[2, 2] = 1, got {np.asarray(A).tolist()}")
    return a


def _check_resolution(resolution) -> tuple[int, int]:
    try:
        w, h = resolution
    except (TypeError, ValueError):
        raise CameraParameterError(f"resolution must be (width, height), got "
                                   f"{resolution!r}") from None
    if not all(isinstance(v, int | np.integer) and not isinstance(v, bool) and v > 0
               for v in (w, h)):
        raise CameraParameterError(f"resolution must be two integers > 0, got {resolution!r}")
    return int(w), int(h)
