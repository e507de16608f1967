"""Benchmark of the synthetic camera renderer against a bare ``cv2.warpPerspective``.

In one process, after a warm-up, sample by sample interleaved (so that a slow moment of
the machine hits both alike), at 640x480 and at 320x240:

- ``render(...)`` of the arm scenarios' target (the square patch of half side
  ``0.35 * 0.45 * tan(27 deg)``, ~0.08 m) as the arm-tracking camera sees it: 0.45-0.55 m
  ahead, tilted up to ~17 deg, turning about its normal, on the default background, 4x
  supersampled, noise-free (the poses cycle through a short sequence);
- a bare ``cv2.warpPerspective`` of a single-channel uint8 image of the same size
  (bilinear), the floor of any frame drawn by a warp.

Medians and 99th percentiles in microseconds, and ``render_over_warp`` (the ratio of the
medians; target <= 4 at 640x480).

    python scripts/bench_render.py [--samples 200] [--json]

Another script can import it by path (``importlib``) and call :func:`measure`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import cv2
import numpy as np
import pinocchio as pin

from armservo.geometry.camera import PinholeCamera
from armservo.vision.render import render
from armservo.vision.target import Target

HALF_SIDE = 0.35 * 0.45 * math.tan(math.radians(27.0))  # the arm scenarios' patch
SIZES = {"640x480": (640, 480), "320x240": (320, 240)}


def _stats(samples) -> tuple[float, float]:
    a = np.asarray(samples, dtype=float) * 1e6
    return float(np.median(a)), float(np.percentile(a, 99))


def camera(width: int, height: int) -> PinholeCamera:
    """The arm scenarios' camera (fx = 615 px at 640x480), scaled to ``width``."""
    f = 615.0 * width / 640.0
    return PinholeCamera(np.array([[f, 0.0, width / 2], [0.0, f, height / 2],
                                   [0.0, 0.0, 1.0]]), (width, height))


def poses(n: int = 16) -> list[pin.SE3]:
    """A short tracking sequence: the patch facing the camera 0.45-0.55 m ahead, tilted
    and turning."""
    out = []
    for i in range(n):
        a = i / n
        axis = np.array([math.cos(0.4 + a), math.sin(0.4 + a), 0.0])
        R = pin.exp3(axis * 0.3 * math.sin(2 * math.pi * a)) @ pin.utils.rotate("x", math.pi) \
            @ pin.utils.rotate("z", 2.0 * a)
        out.append(pin.SE3(R, np.array([0.03 * math.sin(3 * a), 0.02 * a, 0.45 + 0.1 * a])))
    return out


def measure(samples: int = 200) -> dict:
    """Median and p99 times (us) of ``render`` and of a bare warp of the same size, and
    their ratio, at 640x480 and 320x240.

    Parameters
    ----------
    samples : int
        Timed frames of each size (after a warm-up of 20).

    Returns
    -------
    dict
        ``{"samples", "render_over_warp" (at 640x480), "640x480": {...}, "320x240": {...}}``,
        each size with ``render_median_us``, ``render_p99_us``, ``warp_median_us``,
        ``warp_p99_us`` and ``render_over_warp``.
    """
    target = Target.square_patch(HALF_SIDE)
    seq = poses()
    rng = np.random.default_rng(0)
    clock = time.perf_counter
    out: dict = {"samples": int(samples)}
    for name, (w, h) in SIZES.items():
        cam = camera(w, h)
        src = rng.integers(0, 256, (h, w), dtype=np.uint8)
        H = np.array([[1.01, 0.02, -3.0], [-0.01, 0.99, 2.0], [1e-5, -2e-5, 1.0]])
        t_render, t_warp = [], []
        for i in range(samples + 20):
            T = seq[i % len(seq)]
            t0 = clock()
            cv2.warpPerspective(src, H, (w, h), flags=cv2.INTER_LINEAR)
            t1 = clock()
            render(cam, T, target)
            t2 = clock()
            if i >= 20:
                t_warp.append(t1 - t0)
                t_render.append(t2 - t1)
        rm, rp = _stats(t_render)
        wm, wp = _stats(t_warp)
        out[name] = {"render_median_us": rm, "render_p99_us": rp, "warp_median_us": wm,
                     "warp_p99_us": wp, "render_over_warp": rm / wm}
    out["render_over_warp"] = out["640x480"]["render_over_warp"]
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print a table (or ``--json``)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    result = measure(args.samples)
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    print(f"{result['samples']} samples, median / p99 us")
    for name in SIZES:
        r = result[name]
        print(f"  {name}: render {r['render_median_us']:9.1f} {r['render_p99_us']:9.1f}   "
              f"warp {r['warp_median_us']:7.1f} {r['warp_p99_us']:7.1f}   "
              f"render/warp {r['render_over_warp']:.2f}")
    print(f"render_over_warp (640x480): {result['render_over_warp']:.2f} (target <= 4)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
