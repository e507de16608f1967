"""The renderer's compiled kernel: the supersampled pixels of a frame block.

Kept apart from :mod:`armservo.vision.render` (it imports nothing else of armservo), so
that an edit to the renderer keeps the kernel cache of every other module.
"""

from __future__ import annotations

import math

import numpy as np

from armservo._jit import kernel

__all__ = ["composite_block", "OUTSIDE", "DIST_SHIFT", "DIST_MAX"]

OUTSIDE = 1 << 15
"""Flag of a code: the cell lies wholly outside the texture (coverage 0)."""
DIST_SHIFT = 8
"""Bits 8-14 of a code: the Chebyshev distance (cells) to the nearest cell whose 2x2
texels are not all alike, capped at ``DIST_MAX``; bits 0-7: the grey."""
DIST_MAX = 127


@kernel
def composite_block(frame8: np.ndarray, block: np.ndarray, eight_bits: bool, bg: np.ndarray,
                    codes: np.ndarray, u0: int, v0: int, radius: int, Hi: np.ndarray,
                    tex: np.ndarray, k: int) -> int:
    """Composite the texture over the background ``bg`` (float32, the frame's) on a block
    of the frame: ``codes``' pixel ``(i, j)`` is the frame pixel ``(u0 + j, v0 + i)``.

    With ``eight_bits``, the pixels the target changes are written into ``frame8`` (the
    uint8 frame, holding the background rounded), rounded to nearest (ties to even) and
    clipped; otherwise every pixel of ``block`` (float32, ``codes``' shape) is written.

    ``codes`` holds the code of the cell (2x2 texels) under each pixel's centre. A pixel
    all of whose samples fall in cells within that cell's distance to a non-uniform cell
    sees one grey (or the background alone, outside the texture): ``radius`` bounds the
    cells' reach over the block, a pixel within it is checked by its own Jacobian. Any
    other pixel is supersampled: the mean of ``k x k`` bilinear samples (zero outside the
    texture) at the frame points ``u + (b + 0.5) / k - 0.5``, mapped by the tangent of
    ``Hi`` (frame pixels to texture ``(col, row)``) at the pixel's centre, composited
    premultiplied (``bg (1 - coverage) + grey``).

    Returns
    -------
    int
        The number of supersampled pixels.
    """
    nh, nw = codes.shape
    H, W = tex.shape
    step = 1.0 / k
    norm = 1.0 / (k * k)
    h00, h01, h02 = Hi[0, 0], Hi[0, 1], Hi[0, 2]
    h10, h11, h12 = Hi[1, 0], Hi[1, 1], Hi[1, 2]
    h20, h21, h22 = Hi[2, 0], Hi[2, 1], Hi[2, 2]
    first = 0.5 * step - 0.5  # offset of the first sample from the centre, frame px
    reach = 1.001 * -first  # of the farthest
    n_super = 0
    for i in range(nh):
        v = v0 + i
        for j in range(nw):
            c = codes[i, j]
            d = (c >> DIST_SHIFT) & DIST_MAX
            u = u0 + j
            if d > radius:  # uniform around, by the block's bound of the footprint
                if c < OUTSIDE:
                    if eight_bits:
                        frame8[v, u] = c & 255
                    else:
                        block[i, j] = float(c & 255)
                elif not eight_bits:
                    block[i, j] = bg[v, u]
                continue
            Z = h20 * u + h21 * v + h22
            if not Z > 0.0:  # beyond the horizon: off the texture
                if not eight_bits:
                    block[i, j] = bg[v, u]
                continue
            rz = 1.0 / Z
            xc = (h00 * u + h01 * v + h02) * rz  # the centre's texel and the Jacobian
            yc = (h10 * u + h11 * v + h12) * rz
            xu, xv = (h00 - xc * h20) * rz, (h01 - xc * h21) * rz
            yu, yv = (h10 - yc * h20) * rz, (h11 - yc * h21) * rz
            # the cells of the samples, farthest from the centre's (a tie may round
            # the code's cell down)
            rx = reach * (abs(xu) + abs(xv))
            ry = reach * (abs(yu) + abs(yv))
            fx = math.floor(xc)
            fy = math.floor(yc)
            m = max(fx - math.floor(xc - rx), math.floor(xc + rx) - fx,
                    fy - math.floor(yc - ry), math.floor(yc + ry) - fy)
            if xc - fx < 0.01 or xc - fx > 0.99 or yc - fy < 0.01 or yc - fy > 0.99:
                m += 1
            if d > m:  # uniform around, by the pixel's own footprint
                if c < OUTSIDE:
                    if eight_bits:
                        frame8[v, u] = c & 255
                    else:
                        block[i, j] = float(c & 255)
                elif not eight_bits:
                    block[i, j] = bg[v, u]
                continue
            n_super += 1
            g = 0.0
            cov = 0.0
            x0 = xc + first * (xu + xv)  # the first sample
            y0 = yc + first * (yu + yv)
            if xc - rx >= 0.0 and yc - ry >= 0.0 and xc + rx < W - 1 and yc + ry < H - 1:
                for _ in range(k):  # every sample's texels on the texture
                    x, y = x0, y0
                    for _ in range(k):
                        ix = int(x)
                        iy = int(y)
                        fx = x - ix
                        fy = y - iy
                        a00 = float(tex[iy, ix])
                        a10 = float(tex[iy + 1, ix])
                        t0 = a00 + fx * (float(tex[iy, ix + 1]) - a00)
                        t1 = a10 + fx * (float(tex[iy + 1, ix + 1]) - a10)
                        g += t0 + fy * (t1 - t0)
                        x += xu * step
                        y += yu * step
                    x0 += xv * step
                    y0 += yv * step
                if eight_bits:
                    frame8[v, u] = _round8(g * norm)
                else:
                    block[i, j] = g * norm
                continue
            for _ in range(k):
                x, y = x0, y0
                for _ in range(k):
                    if x > -1.0 and y > -1.0 and x < W and y < H:
                        ix = int(x + 1.0) - 1  # floor (x > -1)
                        iy = int(y + 1.0) - 1
                        fx = x - ix
                        fy = y - iy
                        if ix >= 0 and iy >= 0 and ix < W - 1 and iy < H - 1:
                            a00 = float(tex[iy, ix])
                            a10 = float(tex[iy + 1, ix])
                            t0 = a00 + fx * (float(tex[iy, ix + 1]) - a00)
                            t1 = a10 + fx * (float(tex[iy + 1, ix + 1]) - a10)
                            g += t0 + fy * (t1 - t0)
                            cov += 1.0
                        else:  # a texel off the texture: zero grey, zero coverage
                            g, cov = _edge_sample(tex, ix, iy, fx, fy, g, cov)
                    x += xu * step
                    y += yu * step
                x0 += xv * step
                y0 += yv * step
            if eight_bits:
                frame8[v, u] = _round8(bg[v, u] * (1.0 - cov * norm) + g * norm)
            else:
                block[i, j] = bg[v, u] * (1.0 - cov * norm) + g * norm
    return n_super


@kernel
def _round8(value: float) -> int:
    """``value`` rounded to nearest (ties to even) and clipped to 0-255."""
    r = np.rint(value)
    return 0 if r < 0.0 else (255 if r > 255.0 else int(r))


@kernel
def _edge_sample(tex, ix, iy, fx, fy, g, cov):
    """``(g, cov)`` plus the bilinear sample at ``(ix + fx, iy + fy)`` of a texel block
    partly off the texture (zero there)."""
    H, W = tex.shape
    for dy in range(2):
        yy = iy + dy
        if yy < 0 or yy >= H:
            continue
        wy = fy if dy == 1 else 1.0 - fy
        for dx in range(2):
            xx = ix + dx
            if xx < 0 or xx >= W:
                continue
            wt = wy * (fx if dx == 1 else 1.0 - fx)
            g += wt * float(tex[yy, xx])
            cov += wt
    return g, cov
