"""The renderer's homography path (:func:`~armservo.vision.render.render`, a pinhole
camera with the target in front of it): the code texture, the block of frame pixels
around the projected texture and the compiled kernel
(:mod:`armservo.vision._render_kernel`) that supersamples the pixels near an edge.
"""

from __future__ import annotations

import math
import os
from functools import lru_cache

import cv2
import numpy as np

__all__ = ["load_kernel"]

_PAD = 32  # texels of "outside" around the code texture


def _roi(u: np.ndarray, v: np.ndarray, w: int, h: int) -> tuple[int, int, int, int] | None:
    """Frame block ``(u0, v0, u1, v1)`` (inclusive) covering coordinates, clipped."""
    u0, u1 = max(int(math.floor(u.min())) - 1, 0), min(int(math.ceil(u.max())) + 1, w - 1)
    v0, v1 = max(int(math.floor(v.min())) - 1, 0), min(int(math.ceil(v.max())) + 1, h - 1)
    return None if u0 > u1 or v0 > v1 else (u0, v0, u1, v1)


def _code_texture(tex: np.ndarray) -> np.ndarray:
    """The cells of the texture, padded by ``_PAD`` texels of outside, coded on 16 bits.

    Cell ``(i, j)`` is the 2x2 block of texels ``[i, i + 1] x [j, j + 1]`` that a bilinear
    sample at ``i <= x < i + 1, j <= y < j + 1`` reads. Its code: the grey of texel
    ``(i, j)`` (bits 0-7), the Chebyshev distance in cells to the nearest cell whose texels
    are not all alike (bits 8-14, capped; outside differs from any grey) and an outside
    flag (bit 15). A frame pixel whose samples all fall within that distance of its
    centre's cell sees a single value: that grey, or the background.
    """
    K = _kernel()
    H, W = tex.shape
    v = np.full((H + 2 * _PAD, W + 2 * _PAD), 256, np.uint16)  # 256: outside
    v[_PAD:_PAD + H, _PAD:_PAD + W] = tex
    cell = np.ones((2, 2), np.uint8)
    uniform = cv2.dilate(v, cell, anchor=(0, 0), borderType=cv2.BORDER_REPLICATE) == \
        cv2.erode(v, cell, anchor=(0, 0), borderType=cv2.BORDER_REPLICATE)
    dist = cv2.distanceTransform(uniform.astype(np.uint8), cv2.DIST_C, 3)
    code = np.minimum(dist, K.DIST_MAX).astype(np.uint16) << K.DIST_SHIFT
    code |= v & 255
    code[v == 256] |= K.OUTSIDE
    code.setflags(write=False)
    return code


def _texel_scale(Hi: np.ndarray, quad: np.ndarray, shape: tuple[int, int]) -> float:
    """A bound of the texels per frame pixel (Chebyshev, either axis) near the image
    ``quad`` (4, 2) of the texture through ``Hi`` (frame -> texture).

    The Jacobian's row ``i`` is ``(Hi[i, :2] - x_i Hi[2, :2]) / w``: its 1-norm is convex
    in ``x_i`` (largest at an end of the texture, here with a margin) and ``w`` is affine
    (smallest at a corner of the quad).
    """
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = Hi.tolist()
    w = min(c0 * u + c1 * v + c2 for u, v in quad.tolist())
    out = 0.0
    for r0, r1, n in ((a0, a1, shape[1]), (b0, b1, shape[0])):
        m = 8.0 + 0.05 * n  # a margin: pixels just off the texture
        for x in (-0.5 - m, n - 0.5 + m):
            out = max(out, abs(r0 - x * c0) + abs(r1 - x * c1))
    return 1.1 * out / w


def _composite_pinhole(bg, out, camera, R, t, corners, target, face: dict, k: int, w: int,
                       h: int) -> None:
    """Composite the target over the background ``bg`` (float32) by the homography, into
    ``out``: the uint8 frame holding ``bg`` rounded, or a float32 frame.

    Only the block of pixels around the projected texture is drawn. The code texture
    (:func:`_code_texture`), warped once at frame resolution (nearest), tells the pixels
    that see a single grey (or only the background) from those near an edge of the print
    or of the texture, which alone are supersampled (the compiled kernel). A large block
    is drawn by two threads (the kernel releases the GIL), a half each.
    """
    G = camera.A @ np.column_stack([R[:, 0], R[:, 1], t]) @ target.H_patch_texture
    p = corners @ camera.A.T  # the texture's corners in the frame: the bounding box
    p = p[:, :2] / p[:, 2:]
    roi = _roi(p[:, 0], p[:, 1], w, h)
    if roi is None:
        return
    u0, v0, u1, v1 = roi
    Hi = np.linalg.inv(G)  # frame -> texture
    # the farthest cell of a pixel's samples from its centre's (+1: a rounding tie)
    radius = math.floor((k - 1) / (2 * k) * _texel_scale(Hi, p, target.shape)) + 2
    M = G.copy()  # padded texture -> the block's pixels, the cell's corner rounded to
    M[:, 2] += (0.5 - _PAD) * (G[:, 0] + G[:, 1])  # its cell: floor(x) = round(x - 1/2)
    M[0] -= u0 * M[2]
    M[1] -= v0 * M[2]
    K = _kernel()
    beyond = K.OUTSIDE | ((_PAD - 1) << K.DIST_SHIFT)  # past the padding: far outside
    codes = cv2.warpPerspective(face["code"], M, (u1 - u0 + 1, v1 - v0 + 1),
                                flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                                borderValue=beyond)
    eight = out.dtype == np.uint8
    frame8, block = (out, _NO_BLOCK) if eight else (_NO_FRAME, np.empty(codes.shape, np.float32))
    bg = bg.view()
    bg.flags.writeable = False  # one compiled signature for every background
    rest = (Hi, face["tex"], k)
    r = min(radius, K.DIST_MAX + 1)
    m = codes.shape[0] // 2
    if codes.size < _SPLIT:
        K.composite_block(frame8, block, eight, bg, codes, u0, v0, r, *rest)
    else:  # the kernel releases the GIL: the top half on a second thread
        top = _helper().submit(K.composite_block, frame8, block[:m], eight, bg, codes[:m],
                               u0, v0, r, *rest)
        K.composite_block(frame8, block[m:], eight, bg, codes[m:], u0, v0 + m, r, *rest)
        top.result()
    if not eight:
        out[v0:v1 + 1, u0:u1 + 1] = block


_NO_BLOCK = np.zeros((0, 0), np.float32)
_NO_FRAME = np.zeros((0, 0), np.uint8)
_SPLIT = 40000  # pixels of a block above which two threads draw it
_pool: list = []  # [(pid, executor)]: the helper thread, made again after a fork


def _helper():
    """A one-thread executor of this process."""
    pid = os.getpid()
    if not _pool or _pool[0][0] != pid:
        from concurrent.futures import ThreadPoolExecutor

        _pool[:] = [(pid, ThreadPoolExecutor(1, thread_name_prefix="armservo-render"))]
    return _pool[0][1]


def load_kernel() -> None:
    """Compile, or load from the disk cache, the renderer's kernel without drawing (a run
    with rendered frames calls it before its loop)."""
    from armservo._jit import preload

    K = _kernel()
    frame8, block = np.zeros((1, 1), np.uint8), np.zeros((1, 1), np.float32)
    bg, tex = np.zeros((1, 1), np.float32), np.zeros((2, 2), np.uint8)
    bg.setflags(write=False)
    tex.setflags(write=False)
    preload(K.composite_block, frame8, block, True, bg, np.zeros((1, 1), np.uint16), 0, 0,
            0, np.eye(3), tex, 4)


@lru_cache(maxsize=1)
def _kernel():
    """The compiled kernel's module (numba is imported on the first frame only)."""
    from armservo.vision import _render_kernel

    return _render_kernel
