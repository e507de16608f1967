"""The ``mink`` resolver backend: ``mink.solve_ik`` on a MuJoCo model of the same robot.

Each tick :meth:`MinkResolver.solve_qp` maps q to MuJoCo's qpos (:class:`JointMap`),
updates a ``mink.Configuration`` and solves, with daqp::

    tasks:  FrameTask on the controlled frame's site, target T exp(twist dt)
            (+ PostureTask towards the secondary objective's target)
    limits: ConfigurationLimit, VelocityLimit (robot.v_max)
            (+ CollisionAvoidanceLimit with a scene)

With the dynamics limits an answer outside the tick's bounds (acceleration and jerk
around the previous command) is treated as the resolver treats its closed form: the
straight line toward it from the previous command
(:func:`~armservo.robot.command_limits.rate_limited`) if only those bounds refuse it,
else mink solves again with the tick's bounds as a limit (the resolver's QP).

Conventions (mink 1.3, checked against Pinocchio): mink's SE3 tangent is (v, w), linear
first, like ``pinocchio.Motion``; ``Configuration.get_frame_jacobian`` is the body
Jacobian of the site (its origin's velocity and the angular velocity in the site's
frame), Pinocchio's ``LOCAL`` frame Jacobian ``J``. The task error is
``e = log(T^-1 T_target) = twist dt`` and its Jacobian ``-Jlog(T_target^-1 T) J``; since
``ad(twist) twist = 0`` the task asks ``J qd = twist`` exactly.

The same QP as :class:`~armservo.robot.resolver.VelocityResolver`. mink's variable is
``dq = qd dt`` and its cost ``|W (A J dq - twist dt)|^2 + damping |dq|^2 =
dt^2 (|W (A J qd - twist)|^2 + damping |qd|^2)`` (``A = Jlog``, ``A twist = twist``): the
resolver's cost with the same ``damping`` (1e-9), plus the singularity damping the
resolver added on that tick (read back from its H). Its limits are the resolver's
bounds: ``|dq| <= v_max dt``, ``dq`` within ``gain (q_min - q), gain (q_max - q)``. Away
from the bounds both give ``J^+ twist`` up to the damping's bias (about
``damping / sigma_min^2``); the tests check 1e-6 on 1,000 states of the UR5 and Panda
(measured 6e-8 and 1e-7: mink's ``Jlog`` loses about 1e-7 relative to cancellation near
its small-angle switch at ``theta^2 = 1e-10``). Below the singularity threshold the larger
damping lets ``A != I`` show: 4e-5 relative. The target's ``exp`` is Pinocchio's
(:func:`_se3_exp`).

The secondary objective (arms with more than 6 joints): a PostureTask of cost
``c = POSTURE_COST`` and gain ``k dt`` (so it asks ``qd = k (q_target - q)``, the
objective's reference ``qd_ref``). A weighted sum, not a hierarchy: with boxes inactive
the achieved twist moves by exactly (in the SVD of ``W J``; ``qd_0`` the solution
without it, ``lambda`` the damping)::

    |W J (qd - qd_0)| <= c^2 / (sigma_min(W J)^2 + c^2 + lambda) |W J (qd_ref - qd_0)|

(1e-6 / sigma_min^2 of the reference's task-space part: 8e-5 at sigma_min = 0.11;
on random Panda states at most 0.72 of the bound, 1.2e-4 of |twist|), while the
null-space part of ``qd_ref`` is realized at ``c^2 / (c^2 + lambda)`` = 0.999. The task's
gain ``k dt`` is capped at 1.

Collisions: CollisionAvoidanceLimit between the robot's collision geoms and the
obstacles, and (``self_collision``) between the robot's geoms themselves; mink drops
pairs on one body or weld and parent-child pairs (adjacent links), and the self pairs
closer than ``d_influence`` at home are dropped too (``excluded_self_pairs``; touching
by design, like an SRDF's disabled "default" pairs, and the rule of the pinocchio
backend's :mod:`~armservo.robot.collision`: on the UR5 the forearm and wrist 2, 1.4 cm
apart, would otherwise never approach at all). Obstacle pairs are all kept. Below
``d_min`` mink's row only forbids approaching (``d_dot >= 0``). Its velocity damper
is ``d_dot >= -gain (d - d_min) / dt`` within ``d_influence``; MuJoCo measures convex
hulls of the meshes.

What the resolver guarantees whatever the backend stays outside: its answer is clipped
into ``[lb, ub]`` and integrated through the shared clamp.
"""

from __future__ import annotations

import math
import time
from typing import Any

import mink
import mujoco
import numpy as np
import pinocchio as pin

from armservo.errors import ConfigError, ResolverError
from armservo.robot.command_limits import DYN_ROWS, rate_limited
from armservo.robot.mjcf import build_mujoco
from armservo.robot.model import Robot
from armservo.robot.obstacles import CollisionSettings, Scene
from armservo.robot.qp_kernels import ACTIVE_TOLERANCE
from armservo.robot.redundancy import SecondaryObjective
from armservo.robot.resolver import VelocityResolver

__all__ = ["ACTIVE_COLLISION_TOLERANCE", "POSTURE_COST", "MinkResolver"]

# the PostureTask's cost c (see the module docstring for the bound it gives)
POSTURE_COST = 1e-3
# a collision row counts as active when G dq >= h - this (dq in rad)
ACTIVE_COLLISION_TOLERANCE = 1e-9
# the singularity damping read back from H below this is a rounding error: 0
_LAMBDA_FLOOR = 1e-15


def _se3_exp(twist: np.ndarray, dt: float, out: np.ndarray) -> mink.SE3:
    """``exp(twist dt)`` as a mink SE3, by Pinocchio: mink 1.3's ``SE3.exp`` takes
    ``V = R`` below ``theta^2 = 1e-10`` (first order; ``V = I + [w]/2 + ...``), an error
    of ``|w x v| / 2`` (2e-6 of the twist at 5e-6 rad a tick)."""
    xyzquat = pin.SE3ToXYZQUAT(pin.exp6(np.asarray(twist, dtype=float) * dt))
    out[:4] = xyzquat[6], xyzquat[3], xyzquat[4], xyzquat[5]  # w, x, y, z
    out[4:] = xyzquat[:3]
    return mink.SE3(wxyz_xyz=out)


class _CollisionLimit(mink.CollisionAvoidanceLimit):
    """mink's collision limit, keeping the constraint of the last call."""

    last: mink.Constraint | None = None

    def compute_qp_inequalities(self, configuration: mink.Configuration,
                                dt: float) -> mink.Constraint:
        self.last = super().compute_qp_inequalities(configuration, dt)
        return self.last


class _BoundsLimit(mink.Limit):
    """The resolver's own bounds ``lb <= qd <= ub`` of the tick (with the dynamics limits:
    the acceleration and jerk bounds around the previous command), as mink's
    ``G dq <= h`` on ``dq = qd dt`` in MuJoCo's velocity order. The rows are scaled to
    ``qd`` (``G = +-I / dt``): daqp's feasibility tolerance is then in rad/s, not in rad
    per tick."""

    def __init__(self, joint_map, mj_nv: int, dt: float) -> None:
        n = len(joint_map._vs)
        self.G = np.zeros((2 * n, mj_nv))
        self.G[np.arange(n), joint_map._vs] = 1.0 / dt
        self.G[n + np.arange(n), joint_map._vs] = -1.0 / dt
        self.h = np.zeros(2 * n)
        self._vd = joint_map._vd

    def set_bounds(self, lb: np.ndarray, ub: np.ndarray) -> None:
        n = len(self._vd)
        self.h[:n] = ub[self._vd]
        self.h[n:] = -lb[self._vd]

    def compute_qp_inequalities(self, configuration: mink.Configuration,
                                dt: float) -> mink.Constraint:
        return mink.Constraint(G=self.G, h=self.h)


class MinkResolver(VelocityResolver):
    """A :class:`VelocityResolver` whose QP ``mink.solve_ik`` solves (module docstring).

    Parameters
    ----------
    robot : Robot
    frame_id : int
        The controlled frame (the camera frame, or any other: it becomes a site).
    dt : float
        Control period, s.
    solver : str
        ``"daqp"`` only.
    scene : Scene, optional
        Obstacles and collision settings; constrained when ``settings.enabled`` and
        there are obstacles or ``self_collision``.
    secondary : SecondaryObjective, optional
        A PostureTask towards ``secondary.target(robot)`` when active.
    **kwargs
        The rest of :class:`VelocityResolver`'s parameters (weights, damping,
        position_limit_gain, singularity damping).

    Attributes
    ----------
    mujoco : MujocoScene
        The MuJoCo model, the site, the geoms and the joint map.
    configuration : mink.Configuration
    tasks, limits : list
        What goes to ``mink.solve_ik``.
    collision_pairs : int
        Geom pairs constrained (after mink's filtering).
    excluded_self_pairs : list of (str, str)
        Self pairs left out: closer than ``d_influence`` at home.

    Raises
    ------
    ConfigError
        Another solver, or a robot MuJoCo cannot model.
    """

    backend = "mink"

    def __init__(self, robot: Robot, frame_id: int, dt: float, solver: str = "daqp", *,
                 scene: Scene | None = None, secondary: SecondaryObjective | None = None,
                 **kwargs: Any) -> None:
        if solver != "daqp":
            raise ConfigError(f"the mink backend solves with daqp, got solver {solver!r}")
        super().__init__(robot, frame_id, dt, solver=solver, **kwargs)
        self._plain_daqp = False  # the loop then calls solve_qp
        self.scene, self.secondary = scene, secondary
        ms = build_mujoco(robot, scene, frame_id)
        self.mujoco, self.joint_map = ms, ms.joint_map
        model = ms.model
        self.configuration = mink.Configuration(model)
        self._qpos = self.joint_map.qpos(robot.q_home)
        self.frame_task = mink.FrameTask(ms.site, "site", position_cost=self.weights[:3],
                                         orientation_cost=self.weights[3:], gain=1.0,
                                         lm_damping=0.0)
        self.tasks: list[Any] = [self.frame_task]
        self.posture_task: mink.PostureTask | None = None
        if secondary is not None and secondary.active:
            gain = min(1.0, secondary.gain * self.dt)  # asks qd = k (q_target - q)
            self.posture_task = mink.PostureTask(model, cost=POSTURE_COST, gain=gain)
            self.posture_task.set_target(self.joint_map.qpos(secondary.target(robot)))
            self.tasks.append(self.posture_task)
        vel = {name: float(robot.v_max[i]) for name, i in self.joint_map.v_names(model).items()}
        self.limits: list[Any] = [
            mink.ConfigurationLimit(model, gain=self.position_limit_gain),
            mink.VelocityLimit(model, vel),
        ]
        # with the dynamics limits the tick's bounds are tighter than the model's
        self.bounds_limit = _BoundsLimit(self.joint_map, int(model.nv), self.dt) \
            if self.dynamics_limits else None
        self.collision_limit: _CollisionLimit | None = None
        self.collision_pairs = 0
        self.excluded_self_pairs: list[tuple[str, str]] = []
        s = scene.settings if scene is not None else None
        if s is not None and s.enabled and (ms.obstacle_geoms or s.self_collision):
            self.collision_limit = self._collision_limit(s)
            self.collision_pairs = len(self.collision_limit.geom_id_pairs)
            if self.collision_pairs:
                self.limits.append(self.collision_limit)
            else:
                self.collision_limit = None
        self._w2 = self.weights * self.weights
        self._step = np.zeros(7)
        self._stats = {"ticks": 0, "solve_s": 0.0, "collision_near_ticks": 0,
                       "collision_active_ticks": 0, "min_distance": math.inf,
                       "singularity_damped_ticks": 0, "bounded_ticks": 0}

    def _collision_limit(self, s: CollisionSettings) -> _CollisionLimit:
        """mink's pairs (robot x obstacles, robot x robot), less the self pairs closer
        than ``d_influence`` at home."""
        ms = self.mujoco
        model, robot_geoms = ms.model, list(ms.robot_geoms)
        groups: list[tuple[list[str], list[str]]] = []
        if ms.obstacle_geoms:
            groups.append((robot_geoms, list(ms.obstacle_geoms)))
        if s.self_collision:
            groups.append((robot_geoms, robot_geoms))
        # mink's filter: not on one weld, not parent and child, contype/conaffinity
        pairs = mink.CollisionAvoidanceLimit(model, groups).geom_id_pairs
        data = mujoco.MjData(model)
        data.qpos[:] = self.joint_map.qpos(self.robot.q_home)
        mujoco.mj_kinematics(model, data)
        ids = {model.geom(g).id for g in robot_geoms}
        kept = []
        for g1, g2 in sorted(pairs):
            if g1 in ids and g2 in ids and mujoco.mj_geomDistance(
                    model, data, g1, g2, s.d_influence, None) < s.d_influence:
                self.excluded_self_pairs.append((model.geom(g1).name, model.geom(g2).name))
            else:
                kept.append(([int(g1)], [int(g2)]))
        return _CollisionLimit(model, kept, gain=s.gain,
                               minimum_distance_from_collisions=s.d_min + s.buffer,
                               collision_detection_distance=s.d_influence)

    # --- the tick -----------------------------------------------------------------
    def _singularity_lambda2(self) -> float:
        """The singularity damping the resolver added to H on this tick (H[0, 0] minus
        its undamped value, formed in the same order)."""
        nv = self.nv
        J0 = self.P[nv + 7:nv + 13, 0]
        s = 0.0
        for r in range(6):
            s += J0[r] * self._w2[r] * J0[r]
        lam2 = float(self.P[0, 0]) - s - self.damping
        return lam2 if lam2 > _LAMBDA_FLOOR else 0.0

    def solve_qp(self, q: np.ndarray, twist: np.ndarray, lb: np.ndarray,
                 ub: np.ndarray) -> np.ndarray:
        """The tick's QP solved by ``mink.solve_ik`` (the module docstring).

        Parameters
        ----------
        q : numpy.ndarray
            Configuration (length nq).
        twist : numpy.ndarray
            Desired body twist (v, w) of the frame, length 6.
        lb, ub : numpy.ndarray
            The resolver's bounds (mink forms the same from the model's limits).

        Returns
        -------
        numpy.ndarray
            ``qd``, Pinocchio's velocity (length nv), before clipping.

        Raises
        ------
        ResolverError
            If mink finds no solution.
        """
        t0 = time.perf_counter()
        conf, dt = self.configuration, self.dt
        conf.update(self.joint_map.qpos(q, out=self._qpos))
        T = conf.get_transform_frame_to_world(self.mujoco.site, "site")
        self.frame_task.set_target(T @ _se3_exp(twist, dt, self._step))
        lam2 = self._singularity_lambda2()
        st = self._stats
        v = self._solve(conf, lam2, self.limits)
        qd = self.joint_map.v(v)
        if self.bounds_limit is not None and not (np.all(lb <= qd) and np.all(qd <= ub)):
            # as the resolver: the straight line toward the unconstrained answer (no
            # model limit or collision row active) if only the acceleration and jerk
            # bounds refuse it, else the QP within the tick's bounds
            D = self.P.shape[0] - DYN_ROWS
            tol = ACTIVE_TOLERANCE
            free = self.collision_limit is None and bool(
                np.all(self.P[D + 5] + tol < qd) and np.all(qd < self.P[D + 6] - tol))
            if not (free and rate_limited(qd, self.P)):
                self.bounds_limit.set_bounds(lb, ub)
                v = self._solve(conf, lam2, [*self.limits, self.bounds_limit])
                qd = self.joint_map.v(v)
                st["bounded_ticks"] += 1
        st["ticks"] += 1
        st["singularity_damped_ticks"] += lam2 > 0.0
        if self.collision_limit is not None:
            self._record_collisions(v * dt)
        st["solve_s"] += time.perf_counter() - t0
        return qd

    def _solve(self, conf, lam2: float, limits: list) -> np.ndarray:
        try:
            return mink.solve_ik(conf, self.tasks, self.dt, "daqp",
                                 damping=self.damping + lam2, limits=limits)
        except mink.NoSolutionFound as exc:
            raise ResolverError(f"mink found no solution: {exc}") from exc

    def _record_collisions(self, dq: np.ndarray) -> None:
        lim, st = self.collision_limit, self._stats
        c = lim.last
        if c is None or c.h is None:
            return
        rows = np.flatnonzero(np.isfinite(c.h))
        if rows.size == 0:
            return
        st["collision_near_ticks"] += 1
        h = c.h[rows]
        st["collision_active_ticks"] += bool(
            np.any(c.G[rows] @ dq >= h - ACTIVE_COLLISION_TOLERANCE))
        # d = h dt / gain + d_min above d_min (mink's damper); below it measured
        d = h * self.dt / lim.gain + lim.minimum_distance_from_collisions
        low = rows[h <= 0.0]
        dmin = float(np.min(d[h > 0.0])) if np.any(h > 0.0) else math.inf
        for i in low:
            g1, g2 = lim.geom_id_pairs[i]
            dmin = min(dmin, mujoco.mj_geomDistance(lim.model, self.configuration.data, g1,
                                                    g2, lim.collision_detection_distance,
                                                    None))
        st["min_distance"] = min(st["min_distance"], dmin)

    # --- statistics -------------------------------------------------------------
    def report(self) -> dict[str, Any]:
        """Statistics of the ticks solved so far, for the run summary.

        Returns
        -------
        dict
            ``backend``; ``ticks``; ``solve_us_mean`` (mink's tick: update, target,
            solve_ik); ``collision_pairs``; ``collision_near_ticks`` (some pair within
            ``d_influence``); ``collision_active_ticks`` (a collision row binding);
            ``min_distance`` (m, the closest constrained pair seen; None if none came
            within ``d_influence``); ``singularity_damped_ticks``; ``bounded_ticks`` (solved
            again within the tick's bounds, the dynamics limits'); ``posture_cost`` (None
            without a secondary objective).
        """
        st = self._stats
        n = st["ticks"]
        return {
            "backend": self.backend,
            "ticks": n,
            "solve_us_mean": 1e6 * st["solve_s"] / n if n else None,
            "collision_pairs": self.collision_pairs,
            "collision_near_ticks": st["collision_near_ticks"],
            "collision_active_ticks": st["collision_active_ticks"],
            "min_distance": st["min_distance"] if math.isfinite(st["min_distance"]) else None,
            "singularity_damped_ticks": st["singularity_damped_ticks"],
            "bounded_ticks": st["bounded_ticks"],
            "posture_cost": POSTURE_COST if self.posture_task is not None else None,
        }
