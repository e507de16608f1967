"""A dynamic plant: the arm simulated by MuJoCo under a torque-level velocity controller.

The MuJoCo model is :func:`armservo.robot.mjcf.build_mujoco`'s (the same URDF as the
Pinocchio model; its ``<inertial>`` elements are used as they are, MuJoCo only infers
inertia from geoms for a body without one; the joint ranges are the robot's limits),
with:

- joint viscous damping (default :func:`default_damping`: 1 % of the joint's effort
  limit per rad/s, 1.5 N m s/rad on the UR5's big joints, 0.12 on the Panda's wrist) and
  dry friction (``frictionloss``, default 0.1 N m);
- no contacts between the robot's own links (self-collision is the resolver's job, and
  the collision geoms of neighbouring links overlap); contacts with a scene's obstacles
  on unless ``obstacle_contacts=False``;
- the joint range limits on, as stiff soft constraints (time constant 4 physics steps);
- MuJoCo's automatic reset off (a diverging simulation raises :class:`DriverError`).

The controller runs at every physics step (the ``mj_step1`` / ``mj_step2`` split, so it
sees the state of that step). It knows the rigid-body model, not the damping or the
friction: a computed-torque joint-velocity loop with integral action (I-P form),

    tau = qfrc_bias(q, qd) + M(q) (Ki z - Kv qd),   z' = qd_ref - qd,

``Kv = 2 w``, ``Ki = w^2`` (``w`` = ``bandwidth``), clipped to the URDF's effort
limits (the integral frozen on a saturated joint). A step of the command is followed as
``w^2 / (s + w)^2``: critically damped, no overshoot, within 2 % after ``5.83 / w``
(39 ms at the default 150 rad/s); the integral rejects the damping and the friction.

Near a position limit the reference is clamped toward the limit,
``qd_ref <= k (q_max - margin - q)`` and ``qd_ref >= -k (q - q_min - margin)``
(``k = w / 10``, ``margin`` 1e-3 rad): no motion is commanded into a limit within the
margin (a joint that friction or coupling carried past the margin is commanded back out),
and the joint comes to rest ``margin`` from the limit (``k / w`` below 0.148 keeps the
loop's poles real). Should a torque-saturated approach still overshoot, the range
constraint stops the joint and :meth:`MujocoDriver.read_state` reports q clamped into
the limits (:attr:`MujocoDriver.limit_penetration` keeps the worst penetration the
simulation had).
"""

from __future__ import annotations

import math

import numpy as np

from armservo.drivers.base import DriverError
from armservo.errors import ConfigError
from armservo.robot import Robot
from armservo.robot.inputs import check_dt, check_start, check_vector
from armservo.robot.limits import clamp
from armservo.robot.mjcf import build_mujoco
from armservo.robot.obstacles import Scene

__all__ = ["MujocoDriver", "default_damping", "DEFAULT_FRICTIONLOSS"]

DEFAULT_FRICTIONLOSS = 0.1  # N m, every joint
_DAMPING_PER_EFFORT = 0.01  # s/rad: damping torque at 1 rad/s = 1 % of the effort limit
_DAMPING_NO_EFFORT = 1.0  # N m s/rad, joints without a finite effort limit
_LIMIT_GAIN_RATIO = 0.1  # k / w of the limit envelope (< 0.148: no overshoot)
_STEP_GAIN_MAX = 0.5  # largest Kv physics_dt: the explicit loop stays well damped


def _effort(robot: Robot) -> np.ndarray:
    """Effort limits (nv, N m or N): inf where the URDF gives none (0, negative, inf)."""
    e = np.array(robot.model.effortLimit, dtype=float).reshape(-1)[:robot.nv]
    return np.where(np.isfinite(e) & (e > 0.0), e, np.inf)


def default_damping(robot: Robot) -> np.ndarray:
    """The plant's default joint damping (nv, N m s/rad): 1 % of each joint's effort
    limit per rad/s (1 N m s/rad without a finite one)."""
    e = _effort(robot)
    return np.where(np.isfinite(e), _DAMPING_PER_EFFORT * e, _DAMPING_NO_EFFORT)


class MujocoDriver:
    """The arm's rigid-body dynamics in MuJoCo, moved by a joint-velocity controller
    (module docstring).

    Parameters
    ----------
    robot : Robot
    q0 : numpy.ndarray
        Initial configuration, length nq, within the position limits; at rest.
    dt : float
        Control period, s: one :meth:`command` runs ``dt / physics_dt`` physics steps.
    physics_dt : float
        Physics (and controller) step, s; ``dt`` must be an integer multiple of it.
    scene : Scene, optional
        Obstacles added to the MuJoCo model.
    bandwidth : float
        ``w`` of the velocity loop, rad/s (``Kv = 2 w``, ``Ki = w^2``).
    damping : array-like of nv, optional
        Joint viscous damping, N m s/rad (default :func:`default_damping`).
    frictionloss : float or array-like of nv
        Joint dry friction, N m.
    limit_margin : float
        Distance from a position limit (rad) inside which no motion toward it is
        commanded.
    stop_time : float
        Longest robot time :meth:`stop` steps for, s.
    obstacle_contacts : bool
        Whether the links collide with the scene's obstacles (never with each other).

    Attributes
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
    substeps : int
        Physics steps per command.
    limit_penetration : float
        Worst distance (rad) a joint of the simulation went beyond its limits (0 when
        the envelope kept them all inside).

    Raises
    ------
    ConfigError
        ``dt`` not an integer multiple of ``physics_dt``, a non-positive parameter, a
        bandwidth too high for ``physics_dt`` (``2 w physics_dt > 0.5``), or a model
        :func:`build_mujoco` cannot build.
    JointLimitError
        ``q0`` outside the position limits.
    InvalidRobotInputError
        ``q0`` not nq finite numbers.
    """

    def __init__(self, robot: Robot, q0: np.ndarray, dt: float, physics_dt: float = 1e-3,
                 scene: Scene | None = None, *, bandwidth: float = 150.0,
                 damping: np.ndarray | None = None,
                 frictionloss: float | np.ndarray = DEFAULT_FRICTIONLOSS,
                 limit_margin: float = 1e-3, stop_time: float = 0.5,
                 obstacle_contacts: bool = True) -> None:
        import mujoco

        q0 = check_start(robot, q0)
        dt = check_dt(dt, error=ConfigError)
        physics_dt = check_dt(physics_dt, "physics_dt", error=ConfigError)
        ratio = dt / physics_dt
        n = round(ratio)
        if n < 1 or abs(ratio - n) > 1e-9 * ratio:
            raise ConfigError(f"dt = {dt:g} s is not an integer multiple of physics_dt = "
                              f"{physics_dt:g} s (ratio {ratio:.6g})")
        for name, x in (("bandwidth", bandwidth), ("limit_margin", limit_margin),
                        ("stop_time", stop_time)):
            if not (isinstance(x, int | float) and math.isfinite(x) and x > 0):
                raise ConfigError(f"{name} must be a finite number > 0, got {x!r}")
        if 2.0 * bandwidth * physics_dt > _STEP_GAIN_MAX:
            raise ConfigError(f"bandwidth {bandwidth:g} rad/s is too high for physics_dt "
                              f"{physics_dt:g} s (2 w physics_dt must be <= {_STEP_GAIN_MAX})")
        nv = robot.nv
        d_v = default_damping(robot) if damping is None else np.broadcast_to(
            np.asarray(damping, dtype=float), (nv,))
        f_v = np.broadcast_to(np.asarray(frictionloss, dtype=float), (nv,))
        for name, x in (("damping", d_v), ("frictionloss", f_v)):
            if not (np.isfinite(x).all() and (x >= 0).all()):
                raise ConfigError(f"{name} must be finite numbers >= 0, got {x}")

        self.robot, self.dt, self.physics_dt, self.substeps = robot, dt, physics_dt, int(n)
        self.bandwidth = float(bandwidth)
        self.kv, self.ki = 2.0 * self.bandwidth, self.bandwidth ** 2
        self.limit_gain = _LIMIT_GAIN_RATIO * self.bandwidth
        self.limit_margin, self.stop_time = float(limit_margin), float(stop_time)
        self.limit_penetration = 0.0

        ms = build_mujoco(robot, scene)
        m = ms.model
        self.scene, self.joint_map = ms, ms.joint_map
        jm = self.joint_map
        if jm.mj_nv != nv:
            raise ConfigError(f"{robot.config.name}: the MuJoCo model has {jm.mj_nv} dofs, "
                              f"the robot {nv}")
        m.opt.timestep = physics_dt
        m.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER  # damping integrated implicitly
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
        m.dof_damping[:] = jm.qvel(d_v)
        m.dof_frictionloss[:] = jm.qvel(f_v)
        m.jnt_solref[:] = [max(4.0 * physics_dt, 2e-3), 1.0]  # stiff, critically damped
        # no self-contacts: robot (2, 1) and obstacle (1, 2) geoms collide only pairwise
        m.geom_contype[:], m.geom_conaffinity[:] = 0, 0
        for g in ms.robot_geoms:
            m.geom(g).contype[:], m.geom(g).conaffinity[:] = 2, 1
        for g in ms.obstacle_geoms:
            m.geom(g).contype[:], m.geom(g).conaffinity[:] = 1, 2
        if not obstacle_contacts or not ms.obstacle_geoms:
            m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        self.model, self.data = m, mujoco.MjData(m)
        self._mj = mujoco

        # the controller, in MuJoCo's dof order
        eff = jm.qvel(np.where(np.isfinite(_effort(robot)), _effort(robot), 0.0))
        self._tau_max = np.where(eff > 0.0, eff, np.inf)
        lim = np.zeros(nv, dtype=bool)  # MuJoCo dofs of the joints with position limits
        lim[jm.qvel(np.isin(np.arange(nv), robot.bounded_v_idx).astype(float)) > 0.5] = True
        self._lim = np.flatnonzero(lim)
        self._lim_qpos = m.jnt_qposadr[m.dof_jntid[self._lim]]
        self._lo = m.jnt_range[m.dof_jntid[self._lim], 0].copy()
        self._hi = m.jnt_range[m.dof_jntid[self._lim], 1].copy()
        self._cmd = np.zeros(nv)  # the held command (MuJoCo order)
        self._ref, self._z, self._a = np.zeros(nv), np.zeros(nv), np.zeros(nv)
        self._Ma = np.zeros(nv)
        self._q, self._qd = np.zeros(robot.nq), np.zeros(nv)
        self._n = 0  # commands so far: t = n dt exactly

        self.data.qpos[:] = jm.qpos(q0)
        self.data.qvel[:] = 0.0
        mujoco.mj_forward(m, self.data)

    # --- the driver protocol -----------------------------------------------------------
    def read_state(self) -> tuple[float, np.ndarray, np.ndarray]:
        """Robot time (MuJoCo's ``data.time``), q and qd (Pinocchio's order; copies).

        q is clamped into the position limits (see :attr:`limit_penetration`)."""
        jm = self.joint_map
        q = jm.q(self.data.qpos, out=self._q)
        clamp(q, q, self.robot.q_lim)
        return float(self.data.time), q.copy(), jm.v(self.data.qvel, out=self._qd).copy()

    def command(self, qd: np.ndarray) -> None:
        """Hold ``qd`` (nv, Pinocchio's order) for one control period: ``substeps``
        physics steps of the velocity controller.

        Raises
        ------
        InvalidRobotInputError
            ``qd`` not nv finite numbers; nothing changed.
        DriverError
            The simulation diverged (non-finite state).
        """
        qd = check_vector(qd, self.robot.nv, "qd")
        self.joint_map.qvel(qd, out=self._cmd)
        self._advance()

    def stop(self) -> None:
        """Command zero velocity until every ``|qd| < 1e-3`` rad/s, at most
        ``stop_time`` of robot time (whole control periods)."""
        self._cmd[:] = 0.0
        for _ in range(max(1, math.ceil(self.stop_time / self.dt - 1e-9))):
            if float(np.max(np.abs(self.data.qvel), initial=0.0)) < 1e-3:
                return
            self._advance()

    # --- the plant -------------------------------------------------------------------
    def _advance(self) -> None:
        """One control period; the clock set to ``n dt`` (no rounding drift)."""
        for _ in range(self.substeps):
            self._physics_step()
        self._n += 1
        self.data.time = self._n * self.dt
        if not (np.isfinite(self.data.qpos).all() and np.isfinite(self.data.qvel).all()):
            raise DriverError(f"{self.robot.config.name}: the MuJoCo simulation diverged "
                              f"at t = {self.data.time:.4f} s")

    def _physics_step(self) -> None:
        """The controller on this step's state, then the step."""
        mj, m, d = self._mj, self.model, self.data
        mj.mj_step1(m, d)  # kinematics, M, qfrc_bias of this state
        v, ref, z, a = d.qvel, self._ref, self._z, self._a
        ref[:] = self._cmd
        if self._lim.size:  # no motion toward a limit within the margin
            q = d.qpos[self._lim_qpos]
            k, mg, i = self.limit_gain, self.limit_margin, self._lim
            ref[i] = np.minimum(ref[i], k * (self._hi - mg - q))  # < 0: back out
            ref[i] = np.maximum(ref[i], -k * (q - self._lo - mg))
            worst = max(float(np.max(self._lo - q)), float(np.max(q - self._hi)))
            if worst > self.limit_penetration:
                self.limit_penetration = worst
        np.multiply(z, self.ki, out=a)
        a -= self.kv * v
        mj.mj_mulM(m, d, self._Ma, a)
        tau = d.qfrc_applied
        np.add(d.qfrc_bias, self._Ma, out=tau)
        free = np.abs(tau) < self._tau_max  # integral frozen on a saturated joint
        np.clip(tau, -self._tau_max, self._tau_max, out=tau)
        z += np.where(free, (ref - v) * self.physics_dt, 0.0)
        mj.mj_step2(m, d)

    @property
    def t(self) -> float:
        """Robot time, s."""
        return float(self.data.time)
