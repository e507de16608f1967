"""A printable planar target: X-corners at the feature points and an ArUco marker.

Layout (patch frame, z = 0 plane, seen from its front, the ``+z`` side)
-----------------------------------------------------------------------
Each feature point ``O_i`` is the centre of a 2x2 checker block of squares of side
``square``: the block's top-left and bottom-right squares (as seen from the front, image
right = ``+x``, image down = ``-y``) are ink, the two others paper, so ``O_i`` is a saddle
(X-corner) whatever the view. An ArUco marker (its black border included) sits at the
middle of the points' bounding box, kept clear of every block by a quiet zone of one
marker cell; it identifies the target and fixes its orientation, so the detector returns
the points in their given order. A paper border of ``border`` surrounds everything.

Texture
-------
A grey ``uint8`` image whose pixel ``(col, row)`` (OpenCV convention: pixel centres at
integers, an edge at ``-0.5``) covers a square of side ``pixel_size`` of the patch;
:attr:`Target.H_patch_texture` maps ``(col, row, 1)`` to ``(x, y, 1)`` in metres. The
checker squares are drawn with their exact area coverage of each texture pixel, so a
corner off the texture grid is still exact (in the area sense); the marker is aligned on
the grid (whole texture pixels per cell).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from armservo.errors import ConfigError, InvalidMeasurementError
from armservo.geometry.checks import as_points

__all__ = ["Target"]

_DICTIONARIES = {name: getattr(cv2.aruco, name) for name in dir(cv2.aruco)
                 if name.startswith("DICT_")}


def _coverage(lo: float, hi: float, n: int) -> np.ndarray:
    """Fraction of each pixel ``k`` (spanning ``[k - 0.5, k + 0.5]``) inside ``[lo, hi]``."""
    k = np.arange(n, dtype=float)
    return np.clip(np.minimum(hi, k + 0.5) - np.maximum(lo, k - 0.5), 0.0, 1.0)


class Target:
    """A planar target whose X-corners are the feature points, plus an ArUco marker.

    Parameters
    ----------
    points_patch : array_like, shape (N, 3)
        Feature points ``O_i`` in the patch frame, ``z = 0`` (a
        :class:`~armservo.sim.scene.PlanarPatch` is accepted too). Their order is kept.
    square : float, optional
        Side of a checker square, m. Default: ``0.175`` of the smallest Chebyshev distance
        between two points (``0.35 s`` for the square patch of half side ``s``).
    marker_id : int
        Id of the marker in ``dictionary``.
    dictionary : str or int
        A ``cv2.aruco`` predefined dictionary, by name (``"DICT_4X4_50"``) or constant.
    marker_size : float, optional
        Side of the marker with its black border, m. Default: the largest that keeps one
        cell of quiet zone clear of every checker block.
    border : float, optional
        Paper border around the blocks and the marker, m. Default: ``square``.
    pixels_per_square : int
        Texture resolution: texture pixels per checker square side.
    ink, paper : int
        Grey levels of the print (0-255).

    Raises
    ------
    InvalidMeasurementError
        Malformed points, or points off the ``z = 0`` plane.
    ConfigError
        Overlapping checker blocks, no room for the marker, or a bad parameter.

    Attributes
    ----------
    points : numpy.ndarray, shape (N, 3)
    square, pixel_size, border : float
    texture : numpy.ndarray, shape (H, W), uint8
    H_patch_texture : numpy.ndarray, shape (3, 3)
        Texture pixel ``(col, row, 1)`` to patch ``(x, y, 1)``, m.
    H_texture_patch : numpy.ndarray, shape (3, 3)
        Its inverse.
    marker_corners : numpy.ndarray, shape (4, 3)
        Outer corners of the marker in the patch frame, in ArUco's order (top left, top
        right, bottom right, bottom left, as seen from the front).
    extent : numpy.ndarray, shape (4, 3)
        Corners of the texture's outer edge in the patch frame (same order).
    """

    def __init__(self, points_patch, *, square: float | None = None, marker_id: int = 0,
                 dictionary: str | int = "DICT_4X4_50", marker_size: float | None = None,
                 border: float | None = None, pixels_per_square: int = 128,
                 ink: int = 30, paper: int = 220):
        pts = as_points(getattr(points_patch, "points", points_patch), 3, "target points")
        xy = pts[:, :2]
        scale = max(float(np.abs(xy).max()), 1e-300)
        if np.abs(pts[:, 2]).max() > 1e-9 * scale:
            raise InvalidMeasurementError("target points must lie in the z = 0 plane of the patch")
        n = pts.shape[0]
        cheb = np.abs(xy[:, None] - xy[None]).max(axis=2) + np.where(np.eye(n), np.inf, 0.0)
        d_min = float(cheb.min()) if n > 1 else math.inf
        if not d_min > 0.0:
            raise ConfigError("target: two feature points coincide")
        if square is None:
            if not math.isfinite(d_min):
                raise ConfigError("target: give 'square' for a single feature point")
            square = 0.175 * d_min
        self.square = self._positive(square, "square")
        if not 2.0 * self.square < d_min:  # blocks are [O - q, O + q]^2
            raise ConfigError(f"target: checker blocks of side {2 * self.square:.4g} m overlap "
                              f"(closest points {d_min:.4g} m apart, Chebyshev)")
        self.border = self.square if border is None else self._positive(border, "border")
        ppsq = int(pixels_per_square)
        if ppsq != pixels_per_square or not 4 <= ppsq <= 4096:
            raise ConfigError(f"target: pixels_per_square must be an integer in [4, 4096], "
                              f"got {pixels_per_square!r}")
        if not (0 <= int(ink) < int(paper) <= 255):
            raise ConfigError(f"target: need 0 <= ink < paper <= 255, got {ink}, {paper}")
        self.ink, self.paper = int(ink), int(paper)
        self.points = pts
        self.pixel_size = self.square / ppsq
        self.dictionary_name, self.dictionary = self._dictionary(dictionary)
        n_ids = self.dictionary.bytesList.shape[0]
        if int(marker_id) != marker_id or not 0 <= int(marker_id) < n_ids:
            raise ConfigError(f"target: marker_id must be an integer in [0, {n_ids}), "
                              f"got {marker_id!r}")
        self.marker_id = int(marker_id)
        self.marker_cells = self.dictionary.markerSize + 2  # with a 1-cell black border
        self._layout(marker_size)
        self._render_layers: dict | None = None  # the renderer's cache of the texture

    # -- construction -------------------------------------------------------------
    @classmethod
    def square_patch(cls, half_side: float, **kwargs) -> Target:
        """The target of :func:`armservo.sim.scene.square_patch`: O1 = (s, s),
        O2 = (s, -s), O3 = (-s, s), O4 = (-s, -s)."""
        s = cls._positive(half_side, "half_side")
        return cls(np.array([[s, s, 0.0], [s, -s, 0.0], [-s, s, 0.0], [-s, -s, 0.0]]),
                   **kwargs)

    @staticmethod
    def _positive(x, name: str) -> float:
        try:
            v = float(x)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"target: {name} must be a number, got {x!r}") from exc
        if not (math.isfinite(v) and v > 0.0):
            raise ConfigError(f"target: {name} must be positive and finite, got {x!r}")
        return v

    @staticmethod
    def _dictionary(d):
        if isinstance(d, str):
            if d not in _DICTIONARIES:
                raise ConfigError(f"target: unknown ArUco dictionary {d!r}")
            name = d
        else:
            names = [k for k, v in _DICTIONARIES.items() if v == d]
            if not names:
                raise ConfigError(f"target: unknown ArUco dictionary {d!r}")
            name = names[0]
        return name, cv2.aruco.getPredefinedDictionary(_DICTIONARIES[name])

    def _layout(self, marker_size: float | None) -> None:
        q, dp = self.square, self.pixel_size
        xy = self.points[:, :2]
        centre = 0.5 * (xy.min(axis=0) + xy.max(axis=0))
        # half side of the largest square around the centre clear of every block
        clear = float((np.abs(xy - centre).max(axis=1) - q).min())
        cells = self.marker_cells
        if marker_size is None:
            marker_size = 2.0 * clear * cells / (cells + 2) * 0.999
        side = self._positive(marker_size, "marker_size")
        cell_px = int(math.floor(side / cells / dp + 1e-9))
        if cell_px < 2:
            raise ConfigError(f"target: the marker ({side:.4g} m) is too small for the texture "
                              f"resolution ({dp:.4g} m per pixel)")
        side = cell_px * cells * dp
        if side * (cells + 2) / cells / 2.0 > clear:  # marker + one quiet cell each side
            raise ConfigError(f"target: no room for a {side:.4g} m marker with its quiet zone "
                              f"between the checker blocks (half side {clear:.4g} m free)")
        # texture grid: column edges x0 + k dp, row edges y1 - k dp
        lo = np.minimum(xy.min(axis=0) - q, centre - side / 2) - self.border
        hi = np.maximum(xy.max(axis=0) + q, centre + side / 2) + self.border
        W = int(math.ceil((hi[0] - lo[0]) / dp))
        H = int(math.ceil((hi[1] - lo[1]) / dp))
        if W * H > 64e6:
            raise ConfigError(f"target: texture of {W}x{H} pixels; lower pixels_per_square")
        x0 = centre[0] - W * dp / 2
        y1 = centre[1] + H * dp / 2
        self.H_patch_texture = np.array([[dp, 0.0, x0 + dp / 2], [0.0, -dp, y1 - dp / 2],
                                         [0.0, 0.0, 1.0]])
        self.H_texture_patch = np.linalg.inv(self.H_patch_texture)
        tex = np.zeros((H, W))  # ink coverage
        for x, y in xy:
            c = (x - x0) / dp - 0.5  # continuous texture coordinates of the corner
            r = (y1 - y) / dp - 0.5
            n = int(math.ceil(q / dp)) + 2
            c0, r0 = max(int(c) - n, 0), max(int(r) - n, 0)
            c1, r1 = min(int(c) + n + 1, W), min(int(r) + n + 1, H)
            qp = q / dp
            left = _coverage(c - qp - c0, c - c0, c1 - c0)
            right = _coverage(c - c0, c + qp - c0, c1 - c0)
            top = _coverage(r - qp - r0, r - r0, r1 - r0)
            bottom = _coverage(r - r0, r + qp - r0, r1 - r0)
            tex[r0:r1, c0:c1] += np.outer(top, left) + np.outer(bottom, right)
        img = self.paper - (self.paper - self.ink) * np.clip(tex, 0.0, 1.0)
        # marker: whole pixels per cell, its top-left pixel edge on the grid
        side_px = cell_px * cells
        mc = int(round((centre[0] - x0) / dp - side_px / 2))
        mr = int(round((y1 - centre[1]) / dp - side_px / 2))
        marker = cv2.aruco.generateImageMarker(self.dictionary, self.marker_id, side_px,
                                               borderBits=1)
        img[mr:mr + side_px, mc:mc + side_px] = np.where(marker > 127, self.paper, self.ink)
        self.texture = np.ascontiguousarray(np.rint(img).astype(np.uint8))
        self.texture.setflags(write=False)
        self.marker_size = side
        e = -0.5  # pixel edge
        self.marker_corners = self._to_patch(np.array(
            [[mc + e, mr + e], [mc + side_px + e, mr + e], [mc + side_px + e, mr + side_px + e],
             [mc + e, mr + side_px + e]]))
        self.extent = self._to_patch(np.array([[e, e], [W + e, e], [W + e, H + e], [e, H + e]]))

    def _to_patch(self, cr: np.ndarray) -> np.ndarray:
        """Patch points ``(x, y, 0)`` of texture coordinates ``(col, row)``."""
        h = np.c_[cr, np.ones(len(cr))] @ self.H_patch_texture.T
        return np.c_[h[:, :2], np.zeros(len(cr))]

    # -- queries ------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of feature points."""
        return self.points.shape[0]

    @property
    def shape(self) -> tuple[int, int]:
        """Texture ``(height, width)`` in pixels."""
        return self.texture.shape

    def texture_coordinates(self, xy: np.ndarray) -> np.ndarray:
        """Texture ``(col, row)`` of patch points ``(x, y)`` (or ``(x, y, 0)``), shape (N, 2)."""
        xy = np.asarray(xy, float)[:, :2]
        h = np.c_[xy, np.ones(len(xy))] @ self.H_texture_patch.T
        return h[:, :2]

    def __repr__(self) -> str:
        return (f"Target(n={self.n}, square={self.square:.4g} m, marker={self.dictionary_name}"
                f"#{self.marker_id} {self.marker_size:.4g} m, texture={self.shape[1]}x"
                f"{self.shape[0]})")
