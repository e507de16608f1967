"""Synthetic camera frames of a :class:`~armservo.vision.target.Target`.

Pixel convention: OpenCV's, pixel centres at integers (the image spans ``[-0.5, w - 0.5]``),
the same pixels :meth:`PinholeCamera.project` and :meth:`CatadioptricCamera.project`
return, so a rendered X-corner lies where the camera projects its feature point.

The frame is supersampled ``k x k`` (``supersample``): a frame pixel ``u`` is the mean of
the bilinear samples of the texture at the frame points ``u + (b + 0.5) / k - 0.5``
(``b = 0 .. k - 1``, each axis), the centres of the ``k x k`` canvas pixels of a canvas
``k`` times finer (the canvas map ``u -> k u + (k - 1) / 2``), which is what warping that
canvas and averaging it down by ``INTER_AREA`` gives. The texture is zero outside, and
its coverage (the same samples of 1 inside, 0 outside) composites it, premultiplied,
over the background: ``background (1 - coverage) + grey``.

Pinhole: the plane is imaged by the homography ``A [r1 r2 t]`` composed with the
texture's ``H_patch_texture``. Only the block of frame pixels around the projected
texture is drawn, and only where needed at ``k x k``: a code texture (per cell of 2x2
texels: its grey, whether it is outside, and its distance to the nearest cell whose
texels differ), warped once at frame resolution (``cv2.warpPerspective``, nearest), tells
each pixel whether all its samples read one grey (then it is that grey, or the
background alone outside the texture) or not (near an edge of the print or of the
texture); those alone are supersampled, by a compiled kernel
(:mod:`armservo.vision._render_kernel`) following the homography's tangent map at the
pixel's centre (off the exact samples by at most 5e-4 texel at 17 deg of tilt, 2e-3 at
34 deg, 0.02 at 69 deg; a texel is by default 1/128 of a checker square). A target partly
behind the camera is ray cast instead (per-pixel rays cut with the plane, on the whole
``k x`` canvas of its block, ``cv2.remap``).

Catadioptric: every canvas pixel is lifted onto the unit sphere (the inverse of the
unified model, :meth:`CatadioptricCamera.lift`), its ray cut with the patch plane and the
texture sampled there (``cv2.remap``); outside the mirror's rim the frame is black.

Blur, exposure gain, Gaussian noise and 8-bit rounding (to nearest, ties to even,
clipped) follow the compositing in that order; a frame with none of the first three is
rounded block by block (the background's rounding is cached). A target seen from behind
shows a plain board.
"""

from __future__ import annotations

import math
import numbers
from functools import lru_cache

import cv2
import numpy as np

from armservo.errors import ConfigError, InvalidMeasurementError, WorkLimitError
from armservo.vision.render_homography import (
    _code_texture,
    _composite_pinhole,
    _roi,
    load_kernel,
)
from armservo.vision.target import Target

__all__ = ["render", "default_background", "pose_matrix", "check_render_size",
           "load_kernel", "MAX_CANVAS_SIDE"]

_BACK = 90.0  # grey of the target's back

MAX_CANVAS_SIDE = 16384
"""Largest side of the supersampled canvas, px: a rendered frame is at most
``MAX_CANVAS_SIDE / supersample`` px a side (4096 x 4096 at the default 4x)."""


def check_render_size(resolution, supersample: int = 4) -> tuple[int, int]:
    """``(w, h)`` of a frame the renderer can draw, checked before anything is allocated.

    Raises
    ------
    WorkLimitError
        A side above ``MAX_CANVAS_SIDE // supersample`` (4096 px at 4x).
    """
    w, h = (int(v) for v in resolution)
    side = MAX_CANVAS_SIDE // max(1, int(supersample))
    if w > side or h > side:
        raise WorkLimitError(f"rendered features: the camera's {w}x{h} image exceeds the "
                             f"renderer's limit of {side}x{side} px ({supersample}x "
                             f"supersampled, a canvas of at most {MAX_CANVAS_SIDE} px a "
                             f"side); use a smaller resolution or --features exact")
    return w, h


@lru_cache(maxsize=8)
def _background(width: int, height: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = np.zeros((height, width), np.float32)
    for cell, amp in ((96, 22.0), (32, 9.0)):  # two octaves of smooth value noise
        g = rng.normal(0.0, 1.0, (height // cell + 3, width // cell + 3)).astype(np.float32)
        up = cv2.resize(g, (g.shape[1] * cell, g.shape[0] * cell), interpolation=cv2.INTER_CUBIC)
        img += amp * up[cell:cell + height, cell:cell + width]
    img += 128.0
    np.clip(img, 0.0, 255.0, out=img)
    img.setflags(write=False)
    return img


def default_background(resolution, seed: int = 7) -> np.ndarray:
    """A mid-grey background with low-frequency texture, float32 ``(h, w)``, read only.

    Deterministic for a given resolution and seed (cached).
    """
    w, h = (int(v) for v in resolution)
    return _background(w, h, int(seed))


def pose_matrix(T) -> tuple[np.ndarray, np.ndarray]:
    """``(R, t)`` of a pose: a ``pinocchio.SE3`` or a 4x4 homogeneous matrix.

    Raises
    ------
    InvalidMeasurementError
        Not a rigid pose (wrong shape, NaN, a non-orthonormal rotation).
    """
    if hasattr(T, "rotation") and hasattr(T, "translation"):
        R, t = np.asarray(T.rotation, float), np.asarray(T.translation, float).reshape(-1)
    else:
        M = np.asarray(T, float) if not isinstance(T, str) else np.zeros(0)
        if M.shape != (4, 4):
            raise InvalidMeasurementError(f"pose: expected a pinocchio.SE3 or a 4x4 matrix, "
                                          f"got {type(T).__name__}")
        R, t = M[:3, :3], M[:3, 3]
    if R.shape != (3, 3) or t.shape != (3,) or not (np.isfinite(R).all()
                                                    and np.isfinite(t).all()):
        raise InvalidMeasurementError("pose: NaN, inf or a wrong shape")
    (a, b, c), (d, e, f), (g, h, i) = R.tolist()
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    if np.abs(R.T @ R - _EYE3).max() > 1e-6 or det < 0.0:
        raise InvalidMeasurementError("pose: the rotation is not orthonormal")
    return R, t


_EYE3 = np.eye(3)


def _number(x, name: str, lo: float, hi: float = math.inf, lo_open: bool = False) -> float:
    if isinstance(x, bool) or not isinstance(x, numbers.Real):
        raise ConfigError(f"render: {name} must be a number, got {x!r}")
    v = float(x)
    if not math.isfinite(v) or v > hi or v < lo or (lo_open and v == lo):
        bound = f"({lo}, {hi}]" if lo_open else f"[{lo}, {hi}]"
        raise ConfigError(f"render: {name} must lie in {bound}, got {x!r}")
    return v


_ONE = 65280.0  # coverage 1 (and grey 255) in the uint16 layers: 255 * 256


def _layers(target: Target) -> dict:
    """The textures of the front and of the back (cached on the target).

    Each face is a dict: ``tex``, the grey (uint8); ``grey`` and ``cov``, the uint16
    layers of the ray-cast path (grey * 256, coverage * 65280; sixteen bits keep 1/256 of
    a grey level through the interpolation); ``code``, the uint16 code texture of the
    homography path, padded by ``_PAD`` texels (see :func:`_code_texture`).
    """
    cache = target._render_layers
    if cache is None:
        one = np.full(target.shape, _ONE, np.uint16)
        cache = {}
        back = np.full(target.shape, int(_BACK), np.uint8)
        back.setflags(write=False)  # read only as the front: one compiled signature
        for face, tex in (("front", target.texture), ("back", back)):
            cache[face] = {"tex": np.ascontiguousarray(tex), "code": _code_texture(tex),
                           "grey": tex.astype(np.uint16) * 256, "cov": one}
        target._render_layers = cache
    return cache


def _texture_maps(camera, R, t, target: Target, us: np.ndarray, vs: np.ndarray):
    """Texture ``(col, row)`` maps (float32, ``(len(vs), len(us))``) seen through the
    pixels ``(us[j], vs[i])``: the ray of each pixel cut with the patch plane; far
    outside the texture where the ray misses the plane."""
    Ai = camera.A_inv  # upper triangular
    mx = Ai[0, 0] * us[None, :] + (Ai[0, 1] * vs + Ai[0, 2])[:, None]
    my = np.broadcast_to((Ai[1, 1] * vs + Ai[1, 2])[:, None], mx.shape)
    if getattr(camera, "model", "pinhole") == "catadioptric":
        xi = camera.xi  # the lifting (5-6), as CatadioptricCamera.lift
        r2 = mx * mx + my * my
        lam = (xi + np.sqrt(1.0 + (1.0 - xi * xi) * r2)) / (1.0 + r2)
        dx, dy, dz = lam * mx, lam * my, lam - xi
    else:
        dx, dy, dz = mx, my, 1.0
    n = R[:, 2]
    den = n[0] * dx + n[1] * dy + n[2] * dz
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        s = (n @ t) / den  # ray parameter of the intersection
        # patch coordinates R^T (s d - t), then the texture's (diagonal) map
        x = s * (R[0, 0] * dx + R[1, 0] * dy + R[2, 0] * dz) - R[:, 0] @ t
        y = s * (R[0, 1] * dx + R[1, 1] * dy + R[2, 1] * dz) - R[:, 1] @ t
        Ht = target.H_texture_patch
        col = Ht[0, 0] * x + Ht[0, 1] * y + Ht[0, 2]
        row = Ht[1, 0] * x + Ht[1, 1] * y + Ht[1, 2]
    big = 2.0 * max(target.shape) + 16.0
    miss = ~(s > 0.0) | ~(np.abs(col) < big) | ~(np.abs(row) < big)
    col[miss] = -big
    row[miss] = -big
    return col.astype(np.float32), row.astype(np.float32)


def _frame_coords(start: int, count: int, k: int) -> np.ndarray:
    """Frame coordinates of the canvas pixels of ``count`` frame pixels from ``start``."""
    return start + (np.arange(count * k) + 0.5) / k - 0.5


def _warp_rays(camera, R, t, target, face: dict, k: int, w: int, h: int):
    """Premultiplied grey and coverage canvases (uint16) of a block and the block, by
    ray casting."""
    H, W = target.shape
    us, vs = np.arange(w, dtype=float), np.arange(h, dtype=float)
    col, row = _texture_maps(camera, R, t, target, us, vs)
    hit = (col > -2.0) & (col < W + 1.0) & (row > -2.0) & (row < H + 1.0)
    if not hit.any():
        return None
    iv, iu = np.nonzero(hit)
    u0, v0, u1, v1 = _roi(iu.astype(float), iv.astype(float), w, h)
    col, row = _texture_maps(camera, R, t, target, _frame_coords(u0, u1 - u0 + 1, k),
                             _frame_coords(v0, v1 - v0 + 1, k))
    grey, cov = (cv2.remap(face[n], col, row, cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_CONSTANT, borderValue=0)
                 for n in ("grey", "cov"))  # two 1-channel remaps: far cheaper than one 2
    return grey, cov, (u0, v0, u1, v1)


def _composite_rays(img, camera, R, t, target, face: dict, k: int, w: int, h: int
                    ) -> tuple[int, int, int, int] | None:
    """Composite the target over ``img`` by ray casting; the frame block it covers."""
    block = _warp_rays(camera, R, t, target, face, k, w, h)
    if block is None:
        return None
    grey, cov, (u0, v0, u1, v1) = block
    if k > 1:
        size = (u1 - u0 + 1, v1 - v0 + 1)
        grey = cv2.resize(grey, size, interpolation=cv2.INTER_AREA)
        cov = cv2.resize(cov, size, interpolation=cv2.INTER_AREA)
    roi = img[v0:v1 + 1, u0:u1 + 1]
    roi *= 1.0 - cov.astype(np.float32) / _ONE
    roi += grey.astype(np.float32) / 256.0
    return u0, v0, u1, v1


def render(camera, T_camera_patch, target: Target, *, supersample: int = 4,
           background=None, noise_sigma: float = 0.0, blur_sigma: float = 0.0,
           exposure: float = 1.0, rng=None) -> np.ndarray:
    """A grey camera frame of the target at a pose.

    Parameters
    ----------
    camera : PinholeCamera or CatadioptricCamera
    T_camera_patch : pinocchio.SE3 or array_like (4, 4)
        Pose of the patch in the camera frame, ``m_bar = R O + t``.
    target : Target
    supersample : int
        Canvas pixels per frame pixel along each axis (1-16).
    background : None, float or array_like (h, w)
        ``None``: :func:`default_background`; a number: a uniform grey; an image.
    noise_sigma : float
        Standard deviation of the additive Gaussian noise, grey levels.
    blur_sigma : float
        Standard deviation of a Gaussian blur, frame pixels (0: none).
    exposure : float
        Gain applied to the image (after the blur, before the noise).
    rng : numpy.random.Generator or int, optional
        Source of the noise (a seed, or fresh entropy when ``None``).

    Returns
    -------
    numpy.ndarray, shape (h, w), uint8

    Raises
    ------
    ConfigError
        A bad rendering parameter (supersample, sigmas, exposure, background, rng) or a
        target that is not a :class:`Target`.
    WorkLimitError
        A frame too large to render (:func:`check_render_size`).
    InvalidMeasurementError
        A malformed pose.
    """
    if not isinstance(target, Target):
        raise ConfigError(f"render: target must be a Target, got {type(target).__name__}")
    if isinstance(supersample, bool) or not isinstance(supersample, int | np.integer) \
            or not 1 <= supersample <= 16:
        raise ConfigError(f"render: supersample must be an integer in [1, 16], got "
                          f"{supersample!r}")
    k = int(supersample)
    noise_sigma = _number(noise_sigma, "noise_sigma", 0.0, 255.0)
    blur_sigma = _number(blur_sigma, "blur_sigma", 0.0, 100.0)
    exposure = _number(exposure, "exposure", 0.0, 100.0, lo_open=True)
    if rng is not None and not isinstance(rng, np.random.Generator | int | np.integer):
        raise ConfigError(f"render: rng must be a numpy Generator or a seed, got {rng!r}")
    R, t = pose_matrix(T_camera_patch)
    w, h = check_render_size(camera.resolution, k)
    lens = getattr(camera, "lens", None)
    if lens is not None:  # the pinhole view, then the lens (a remap), then the sensor
        if background is not None and not isinstance(background, numbers.Real):
            raise ConfigError("render: a camera with a lens takes the default or a uniform"
                              " background, not an image")
        ideal = _ideal_camera(camera)
        img = render(ideal, T_camera_patch, target, supersample=k, background=background)
        img = cv2.remap(img.astype(np.float32), ideal.map_u, ideal.map_v, cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REPLICATE)
        return _sensor_effects(img, blur_sigma, exposure, noise_sigma, rng)
    bg = _background_image(background, w, h)

    front = float(-(R[:, 2] @ t)) > 0.0  # the camera on the patch's +z side
    face = _layers(target)["front" if front else "back"]
    catadioptric = getattr(camera, "model", "pinhole") == "catadioptric"
    corners = target.extent @ R.T + t  # the texture's corners, camera frame
    if not catadioptric and (corners[:, 2] > 1e-9).all():
        if blur_sigma == 0.0 and exposure == 1.0 and noise_sigma == 0.0:  # 8 bits now
            out = _default_u8(w, h).copy() if background is None else _to_u8(bg)
            _composite_pinhole(bg, out, camera, R, t, corners, target, face, k, w, h)
            return out
        img = bg.copy()
        _composite_pinhole(bg, img, camera, R, t, corners, target, face, k, w, h)
    else:  # partly behind the camera, or catadioptric: ray cast
        img = bg.copy()
        _composite_rays(img, camera, R, t, target, face, k, w, h)
    if catadioptric:  # black beyond the mirror's rim
        Ai = camera.A_inv
        vs = np.arange(h, dtype=float)[:, None]
        mx = Ai[0, 0] * np.arange(w, dtype=float)[None, :] + Ai[0, 1] * vs + Ai[0, 2]
        my = Ai[1, 1] * vs + Ai[1, 2]
        img[np.hypot(mx, my) > camera.rim_radius] = 0.0
    return _sensor_effects(img, blur_sigma, exposure, noise_sigma, rng)


def _sensor_effects(img: np.ndarray, blur_sigma: float, exposure: float, noise_sigma: float,
                    rng) -> np.ndarray:
    """Blur, exposure gain, noise and 8-bit rounding, in that order."""
    if blur_sigma > 0.0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma, borderType=cv2.BORDER_REFLECT)
    if exposure != 1.0:
        img *= exposure
    if noise_sigma > 0.0:
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        img += gen.normal(0.0, noise_sigma, img.shape).astype(np.float32)
    return _to_u8(img)


class _IdealView:
    """The pinhole camera a lens's frame is remapped from (:meth:`Lens.ideal_view`)."""

    model = "pinhole"
    lens = None

    def __init__(self, camera):
        self.A, self.resolution, self.map_u, self.map_v = camera.lens.ideal_view(
            camera.A, camera.resolution)
        self.A_inv = np.linalg.inv(self.A)


@lru_cache(maxsize=8)
def _ideal_view(coefficients: tuple, A_bytes: bytes, w: int, h: int) -> _IdealView:
    from armservo.geometry.camera.lens import Lens
    from armservo.geometry.camera.pinhole import PinholeCamera

    A = np.frombuffer(A_bytes).reshape(3, 3)
    return _IdealView(PinholeCamera(A, (w, h), lens=Lens(coefficients)))


def _ideal_camera(camera) -> _IdealView:
    return _ideal_view(camera.lens.coefficients, np.asarray(camera.A, float).tobytes(),
                       *camera.resolution)


def _to_u8(img: np.ndarray) -> np.ndarray:
    """``clip(rint(img), 0, 255)`` as uint8 (to nearest, ties to even), in one pass."""
    return cv2.add(img, 0.0, dtype=cv2.CV_8U)


@lru_cache(maxsize=8)
def _default_u8(width: int, height: int) -> np.ndarray:
    """The default background in 8 bits (read only)."""
    out = _to_u8(default_background((width, height)))
    out.setflags(write=False)
    return out


def _background_image(background, w: int, h: int) -> np.ndarray:
    """The background in float32: the cached default (read only) or a new array."""
    if background is None:
        return default_background((w, h))
    if isinstance(background, numbers.Real):
        g = _number(background, "background", 0.0, 255.0)
        return np.full((h, w), g, np.float32)
    try:
        b = np.asarray(background)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"render: bad background: {exc}") from exc
    if b.shape != (h, w) or b.dtype.kind not in "fiu":
        raise ConfigError(f"render: background must be a ({h}, {w}) grey image, got shape "
                          f"{b.shape} of dtype {b.dtype}")
    b = b.astype(np.float32)
    if not np.all(np.isfinite(b)):
        raise ConfigError("render: background has NaN or inf")
    return b
