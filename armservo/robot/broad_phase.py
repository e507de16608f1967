"""The collision broad phase: a lower bound of every pair's distance, from a capsule
around each robot geometry against the other's capsule (segment to segment) or the exact
signed distance field of an obstacle primitive along the capsule's axis (see
:mod:`armservo.robot.collision`).
"""

from __future__ import annotations

import math

import numpy as np

from armservo._jit import kernel
from armservo.robot.obstacles import Obstacle

__all__ = ["bounding_capsule", "lower_bounds", "obstacle_row"]

# obstacle codes of the broad phase
_SPHERE, _BOX, _CYLINDER, _PLANE = 0, 1, 2, 3
_CODES = {"sphere": _SPHERE, "box": _BOX, "cylinder": _CYLINDER, "plane": _PLANE}


@kernel(inline="always")
def _obstacle_sdf(O: np.ndarray, k: int, cx: float, cy: float, cz: float) -> float:
    """Signed distance of the point ``c`` (world) to the obstacle row ``O[k]``: code, three
    dimensions, R (row-major), p."""
    dx, dy, dz = cx - O[k, 13], cy - O[k, 14], cz - O[k, 15]
    x = O[k, 4] * dx + O[k, 7] * dy + O[k, 10] * dz  # local = R^T (c - p)
    y = O[k, 5] * dx + O[k, 8] * dy + O[k, 11] * dz
    z = O[k, 6] * dx + O[k, 9] * dy + O[k, 12] * dz
    code = int(O[k, 0])
    if code == 0:  # sphere
        return math.sqrt(x * x + y * y + z * z) - O[k, 1]
    if code == 1:  # box of half sides O[k, 1:4]
        qx, qy, qz = abs(x) - O[k, 1], abs(y) - O[k, 2], abs(z) - O[k, 3]
        out = math.sqrt(max(qx, 0.0) ** 2 + max(qy, 0.0) ** 2 + max(qz, 0.0) ** 2)
        return out + min(max(qx, qy, qz), 0.0)
    if code == 2:  # cylinder: radius O[k, 1], half length O[k, 2]
        qr, qz = math.sqrt(x * x + y * y) - O[k, 1], abs(z) - O[k, 2]
        return math.sqrt(max(qr, 0.0) ** 2 + max(qz, 0.0) ** 2) + min(max(qr, qz), 0.0)
    return z  # half-space z <= 0


@kernel(inline="always")
def _point_segment(cx: float, cy: float, cz: float, S: np.ndarray, i: int) -> float:
    """Distance of the point ``c`` to the segment ``S[i]``."""
    ux, uy, uz = S[i, 1, 0] - S[i, 0, 0], S[i, 1, 1] - S[i, 0, 1], S[i, 1, 2] - S[i, 0, 2]
    wx, wy, wz = cx - S[i, 0, 0], cy - S[i, 0, 1], cz - S[i, 0, 2]
    uu = ux * ux + uy * uy + uz * uz
    t = 0.0 if uu <= 0.0 else min(max((wx * ux + wy * uy + wz * uz) / uu, 0.0), 1.0)
    dx, dy, dz = wx - t * ux, wy - t * uy, wz - t * uz
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@kernel(inline="always")
def _segment_segment(S: np.ndarray, i: int, j: int) -> float:
    """Distance between the segments ``S[i]`` and ``S[j]`` (each two points; C. Ericson,
    Real-Time Collision Detection, 2005, 5.1.9)."""
    d1x, d1y, d1z = S[i, 1, 0] - S[i, 0, 0], S[i, 1, 1] - S[i, 0, 1], S[i, 1, 2] - S[i, 0, 2]
    d2x, d2y, d2z = S[j, 1, 0] - S[j, 0, 0], S[j, 1, 1] - S[j, 0, 1], S[j, 1, 2] - S[j, 0, 2]
    rx, ry, rz = S[i, 0, 0] - S[j, 0, 0], S[i, 0, 1] - S[j, 0, 1], S[i, 0, 2] - S[j, 0, 2]
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    eps = 1e-18
    if a <= eps and e <= eps:
        s = t = 0.0
    elif a <= eps:
        s, t = 0.0, min(max(f / e, 0.0), 1.0)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= eps:
            s, t = min(max(-c / a, 0.0), 1.0), 0.0
        else:
            bb = d1x * d2x + d1y * d2y + d1z * d2z
            den = a * e - bb * bb
            s = min(max((bb * f - c * e) / den, 0.0), 1.0) if den > eps else 0.0
            t = (bb * s + f) / e
            if t < 0.0:
                s, t = min(max(-c / a, 0.0), 1.0), 0.0
            elif t > 1.0:
                s, t = min(max((bb - c) / a, 0.0), 1.0), 1.0
    dx, dy, dz = rx + d1x * s - d2x * t, ry + d1y * s - d2y * t, rz + d1z * s - d2z * t
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@kernel(inline="always")
def _segment_sdf(O: np.ndarray, k: int, S: np.ndarray, i: int, cutoff: float) -> float:
    """A lower bound of obstacle ``O[k]``'s signed distance over the segment ``S[i]``:
    exact for a half-space and a sphere; for a box or a cylinder a golden-section search
    of the convex, 1-Lipschitz signed distance along it, less the length still
    bracketing its minimum (< 0.5 mm), or only the ends' value less half the length where
    that is above ``cutoff``."""
    ax, ay, az = S[i, 0, 0], S[i, 0, 1], S[i, 0, 2]
    code = int(O[k, 0])
    ux, uy, uz = S[i, 1, 0] - ax, S[i, 1, 1] - ay, S[i, 1, 2] - az
    fa = _obstacle_sdf(O, k, ax, ay, az)
    fb = _obstacle_sdf(O, k, ax + ux, ay + uy, az + uz)
    if code == 3:  # half-space: the lower end
        return min(fa, fb)
    if code == 0:
        return _point_segment(O[k, 13], O[k, 14], O[k, 15], S, i) - O[k, 1]
    L = math.sqrt(ux * ux + uy * uy + uz * uz)
    best = min(fa, fb)
    if L <= 0.0 or best - 0.5 * L > cutoff:  # far enough (every point is within L / 2
        return best - 0.5 * L  # of an end)
    g = 0.6180339887498949
    lo, hi = 0.0, 1.0
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1 = _obstacle_sdf(O, k, ax + x1 * ux, ay + x1 * uy, az + x1 * uz)
    f2 = _obstacle_sdf(O, k, ax + x2 * ux, ay + x2 * uy, az + x2 * uz)
    while (hi - lo) * L > 5e-4:
        if f1 <= f2:  # the minimum of a convex function is in [lo, x2]
            hi, x2, f2 = x2, x1, f1
            x1 = hi - g * (hi - lo)
            f1 = _obstacle_sdf(O, k, ax + x1 * ux, ay + x1 * uy, az + x1 * uz)
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + g * (hi - lo)
            f2 = _obstacle_sdf(O, k, ax + x2 * ux, ay + x2 * uy, az + x2 * uz)
    # the minimizer lies in [lo, hi], within (hi - lo) L of x1 and x2
    return min(best, f1, f2) - (hi - lo) * L


@kernel
def lower_bounds(Hj: np.ndarray, slot: np.ndarray, seg: np.ndarray, rad: np.ndarray,
                 pa: np.ndarray, pb: np.ndarray, ob: np.ndarray, O: np.ndarray,
                 S: np.ndarray, cutoff: float, out: np.ndarray, order: np.ndarray) -> None:
    """Lower bounds of the pair distances into ``out``, and their ascending order.

    ``Hj`` (s, 4, 4): the placements of the joints carrying geometry; geometry ``g`` sits
    on ``Hj[slot[g]]`` inside the capsule of axis ``seg[g]`` (two points in the joint
    frame) and radius ``rad[g]``; ``S`` receives the axes in the world frame. Pair ``k``:
    geometry ``pa[k]`` against geometry ``pb[k]`` (``ob[k] < 0``: capsule against
    capsule) or obstacle row ``O[ob[k]]`` (capsule against the primitive's signed
    distance; tight below about ``cutoff``). Only a positive value bounds a distance (it
    certifies the capsules apart; a penetration can be deeper than the capsule's axis
    shows): the others are -inf.
    """
    for g in range(slot.shape[0]):
        h = slot[g]
        for e in range(2):
            for r in range(3):
                S[g, e, r] = Hj[h, r, 0] * seg[g, e, 0] + Hj[h, r, 1] * seg[g, e, 1] \
                    + Hj[h, r, 2] * seg[g, e, 2] + Hj[h, r, 3]
    for k in range(pa.shape[0]):
        a = pa[k]
        if ob[k] < 0:
            b = pb[k]
            out[k] = _segment_segment(S, a, b) - rad[a] - rad[b]
        else:
            out[k] = _segment_sdf(O, ob[k], S, a, cutoff + rad[a]) - rad[a]
        if out[k] < 0.0:  # not a bound on a penetration's depth
            out[k] = -math.inf
    order[:] = np.argsort(out)


def bounding_capsule(points: np.ndarray) -> tuple[np.ndarray, float]:
    """A capsule containing ``points`` (so their convex hull): its axis along their
    principal direction, radius the largest distance to that line, the ends pulled in as
    far as the radius allows.

    Parameters
    ----------
    points : numpy.ndarray
        (n, 3).

    Returns
    -------
    axis : numpy.ndarray
        (2, 3), the segment's ends.
    radius : float
    """
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    c = P.mean(axis=0)
    X = P - c
    u = np.linalg.svd(X, full_matrices=False)[2][0] if len(P) > 1 else np.array([0, 0, 1.0])
    t = X @ u
    rho = np.linalg.norm(X - np.outer(t, u), axis=1)
    r = float(rho.max())
    h = np.sqrt(np.maximum(r * r - rho * rho, 0.0))
    ta, tb = float(np.min(t + h)), float(np.max(t - h))
    if ta > tb:  # a sphere covers them better
        ta = tb = 0.5 * (ta + tb)
        r = float(np.linalg.norm(X - ta * u, axis=1).max())
    r *= 1.0 + 1e-9
    return np.array([c + ta * u, c + tb * u]), r + 1e-12


def obstacle_row(o: Obstacle) -> np.ndarray:
    """The row of ``O`` of an obstacle: its code, three dimensions (half sides; radius
    and half length; radius), R (row-major) and p."""
    row = np.zeros(16)
    row[0] = _CODES[o.shape]
    if o.shape == "box":
        row[1:4] = 0.5 * np.array(o.dims)
    elif o.shape == "cylinder":
        row[1], row[2] = o.dims[0], 0.5 * o.dims[1]
    elif o.shape == "sphere":
        row[1] = o.dims[0]
    row[4:13] = o.pose.rotation.reshape(-1)
    row[13:16] = o.pose.translation
    return row
