"""Pure helpers of the drawn objects: poses, point colours, frustums, patches, rate gates."""

from __future__ import annotations

import colorsys

import numpy as np
import pinocchio as pin

__all__ = [
    "Decimator",
    "as_matrix",
    "check_name",
    "fit_patch",
    "frustum_corners",
    "frustum_segments",
    "point_colors",
    "translation",
]

# Distinct colours for feature points 1..8 (more are spread over the hue circle).
_POINT_PALETTE = (0xE41A1C, 0x4DAF4A, 0x377EB8, 0xFF7F00, 0x984EA3, 0xFFD92F, 0x00CED1, 0xA65628)


def as_matrix(pose: pin.SE3 | np.ndarray | None) -> np.ndarray:
    """Return a 4x4 homogeneous matrix from an SE3, a 4x4 array or None (identity).

    Parameters
    ----------
    pose : pinocchio.SE3, (4, 4) array or None

    Returns
    -------
    (4, 4) array

    Raises
    ------
    ValueError
        If an array is not 4x4.
    """
    if pose is None:
        return np.eye(4)
    if isinstance(pose, pin.SE3):
        return np.array(pose.homogeneous, dtype=float)
    T = np.asarray(pose, dtype=float)
    if T.shape != (4, 4):
        raise ValueError(f"a pose must be a pinocchio.SE3 or a 4x4 array, got shape {T.shape}")
    return T


def translation(p: np.ndarray) -> np.ndarray:
    """Return the 4x4 matrix of a pure translation by ``p`` (3,)."""
    T = np.eye(4)
    T[:3, 3] = p
    return T


def check_name(name: str) -> str:
    """Return ``name`` if it is a valid node name (non-empty, no '/'), else raise ValueError."""
    if not name or "/" in name:
        raise ValueError(f"node name must be non-empty and contain no '/': {name!r}")
    return name


def point_colors(n: int) -> list[int]:
    """Distinct colours (0xRRGGBB) for feature points 1..n.

    Parameters
    ----------
    n : int
        Number of points.

    Returns
    -------
    list of int
        The first 8 come from a fixed palette, further ones are spread over hue.
    """
    colors = list(_POINT_PALETTE[:n])
    for i in range(len(colors), n):
        r, g, b = colorsys.hsv_to_rgb(((i - 8) * 0.618034) % 1.0, 0.85, 0.9)
        colors.append((int(r * 255) << 16) | (int(g * 255) << 8) | int(b * 255))
    return colors


def frustum_corners(A: np.ndarray, resolution: tuple[int, int], depth: float) -> np.ndarray:
    """Back-project the 4 image corners to the plane z = depth of the camera frame.

    Parameters
    ----------
    A : (3, 3) array
        Camera intrinsic matrix.
    resolution : (w, h)
        Image size in pixels.
    depth : float
        Distance of the far plane along the optical axis z (metres).

    Returns
    -------
    (4, 3) array
        Corners (0,0), (w,0), (w,h), (0,h) in the camera frame (x right, y down, z forward).
    """
    w, h = resolution
    pix = np.array([[0.0, 0.0, 1.0], [w, 0.0, 1.0], [w, h, 1.0], [0.0, h, 1.0]])
    rays = np.linalg.solve(np.asarray(A, dtype=float), pix.T).T
    return depth * rays / rays[:, 2:3]


def _segments(pairs: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Stack segment end points as the (3, 2K) float32 array meshcat wants."""
    return np.array([p for pair in pairs for p in pair], dtype=np.float32).T


def frustum_segments(corners: np.ndarray) -> np.ndarray:
    """Line segments of a frustum drawing.

    Parameters
    ----------
    corners : (4, 3) array
        Far-plane corners, as from :func:`frustum_corners`.

    Returns
    -------
    (3, 2K) float32 array
        Apex-to-corner edges, the far rectangle and a small 'up' tick on the top edge.
    """
    o = np.zeros(3)
    pairs = [(o, c) for c in corners]
    pairs += [(corners[i], corners[(i + 1) % 4]) for i in range(4)]
    # A triangle above the top edge (image row 0, i.e. -y) tells up from down.
    top_mid = 0.5 * (corners[0] + corners[1])
    half = 0.25 * (corners[1] - corners[0])
    tip = top_mid + np.array([0.0, -0.35 * np.linalg.norm(corners[1] - corners[0]) / 2, 0.0])
    pairs += [(top_mid - half, tip), (tip, top_mid + half)]
    return _segments(pairs)


def fit_patch(points: np.ndarray, margin: float) -> np.ndarray | None:
    """Rectangle in the best plane of the points, covering them plus a margin.

    Parameters
    ----------
    points : (N, 3) array
        Points of the patch.
    margin : float
        Margin around the points (same unit).

    Returns
    -------
    (4, 3) array or None
        The corners, or None for fewer than 3 points or collinear points.
    """
    if len(points) < 3:
        return None
    c = points.mean(axis=0)
    _, s, Vt = np.linalg.svd(points - c)
    if s[1] < 1e-9:  # collinear: no plane
        return None
    # In-plane axes along the first edge (points 1 -> 2), so that a square of points
    # gets a square patch (principal axes are arbitrary for a square).
    n = Vt[2]
    e = points[1] - points[0]
    e = e - (e @ n) * n
    u = e / np.linalg.norm(e) if np.linalg.norm(e) > 1e-9 else Vt[0]
    v = np.cross(n, u)
    a = (points - c) @ u
    b = (points - c) @ v
    a0, a1 = a.min() - margin, a.max() + margin
    b0, b1 = b.min() - margin, b.max() + margin
    return np.array(
        [c + a0 * u + b0 * v, c + a1 * u + b0 * v, c + a1 * u + b1 * v, c + a0 * u + b1 * v]
    )


class Decimator:
    """Pass one call per period of (simulated) time; a time going back restarts it.

    Parameters
    ----------
    rate_hz : float
        Calls let through per second.
    """

    def __init__(self, rate_hz: float) -> None:
        if rate_hz <= 0:
            raise ValueError("rate must be positive")
        self.period = 1.0 / rate_hz
        self.last: float | None = None

    def __call__(self, t: float) -> bool:
        if self.last is None or t < self.last or t - self.last >= self.period * (1 - 1e-6):
            self.last = t
            return True
        return False
