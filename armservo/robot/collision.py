"""Signed distances between a robot, itself and the obstacles of a scene, and the
velocity damper that keeps them apart.

Geometry
--------
The robot's collision geometry comes from ``robot.collision_model`` (the reduced model's,
from the URDF's collision meshes). Every mesh is replaced by its convex hull (Qhull,
through Coal's ``buildConvexHull``) and primitives (the Panda's finger boxes) are kept:

- between convex shapes Coal's GJK/EPA gives a *signed* distance, negative when the two
  penetrate, with witness points and a normal; between meshes (BVH) it gives 0 for any
  penetration, which a velocity damper cannot push out of;
- a hull against a box, a half-space or another hull costs about 0.4 us in C++ (GJK on a
  few hundred points); a triangle mesh costs several times that;
- the hull contains the mesh, so a distance kept on hulls is kept on the meshes. The
  Panda's collision meshes are already convex (hull = mesh); the UR5's are not (its
  hulls have 72-220 of the meshes' 233-598 vertices) and stand off the mesh by up to
  6-17 mm on the base, shoulder and wrists and 37 mm on the upper arm and forearm (the
  waist of the tube between its joint housings): there the distance kept is larger than
  ``d_min`` by that much.

Obstacles (:class:`~armservo.robot.obstacles.Obstacle`) become Coal primitives fixed to
the universe joint: ``Box``, ``Cylinder``, ``Sphere``, and a ``Halfspace`` for a plane
(everything below it).

Pairs
-----
Every robot geometry against every obstacle, and (``settings.self_collision``) every two
robot geometries of non-adjacent bodies (adjacent: the same joint, or a joint and its
parent), minus:

- the link pairs the robot's SRDF disables (``<disable_collisions>``; example-robot-data
  ships them, :func:`find_srdf`; none is fine);
- self pairs closer than ``d_influence`` at ``q_home`` (links that touch or nearly touch
  by design: a velocity damper on them would hold the arm where it starts);
- obstacle pairs of a geometry fixed to the base (the universe joint: no joint changes
  their distance, so a damper row would be all zeros, and infeasible below ``d_min``);
  those closer than ``d_influence`` at home are touching by design (the table under the
  base) and listed with the self pairs above.

Obstacle pairs of moving links are all kept, whatever their distance at home: home is not
where a run starts (``arm-obstacle`` stands its pole where the elbow passes, within
``d_min`` of the forearm at home). A run that starts within ``d_min`` of an obstacle
moves out at up to ``RECOVERY_SPEED``, or, where the bounds do not allow that, is kept
from coming closer (the relaxed rows of :mod:`armservo.robot.constrained`). A link whose
distance to an obstacle no joint can change and that sits within ``d_min`` of it (the
UR5's shoulder is 2.4 cm above a table at z = 0: with ``d_min`` > 2.4 cm) gives a zero
row that is relaxed on every tick (harmless: the row is zero; counted in
``relaxed_ticks``).

``excluded`` lists every pair left out with its reason; ``excluded_at_home`` the ones left
out for their distance at home.

Distances each tick
-------------------
A broad phase (one numba kernel) bounds every pair's distance from below: a capsule
around each robot geometry (along the principal axis of its hull's vertices, placed by
its joint) against the other's capsule (segment to segment) or the exact signed distance
field of the obstacle primitive along the capsule's axis (convex, so a golden-section
search brackets its minimum). A positive bound certifies the pair apart by at least that
much; pairs whose capsules touch get no bound. Exact distances (Coal, through
``pinocchio.computeDistance``) are computed in increasing order of the bound until the
next one exceeds both ``d_influence`` and the smallest distance found: every pair closer
than ``d_influence`` is found, and the minimum is exact. On the Panda with a table and a
box near the hand that is 9 exact distances instead of 60-80.

The damper
----------
For a pair at signed distance ``d`` with witness points ``p1`` (robot), ``p2`` (obstacle
or other link) and Coal's unit normal ``n`` from ``p1`` to ``p2`` (``p2 - p1 = d n``,
also when penetrating), ``d_dot = n^T (v2 - v1)``. Faverjon and Tournassoud's velocity
damper (B. Faverjon and P. Tournassoud, "A local based approach for path planning of
manipulators with a high number of degrees of freedom", IEEE ICRA 1987, pp. 1152-1159),
in its discrete form::

    d_dot >= -xi (d - d_min) / dt        for every pair with d < d_influence

keeps ``d - d_min`` from shrinking by more than the fraction ``xi`` (``settings.gain``)
per step, to first order, so ``d`` never crosses ``d_min`` but by linearization error.
With ``v = J_p qd`` (the witness point's linear velocity in world axes: the
LOCAL_WORLD_ALIGNED Jacobian of the point, formed from ``data.J`` as
``J_v + J_w x p``) it is the row ``n^T (J_p1 - J_p2) qd <= xi (d - d_min) / dt`` of
``A qd <= b``; each is checked against finite differences of the distance in
tests/test_collision.py.

Below ``d_min`` (linearization error, or a run that starts there) the row asks to move
away at ``xi (d_min - d) / dt``, at most ``RECOVERY_SPEED`` (5 cm/s): a linearization
error of 1e-6 m is undone at once (5e-4 m/s), a start 1 cm inside is left within about
0.2 s instead of in one violent tick.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from armservo._jit import entry_point, kernel
from armservo.errors import ConfigError
from armservo.robot.model import Robot
from armservo.robot.obstacles import CollisionSettings, Obstacle, Scene

__all__ = ["CollisionModel", "find_srdf", "srdf_disabled_pairs"]

# obstacle codes of the broad phase
_SPHERE, _BOX, _CYLINDER, _PLANE = 0, 1, 2, 3
_CODES = {"sphere": _SPHERE, "box": _BOX, "cylinder": _CYLINDER, "plane": _PLANE}
# witness rows: d, p1 (3), p2 (3), n (3), joint of p1, joint of p2
_W = 12
# Coal's GJK tolerance (its default, 1e-6, leaves distances ~1e-6 off) and EPA's (the
# penetration depth): at 1e-9 EPA fails now and then against a cylinder (-DBL_MAX)
GJK_TOLERANCE = 1e-9
EPA_TOLERANCE = 1e-6
# a distance beyond this is Coal failing (EPA returns -DBL_MAX): computed again, looser
DISTANCE_SANE = 1e6
# m/s: the fastest a damper row asks a pair below d_min to move apart
RECOVERY_SPEED = 0.05
# the broad phase's bounds are tight up to this beyond the threshold, m
BOUND_MARGIN = 0.25


# --- SRDF ------------------------------------------------------------------------------
def find_srdf(robot: Robot) -> Path | None:
    """The SRDF of a robot, if one is shipped.

    example-robot-data robots: the loader's ``srdf_filename`` in its description folder
    (``panda_description/srdf/panda.srdf``, ``ur_description/srdf/ur5.srdf``). URDF
    robots: ``<urdf stem>.srdf`` next to the URDF or in ``../srdf/``.

    Parameters
    ----------
    robot : Robot

    Returns
    -------
    pathlib.Path or None
        None when there is none.
    """
    cfg = robot.config
    cands: list[Path] = []
    if cfg.source == "example-robot-data":
        try:
            import example_robot_data

            from armservo.robot.config import example_robot_data_share

            loader = example_robot_data.ROBOTS.get(cfg.erd_name)
            name = getattr(loader, "srdf_filename", "") if loader is not None else ""
            if name:
                cands.append(example_robot_data_share() / "example-robot-data" / "robots"
                             / loader.path / loader.srdf_subpath / name)
        except (ImportError, ConfigError, AttributeError, TypeError):
            pass
    elif cfg.urdf is not None:
        urdf = Path(cfg.urdf)
        cands += [urdf.with_suffix(".srdf"), urdf.parent.parent / "srdf" / f"{urdf.stem}.srdf"]
    return next((p for p in cands if p.is_file()), None)


def srdf_disabled_pairs(path: str | Path) -> set[frozenset[str]]:
    """The link pairs an SRDF's ``<disable_collisions link1 link2>`` disables.

    Parameters
    ----------
    path : str or pathlib.Path

    Returns
    -------
    set of frozenset of str

    Raises
    ------
    ConfigError
        The file cannot be read or is not XML.
    """
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as err:
        raise ConfigError(f"cannot read the SRDF {path}: {err}") from err
    return {frozenset((e.get("link1", ""), e.get("link2", "")))
            for e in root.iter("disable_collisions")}


# --- kernels ---------------------------------------------------------------------------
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


@kernel
def damper_rows(W: np.ndarray, m: int, J: np.ndarray, mask: np.ndarray, k: float,
                d_min: float, v_rec: float, A: np.ndarray, b: np.ndarray) -> None:
    """The velocity damper's rows ``A qd <= b`` of the first ``m`` witness rows ``W``.

    ``J`` (6, nv): ``data.J``, every joint's column in the world frame (``WORLD``: the
    velocity of the point at the world origin, then the angular velocity); ``mask[j]`` is
    1 on the columns that move joint ``j``. A point ``p`` of joint ``j``'s body moves at
    ``v = mask_j (Jv + Jw x p)``, so ``n . v = mask_j (n^T Jv + (p x n)^T Jw)``. Row:
    ``n^T (J_p1 - J_p2)``, bound ``max(k (d - d_min), -v_rec)`` with ``k = xi / dt``.
    """
    nv = J.shape[1]
    for i in range(m):
        w = W[i]
        nx, ny, nz = w[7], w[8], w[9]
        ja, jb = int(w[10]), int(w[11])
        # p x n of both witness points
        ax, ay, az = w[2] * nz - w[3] * ny, w[3] * nx - w[1] * nz, w[1] * ny - w[2] * nx
        bx, by, bz = w[5] * nz - w[6] * ny, w[6] * nx - w[4] * nz, w[4] * ny - w[5] * nx
        for c in range(nv):
            nJv = nx * J[0, c] + ny * J[1, c] + nz * J[2, c]
            va = mask[ja, c] * (nJv + ax * J[3, c] + ay * J[4, c] + az * J[5, c])
            vb = mask[jb, c] * (nJv + bx * J[3, c] + by * J[4, c] + bz * J[5, c])
            A[i, c] = va - vb
        b[i] = max(k * (w[0] - d_min), -v_rec)


# --- the model -------------------------------------------------------------------------
def _obstacle_shape(o: Obstacle) -> coal.CollisionGeometry:
    if o.shape == "box":
        return coal.Box(*o.dims)
    if o.shape == "cylinder":
        return coal.Cylinder(o.dims[0], o.dims[1])
    if o.shape == "sphere":
        return coal.Sphere(o.dims[0])
    return coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0)  # below the local xy plane


def _hull_points(g: pin.GeometryObject) -> np.ndarray:
    """Points whose convex hull contains a geometry, in its joint's frame: a convex
    shape's vertices, else the corners of its local AABB."""
    geom = g.geometry
    if isinstance(geom, coal.ConvexBase):
        P = np.array(geom.points(), dtype=float).reshape(-1, 3)
    else:
        geom.computeLocalAABB()
        lo, hi = np.array(geom.aabb_local.min_), np.array(geom.aabb_local.max_)
        P = np.array([[(lo, hi)[i >> k & 1][k] for k in range(3)] for i in range(8)])
    R, p = g.placement.rotation, g.placement.translation
    return P @ R.T + p


def _obstacle_row(o: Obstacle) -> np.ndarray:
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


class CollisionModel:
    """Robot geometry and a scene's obstacles as Coal shapes, their constrained pairs, signed
    distances and the velocity damper's constraints (see the module docstring).

    Parameters
    ----------
    robot : Robot
    scene : Scene, optional
        Obstacles and settings; None: no obstacles, default settings (self collision).
    srdf : str, pathlib.Path or bool
        True (default): the robot's SRDF from :func:`find_srdf`, if any; False: none; a
        path: that file.

    Attributes
    ----------
    geometry_model : pinocchio.GeometryModel
        The robot's convex geometry, then the obstacles (on the universe joint); its
        collision pairs are :attr:`pair_names`, robot geometry first.
    geometry_data : pinocchio.GeometryData
    n_robot : int
        Robot geometries (ids ``0 .. n_robot - 1``).
    pair_names : list of tuple of str
        The constrained pairs: (geometry, obstacle) or (geometry, geometry).
    excluded : list of tuple of str
        Pairs left out: (name, name, reason), reason ``"adjacent"``, ``"srdf"``,
        ``"fixed"`` or ``"home"``.
    excluded_at_home : list of tuple
        (name, name, distance at ``q_home``) of the pairs closer than ``d_influence`` at
        home and left out: self pairs, and obstacles against the base (also "fixed").
    srdf_path : pathlib.Path or None
    last_min_distance : float
        The smallest distance over the pairs at the last :meth:`constraints` or
        :meth:`current_min_distance` (inf without pairs).
    last_closest : tuple of str or None
        Its pair.
    last_active : list of int
        The pairs (indices into :attr:`pair_names`) of the last constraints' rows.
    distance_failures : int
        Exact distances Coal failed to compute twice (that pair is skipped on that tick;
        not seen in tests).
    """

    def __init__(self, robot: Robot, scene: Scene | None = None, *,
                 srdf: str | Path | bool = True) -> None:
        self.robot = robot
        self.scene = scene if scene is not None else Scene()
        self.settings: CollisionSettings = self.scene.settings
        model = robot.model
        gm = pin.GeometryModel()
        for g in robot.collision_model.geometryObjects:
            geom = g.geometry
            if isinstance(geom, coal.BVHModelBase):
                geom = geom.clone()  # the robot's meshes stay as they are
                geom.buildConvexHull(True, "Qt")
                geom = geom.convex
            gm.addGeometryObject(pin.GeometryObject(g.name, g.parentJoint, g.parentFrame,
                                                    g.placement, geom))
        self.n_robot = nr = gm.ngeoms
        for o in self.scene.obstacles:
            if gm.existGeometryName(o.name):
                raise ConfigError(f"obstacle {o.name!r} has the name of a robot geometry")
            gm.addGeometryObject(pin.GeometryObject(o.name, 0, 0, o.pose, _obstacle_shape(o)))
        self.geometry_model = gm
        objs = gm.geometryObjects
        names = [g.name for g in objs]
        joint = [int(g.parentJoint) for g in objs]
        nf = model.nframes
        link = [model.frames[g.parentFrame].name if 0 <= g.parentFrame < nf else g.name
                for g in objs[:nr]]

        if srdf is True:
            self.srdf_path = find_srdf(robot)
        elif srdf is False:
            self.srdf_path = None
        else:
            self.srdf_path = Path(srdf)
        disabled = srdf_disabled_pairs(self.srdf_path) if self.srdf_path else set()

        # candidates: obstacle pairs (fixed: of the base), then self pairs
        self.excluded: list[tuple[str, str, str]] = []
        cand: list[tuple[int, int, str]] = []
        for i in range(nr):
            for o in range(nr, gm.ngeoms):
                cand.append((i, o, "fixed" if joint[i] == 0 else "obstacle"))
        if self.settings.self_collision:
            parents = model.parents
            for i in range(nr):
                for j in range(i + 1, nr):
                    a, b = joint[i], joint[j]
                    if a == b or parents[a] == b or parents[b] == a:
                        self.excluded.append((names[i], names[j], "adjacent"))
                    elif frozenset((link[i], link[j])) in disabled:
                        self.excluded.append((names[i], names[j], "srdf"))
                    else:
                        cand.append((i, j, "self"))

        # distances at home
        home = self._exact([(i, j) for i, j, _ in cand], robot.q_home)
        self.excluded_at_home: list[tuple[str, str, float]] = []
        d_inf = self.settings.d_influence
        pairs = []
        for (i, j, kind), d in zip(cand, home, strict=True):
            if kind == "obstacle" or (kind == "self" and d >= d_inf):
                pairs.append((i, j))
                continue
            if d < d_inf:
                self.excluded_at_home.append((names[i], names[j], float(d)))
            self.excluded.append((names[i], names[j], "fixed" if kind == "fixed" else "home"))
        gm.removeAllCollisionPairs()
        for i, j in pairs:
            gm.addCollisionPair(pin.CollisionPair(i, j))
        self.geometry_data = pin.GeometryData(gm)
        self._pairs = pairs
        self.pair_names: list[tuple[str, str]] = [(names[i], names[j]) for i, j in pairs]

        # broad phase: a capsule around each robot geometry, on its joint
        self._joints = sorted({joint[i] for i in range(nr)})
        slot_of = {j: k for k, j in enumerate(self._joints)}
        self._slot = np.array([slot_of[joint[i]] for i in range(nr)], dtype=np.int64)
        self._seg = np.zeros((max(nr, 1), 2, 3))
        self._rad = np.zeros(max(nr, 1))
        for i in range(nr):
            g = objs[i]
            self._seg[i], self._rad[i] = bounding_capsule(_hull_points(g))
        rows = [_obstacle_row(o) for o in self.scene.obstacles]
        self._O = np.array(rows) if rows else np.zeros((1, 16))
        self._pa = np.array([i for i, _ in pairs], dtype=np.int64)
        self._pb = np.array([j for _, j in pairs], dtype=np.int64)
        self._ob = np.array([j - nr if j >= nr else -1 for _, j in pairs], dtype=np.int64)
        self._Hj = np.zeros((len(self._joints), 4, 4))
        self._Hj[:] = np.eye(4)  # the universe's stays the identity
        self._gather = [(k, j) for k, j in enumerate(self._joints) if j != 0]
        self._S = np.zeros((max(nr, 1), 2, 3))
        self._lb = np.zeros(len(pairs))
        self._order = np.zeros(len(pairs), dtype=np.int64)
        self._bounds = entry_point(lower_bounds, self._Hj, self._slot, self._seg, self._rad,
                                   self._pa, self._pb, self._ob, self._O, self._S, 0.5,
                                   self._lb, self._order)
        for req in self.geometry_data.distanceRequests:
            req.gjk_tolerance, req.epa_tolerance = GJK_TOLERANCE, EPA_TOLERANCE
        self._Wit = np.zeros((max(len(pairs), 1), _W))
        self._joint_of = joint
        # mask[j, c] = 1 when velocity c moves joint j's body (row 0: the universe)
        self._mask = np.zeros((model.njoints, model.nv))
        for j in range(1, model.njoints):
            for a in model.supports[j]:
                if a > 0:
                    jm = model.joints[a]
                    self._mask[j, jm.idx_v:jm.idx_v + jm.nv] = 1.0
        self._data = model.createData()  # for distances(q) and closest(q)
        self.last_min_distance = math.inf
        self.last_closest: tuple[str, str] | None = None
        self.last_active: list[int] = []
        self.distance_failures = 0

    # --- exact distances -----------------------------------------------------------------
    def _exact(self, pairs: list[tuple[int, int]], q: np.ndarray) -> np.ndarray:
        """Signed distances of geometry pairs at ``q`` (private data)."""
        gm = self.geometry_model
        gm.removeAllCollisionPairs()
        for i, j in pairs:
            gm.addCollisionPair(pin.CollisionPair(i, j))
        gd = pin.GeometryData(gm)
        for req in gd.distanceRequests:
            req.gjk_tolerance, req.epa_tolerance = GJK_TOLERANCE, EPA_TOLERANCE
        data = self.robot.model.createData()
        pin.forwardKinematics(self.robot.model, data, np.asarray(q, dtype=float))
        pin.updateGeometryPlacements(self.robot.model, data, gm, gd)
        pin.computeDistances(gm, gd)
        return np.array([r.min_distance for r in gd.distanceResults])

    @property
    def n_pairs(self) -> int:
        """The number of constrained pairs."""
        return len(self._pairs)

    def distances(self, q: np.ndarray) -> np.ndarray:
        """Signed distances of every pair at ``q`` (negative: penetration), m.

        Computes the kinematics itself (on a private ``pinocchio.Data``).

        Parameters
        ----------
        q : numpy.ndarray
            Configuration, length nq.

        Returns
        -------
        numpy.ndarray
            One per :attr:`pair_names` (NaN where Coal failed twice; not seen in tests).
        """
        model, gm, gd = self.robot.model, self.geometry_model, self.geometry_data
        pin.forwardKinematics(model, self._data, np.asarray(q, dtype=float))
        pin.updateGeometryPlacements(model, self._data, gm, gd)
        if not self._pairs:
            return np.zeros(0)
        pin.computeDistances(gm, gd)
        d = np.array([r.min_distance for r in gd.distanceResults])
        for k in np.flatnonzero(~(np.abs(d) < DISTANCE_SANE)).tolist():
            r = self._retry(k)
            d[k] = r.min_distance if r is not None else math.nan
        return d

    def closest(self, q: np.ndarray) -> tuple[float, tuple[str, str] | None]:
        """The closest pair at ``q``.

        Parameters
        ----------
        q : numpy.ndarray
            Configuration, length nq.

        Returns
        -------
        distance : float
            Signed, m (inf without pairs).
        pair : tuple of str or None
            Its names.
        """
        d = self.distances(q)
        if d.size == 0 or np.isnan(d).all():
            return math.inf, None
        k = int(np.nanargmin(d))
        return float(d[k]), self.pair_names[k]

    # --- each tick -----------------------------------------------------------------------
    def _scan(self, data: pin.Data, threshold: float) -> int:
        """Exact distances of every pair closer than ``threshold`` (witness rows into
        ``_Wit``, pair indices into ``last_active``) and the exact minimum, at the
        placements in ``data.oMi``. Returns the number of rows."""
        self.last_active = active = []
        if not self._pairs:
            self.last_min_distance, self.last_closest = math.inf, None
            return 0
        model, gm, gd = self.robot.model, self.geometry_model, self.geometry_data
        pin.updateGeometryPlacements(model, data, gm, gd)
        oMi, Hj = data.oMi.tolist(), self._Hj
        for k, j in self._gather:
            Hj[k] = oMi[j].homogeneous
        self._bounds(Hj, self._slot, self._seg, self._rad, self._pa, self._pb, self._ob,
                     self._O, self._S, max(threshold, self.settings.d_influence) + BOUND_MARGIN,
                     self._lb, self._order)
        bounds = self._lb.tolist()
        W, joint, pairs = self._Wit, self._joint_of, self._pairs
        best, kbest, m = math.inf, -1, 0
        compute = pin.computeDistance
        for k in self._order.tolist():
            if bounds[k] >= best and bounds[k] >= threshold:
                break  # no later pair is closer than either
            r = compute(gm, gd, k)
            d = r.min_distance
            if not -DISTANCE_SANE < d < DISTANCE_SANE:
                r = self._retry(k)
                if r is None:
                    self.distance_failures += 1
                    continue
                d = r.min_distance
            if d < best:
                best, kbest = d, k
            if d < threshold:
                w = W[m]
                w[0] = d
                w[1:4] = r.getNearestPoint1()
                w[4:7] = r.getNearestPoint2()
                w[7:10] = r.normal
                i, j = pairs[k]
                w[10], w[11] = joint[i], joint[j]
                active.append(k)
                m += 1
        self.last_min_distance = best
        self.last_closest = self.pair_names[kbest] if kbest >= 0 else None
        return m

    def _retry(self, k: int) -> Any:
        """Pair ``k``'s distance again with Coal's default tolerances (after a failure);
        None if it fails again."""
        gm, gd = self.geometry_model, self.geometry_data
        req = gd.distanceRequests[k]
        req.gjk_tolerance = req.epa_tolerance = 1e-6
        try:
            r = pin.computeDistance(gm, gd, k)
        finally:
            req.gjk_tolerance, req.epa_tolerance = GJK_TOLERANCE, EPA_TOLERANCE
        return r if -DISTANCE_SANE < r.min_distance < DISTANCE_SANE else None

    def current_min_distance(self, data: pin.Data | None = None) -> float:
        """The exact smallest distance at the current kinematics (``data.oMi``, e.g. after
        ``pinocchio.computeJointJacobians``); also in :attr:`last_min_distance`.

        Parameters
        ----------
        data : pinocchio.Data, optional
            Default ``robot.data``.

        Returns
        -------
        float
            m (inf without pairs).
        """
        self._scan(self.robot.data if data is None else data, -math.inf)
        return self.last_min_distance

    def constraints(self, q: np.ndarray, dt: float, settings: CollisionSettings | None = None,
                    data: pin.Data | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The velocity damper's constraints ``A qd <= b`` at ``q``.

        One row per pair closer than ``d_influence`` (see the module docstring; after
        Faverjon and Tournassoud, ICRA 1987)::

            n^T (J_p1 - J_p2) qd <= max(gain (d - d_min) / dt, -RECOVERY_SPEED)

        ``pinocchio.computeJointJacobians(model, data, q)`` must have been called at this
        ``q`` (the loop and :meth:`VelocityResolver.solve` do): the placements
        (``data.oMi``) and joint Jacobians (``data.J``) are used as they are.

        Parameters
        ----------
        q : numpy.ndarray
            The configuration of that computation (not used otherwise).
        dt : float
            The control period, s.
        settings : CollisionSettings, optional
            Default: the scene's.
        data : pinocchio.Data, optional
            Default ``robot.data``.

        Returns
        -------
        A : numpy.ndarray
            (m, nv).
        b : numpy.ndarray
            (m,), m/s.
        """
        s = self.settings if settings is None else settings
        data = self.robot.data if data is None else data
        m = self._scan(data, s.d_influence)
        nv = self.robot.nv
        A, b = np.empty((m, nv)), np.empty(m)
        if m:
            damper_rows(self._Wit, m, data.J, self._mask, s.gain / dt, s.d_min + s.buffer,
                        RECOVERY_SPEED, A, b)
        return A, b

    def __repr__(self) -> str:
        return (f"CollisionModel({self.robot.config.name!r}, {self.n_robot} robot geometries,"
                f" {len(self.scene.obstacles)} obstacles, {self.n_pairs} pairs)")
