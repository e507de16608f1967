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
tests/robot/test_collision.py.

Below ``d_min`` (linearization error, or a run that starts there) the row asks to move
away at ``xi (d_min - d) / dt``, at most ``RECOVERY_SPEED`` (5 cm/s): a linearization
error of 1e-6 m is undone at once (5e-4 m/s), a start 1 cm inside is left within about
0.2 s instead of in one violent tick.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from armservo._jit import entry_point
from armservo.robot.broad_phase import bounding_capsule, lower_bounds, obstacle_row
from armservo.robot.collision_geometry import (
    EPA_TOLERANCE,
    GJK_TOLERANCE,
    convex_geometry,
    hull_points,
    motion_mask,
    pair_data,
)
from armservo.robot.damper import RECOVERY_SPEED, WITNESS_SIZE, damper_rows
from armservo.robot.model import Robot
from armservo.robot.obstacles import CollisionSettings, Scene
from armservo.robot.srdf import find_srdf, srdf_disabled_pairs

__all__ = ["RECOVERY_SPEED", "CollisionModel", "bounding_capsule", "find_srdf",
           "srdf_disabled_pairs"]

# a distance beyond this is Coal failing (EPA returns -DBL_MAX): computed again, looser
DISTANCE_SANE = 1e6
# the broad phase's bounds are tight up to this beyond the threshold, m
BOUND_MARGIN = 0.25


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
        self.geometry_model = gm = convex_geometry(robot.collision_model,
                                                   self.scene.obstacles)
        self.n_robot = nr = gm.ngeoms - len(self.scene.obstacles)
        objs = gm.geometryObjects
        names = [g.name for g in objs]
        joint = [int(g.parentJoint) for g in objs]

        if srdf is True:
            self.srdf_path = find_srdf(robot)
        elif srdf is False:
            self.srdf_path = None
        else:
            self.srdf_path = Path(srdf)
        cand = self._candidates(joint, names)
        pairs = self._kept(cand, names)
        self.geometry_data = pair_data(gm, pairs)
        self._pairs = pairs
        self.pair_names: list[tuple[str, str]] = [(names[i], names[j]) for i, j in pairs]

        # broad phase: a capsule around each robot geometry, on its joint
        self._joints = sorted({joint[i] for i in range(nr)})
        slot_of = {j: k for k, j in enumerate(self._joints)}
        self._slot = np.array([slot_of[joint[i]] for i in range(nr)], dtype=np.int64)
        self._seg = np.zeros((max(nr, 1), 2, 3))
        self._rad = np.zeros(max(nr, 1))
        for i in range(nr):
            self._seg[i], self._rad[i] = bounding_capsule(hull_points(objs[i]))
        rows = [obstacle_row(o) for o in self.scene.obstacles]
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
        self._Wit = np.zeros((max(len(pairs), 1), WITNESS_SIZE))
        self._joint_of = joint
        self._mask = motion_mask(model)
        self._data = model.createData()  # for distances(q) and closest(q)
        self.last_min_distance = math.inf
        self.last_closest: tuple[str, str] | None = None
        self.last_active: list[int] = []
        self.distance_failures = 0

    # --- the pairs -----------------------------------------------------------------------
    def _candidates(self, joint: list[int], names: list[str]) -> list[tuple[int, int, str]]:
        """Obstacle pairs (``"fixed"``: of the base), then the self pairs of non-adjacent
        links the SRDF does not disable; the others into :attr:`excluded`."""
        model, nr, ng = self.robot.model, self.n_robot, self.geometry_model.ngeoms
        disabled = srdf_disabled_pairs(self.srdf_path) if self.srdf_path else set()
        nf = model.nframes
        link = [model.frames[g.parentFrame].name if 0 <= g.parentFrame < nf else g.name
                for g in self.geometry_model.geometryObjects[:nr]]
        self.excluded: list[tuple[str, str, str]] = []
        cand: list[tuple[int, int, str]] = []
        for i in range(nr):
            for o in range(nr, ng):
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
        return cand

    def _kept(self, cand: list[tuple[int, int, str]], names: list[str]) -> list[tuple[int, int]]:
        """The candidates kept after their distances at home (the module docstring); the
        others into :attr:`excluded` and :attr:`excluded_at_home`."""
        home = self._exact([(i, j) for i, j, _ in cand], self.robot.q_home)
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
        return pairs

    # --- exact distances -----------------------------------------------------------------
    def _distances_at(self, data: pin.Data, gd: pin.GeometryData, q: np.ndarray) -> np.ndarray:
        """Signed distances of ``gd``'s pairs at ``q`` (kinematics into ``data``)."""
        model, gm = self.robot.model, self.geometry_model
        pin.forwardKinematics(model, data, np.asarray(q, dtype=float))
        pin.updateGeometryPlacements(model, data, gm, gd)
        pin.computeDistances(gm, gd)
        return np.array([r.min_distance for r in gd.distanceResults], dtype=float)

    def _exact(self, pairs: list[tuple[int, int]], q: np.ndarray) -> np.ndarray:
        """Signed distances of geometry pairs at ``q`` (private data)."""
        gd = pair_data(self.geometry_model, pairs)
        return self._distances_at(self.robot.model.createData(), gd, q)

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
        d = self._distances_at(self._data, self.geometry_data, q)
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
