"""A driver for a Franka FR3 (or a libfranka-speaking simulator) through franky.

Each :meth:`FrankyDriver.command` replaces franky's running joint velocity motion by one
towards the new velocity (franky's Ruckig generator, so the sent commands stay within
the acceleration and jerk limits set on the robot) and waits until the ROBOT's clock has
advanced by ``dt``. The kinematics and position/velocity limits come from the URDF that
libfranka serves (``Robot.model_urdf``), not from franky's defaults; the acceleration and
jerk limits set on franky are the FR3 datasheet's (:data:`FR3_ACCELERATION_LIMIT`,
:data:`FR3_JERK_LIMIT`) capped by franky's maxima, and the model a servo plans with gets
a fraction (``headroom``) of them, so that franky's generator can follow its commands.
A lost connection (no state for ``timeout`` s of wall time, or libfranka's network error)
is a :class:`~armservo.drivers.base.DriverError`.
"""

from __future__ import annotations

import functools
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio

from armservo.drivers.base import DriverError
from armservo.errors import ConfigError
from armservo.robot import Robot
from armservo.robot.config import CameraMount, CameraSpec, RobotConfig
from armservo.robot.inputs import check_dt, check_vector

__all__ = ["FR3_ACCELERATION_LIMIT", "FR3_HOME", "FR3_JERK_LIMIT", "FrankyDriver",
           "fr3_robot_from_urdf", "robot_from_urdf_text"]

# Franka's FR3 datasheet: per-joint limits of the commanded motion
FR3_ACCELERATION_LIMIT = np.full(7, 10.0)  # rad/s^2
FR3_JERK_LIMIT = np.full(7, 5000.0)  # rad/s^3
# The Panda's home (robots/panda.toml): hand down, within the FR3's joint limits
FR3_HOME = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
# robots/panda.toml's camera: 5 cm in front of the hand axis, turned by 90 deg about z
FR3_CAMERA_MOUNT = CameraMount(
    parent_frame="link8",  # the flange of the served URDF (no hand)
    placement=pinocchio.SE3(pinocchio.rpy.rpyToMatrix(np.array([0.0, 0.0, np.pi / 2])),
                            np.array([0.05, 0.0, 0.04])),
)
FR3_CAMERA = CameraSpec(
    model="pinhole",
    A=np.array([[615.0, 0.0, 320.0], [0.0, 615.0, 240.0], [0.0, 0.0, 1.0]]),
    resolution=(640, 480),
)

_URDF_DIR: Path | None = None  # one folder per process for the served URDFs


def robot_from_urdf_text(urdf: str, name: str, end_effector_frame: str, home: np.ndarray,
                         camera_mount: CameraMount, camera: CameraSpec,
                         **config: Any) -> Robot:
    """An armservo :class:`~armservo.robot.Robot` from a URDF given as text.

    The text is written to a file in a per-process temporary folder (named by its
    hash, so the same text is parsed once) and loaded as a ``source = "urdf"`` config.

    Parameters
    ----------
    urdf : str
        The URDF (XML) text.
    name, end_effector_frame, home, camera_mount, camera
        See :class:`~armservo.robot.specs.RobotConfig`.
    **config
        Further :class:`~armservo.robot.specs.RobotConfig` fields.

    Returns
    -------
    Robot

    Raises
    ------
    ConfigError, UnknownFrameError, JointLimitError, SingularConfigurationError
        See :meth:`Robot.from_config`.
    """
    global _URDF_DIR
    if _URDF_DIR is None:
        _URDF_DIR = Path(tempfile.mkdtemp(prefix="armservo-urdf-"))
    import hashlib

    path = _URDF_DIR / f"{name}-{hashlib.sha1(urdf.encode()).hexdigest()[:12]}.urdf"
    if not path.is_file():
        path.write_text(urdf)
    cfg = RobotConfig(name=name, source="urdf", erd_name=None, urdf=path, package_dirs=(),
                      locked_joints=(), end_effector_frame=end_effector_frame,
                      home=np.asarray(home, dtype=float), camera_mount=camera_mount,
                      camera=camera, **config)
    return Robot.from_config(cfg)


def fr3_robot_from_urdf(urdf: str, acceleration_limits: np.ndarray | None = None,
                        jerk_limits: np.ndarray | None = None) -> Robot:
    """The FR3 from the URDF libfranka serves.

    Flange ``link8`` is the end effector, the camera of ``robots/panda.toml`` sits on it,
    :data:`FR3_HOME` is home; position and velocity limits are the URDF's.

    Parameters
    ----------
    urdf : str
        The URDF text (``franky.Robot.model_urdf``).
    acceleration_limits, jerk_limits : numpy.ndarray or None
        Per-joint limits (7) of the resolver; default :data:`FR3_ACCELERATION_LIMIT` and
        :data:`FR3_JERK_LIMIT`.

    Returns
    -------
    Robot
    """
    acc = FR3_ACCELERATION_LIMIT if acceleration_limits is None else acceleration_limits
    jerk = FR3_JERK_LIMIT if jerk_limits is None else jerk_limits
    return robot_from_urdf_text(
        urdf, "fr3", "link8", FR3_HOME, FR3_CAMERA_MOUNT, FR3_CAMERA,
        acceleration_limits=tuple(float(a) for a in acc),
        jerk_limits=tuple(float(j) for j in jerk),
        dynamics_limits_source="Franka FR3 datasheet, capped by franky's per-joint maxima")


def _keeps_scheduling(method):
    """Run ``method`` and give the calling thread back its scheduling policy and priority.

    libfranka raises the thread that drives a motion to ``SCHED_FIFO`` 99 wherever it is
    allowed to (as root, or with ``RLIMIT_RTPRIO``), even with ``RealtimeConfig.Ignore``.
    A Python thread left at that priority, and every process it starts afterwards, then
    starves the others: a busy real-time child (a browser, a renderer) never yields the
    CPU again. franky's own control thread keeps its priority."""

    @functools.wraps(method)
    def kept(*args, **kwargs):
        policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
        try:
            return method(*args, **kwargs)
        finally:
            if (os.sched_getscheduler(0), os.sched_getparam(0)) != (policy, param):
                os.sched_setscheduler(0, policy, param)

    return kept


class FrankyDriver:
    """A Franka arm under franky's joint velocity control.

    Parameters
    ----------
    host : str
        The robot's (FCI) address.
    robot : Robot or None
        The robot model; None builds it from the URDF the robot serves
        (:func:`fr3_robot_from_urdf`), with ``headroom`` times franky's acceleration and
        jerk limits.
    dt : float
        Control period, s of robot time (a multiple of franky's 1 ms).
    hold : float
        Robot time, s, a command is held when no new one follows; then franky ramps the
        velocity to zero within the limits (a watchdog for a stalled caller).
    timeout : float
        Wall time, s, without the robot clock advancing that counts as a lost
        connection.
    realtime : bool
        Require a realtime kernel (libfranka's ``RealtimeConfig.Enforce``).
    record : bool
        Log every control signal franky sends, ``(robot time s, dq)``, in
        :attr:`sent` (costs a Python callback per 1 ms tick).
    headroom : float
        In (0, 1]: the built model's acceleration and jerk limits (what a servo plans
        within) over franky's. franky's generator synchronizes the joints and restarts
        with every command; with room above the servo's limits it follows the commands
        within a few ms instead of lagging them by tens.

    Attributes
    ----------
    acceleration_limit, jerk_limit : numpy.ndarray
        franky's limits of the sent commands: :data:`FR3_ACCELERATION_LIMIT` and
        :data:`FR3_JERK_LIMIT` capped by franky's per-joint maxima.
    sent : list of (float, numpy.ndarray)
        With ``record``: every control signal sent, ``(robot time s, dq)``.

    Raises
    ------
    DriverError
        The robot cannot be reached.
    ConfigError
        ``headroom`` outside (0, 1], or a model without 7 joints.

    Notes
    -----
    Once the connection is lost (a :class:`DriverError` saying so), every later call
    raises it again: franky needs a new ``Robot``, so make a new driver.
    """

    @_keeps_scheduling
    def __init__(self, host: str, robot: Robot | None = None, dt: float = 1e-3,
                 hold: float = 0.1, timeout: float = 2.0, realtime: bool = False,
                 record: bool = False, headroom: float = 0.5) -> None:
        import franky

        if not (isinstance(headroom, int | float) and 0.0 < headroom <= 1.0):
            raise ConfigError(f"headroom must be in (0, 1], got {headroom!r}")

        self._franky = franky
        # franky's own, and what it passes through from libfranka's sockets ("Net
        # Exception" once the server is gone)
        self._errors: tuple[type[BaseException], ...] = (franky.Exception, RuntimeError)
        self.dt = check_dt(dt)
        self._hold = franky.Duration(max(1, round(hold * 1000)))
        self._timeout = float(timeout)
        rt = franky.RealtimeConfig.Enforce if realtime else franky.RealtimeConfig.Ignore
        try:
            self._arm = franky.Robot(host, realtime_config=rt)
            urdf = self._arm.model_urdf
            self._arm.recover_from_errors()
            # franky's Ruckig limits: the datasheet's, capped by franky's maxima (joint 2
            # allows 7.5 rad/s^2 and 3750 rad/s^3 only)
            acc = self._arm.joint_acceleration_limit
            jerk = self._arm.joint_jerk_limit
            self.acceleration_limit = np.minimum(FR3_ACCELERATION_LIMIT, np.asarray(acc.max))
            self.jerk_limit = np.minimum(FR3_JERK_LIMIT, np.asarray(jerk.max))
            acc.set(self.acceleration_limit)
            jerk.set(self.jerk_limit)
        except self._errors as exc:
            raise DriverError(f"cannot connect to the robot at {host}: {exc}") from exc
        self.host = host
        self.urdf = urdf
        self.robot = (fr3_robot_from_urdf(urdf, headroom * self.acceleration_limit,
                                          headroom * self.jerk_limit)
                      if robot is None else robot)
        if self.robot.nv != 7:
            raise ConfigError(f"a Franka arm has 7 joints, the model {self.robot.nv}")
        self.record = record
        self.sent: list[tuple[float, np.ndarray]] = []
        self._t_next: float | None = None  # robot time the current command ends
        self._dead: DriverError | None = None  # set once the connection is lost

    # --- state -----------------------------------------------------------------------
    def _state(self) -> Any:
        if self._dead is not None:
            raise self._dead
        try:
            return self._arm.state
        except self._errors as exc:
            raise self._lost(exc) from exc

    def _lost(self, why: BaseException | str) -> DriverError:
        """The lost-connection error; every later call raises it again (franky needs a
        new ``Robot``: make a new driver)."""
        self._dead = DriverError(f"lost the connection to the robot at {self.host}: {why}")
        return self._dead

    @_keeps_scheduling
    def read_state(self) -> tuple[float, np.ndarray, np.ndarray]:
        """Robot time (s), measured q and dq (copies)."""
        s = self._state()
        return s.time.to_sec(), np.array(s.q, dtype=float), np.array(s.dq, dtype=float)

    @property
    def t(self) -> float:
        """Robot time, s."""
        return self._state().time.to_sec()

    # --- commands --------------------------------------------------------------------
    def _log(self, state: Any, _step: Any, _rel: Any, _abs: Any, signal: Any) -> None:
        self.sent.append((state.time.to_sec(), np.array(signal.dq)))

    def _move(self, motion: Any) -> None:
        if self._dead is not None:
            raise self._dead
        if self.record:
            motion.register_callback(self._log)
        try:
            self._arm.move(motion, asynchronous=True)
        except self._errors as exc:
            raise self._raise_motion(exc) from exc

    def _raise_motion(self, exc: BaseException) -> DriverError:
        text = str(exc)
        if isinstance(exc, self._franky.NetworkException) or "UDP" in text \
                or "Net" in text or "onnection" in text:
            return self._lost(exc)
        return DriverError(f"the robot at {self.host} refused the motion: {exc}")

    def _wait_until(self, t_end: float, done: Callable[[Any], bool] | None = None) -> Any:
        """Poll until robot time >= ``t_end`` (or ``done(state)``); the robot clock
        stalling for ``timeout`` s of wall time is a lost connection."""
        last_t, last_wall = -1.0, time.monotonic()
        while True:
            s = self._state()
            t = s.time.to_sec()
            if t >= t_end or (done is not None and done(s)):
                return s
            if t != last_t:
                last_t, last_wall = t, time.monotonic()
            elif time.monotonic() - last_wall > self._timeout:
                raise self._lost(f"its clock stopped at t = {t:.3f} s for {self._timeout} s"
                                 " of wall time")
            self._check_motion()
            time.sleep(2e-4)  # a polling interval, not the loop's clock

    def _check_motion(self) -> None:
        """Raise what franky's motion thread raised (not a preemption by our stop)."""
        try:
            self._arm.poll_motion()
        except self._errors as exc:
            if "preempted" not in str(exc):
                raise self._raise_motion(exc) from exc

    @_keeps_scheduling
    def command(self, qd: np.ndarray) -> None:
        """Send the velocity reference ``qd`` (7, rad/s) and wait until the robot clock
        advanced by ``dt``.

        Raises
        ------
        InvalidRobotInputError
            ``qd`` not 7 finite numbers; nothing was sent.
        DriverError
            The connection is lost, or the robot refused the motion.
        """
        qd = check_vector(qd, self.robot.nv, "qd")
        f = self._franky
        # hold qd, and ramp to rest if no command follows within `hold`
        motion = f.JointVelocityWaypointMotion([
            f.JointVelocityWaypoint(qd, hold_target_duration=self._hold),
            f.JointVelocityWaypoint(np.zeros(7)),
        ])
        t_now = self.t
        if self._t_next is None or self._t_next < t_now - self.dt:
            self._t_next = t_now  # a first command, or a caller slower than the robot
        self._move(motion)
        self._t_next += self.dt
        self._wait_until(self._t_next)

    def _join(self, t_end: float) -> None:
        """Wait until franky's motion has finished (or robot time ``t_end``); the robot
        clock stalling for ``timeout`` s of wall time is a lost connection."""
        last_t, last_wall = -1.0, time.monotonic()
        while True:
            try:
                if self._arm.join_motion(timeout=0.02):
                    break
            except self._errors as exc:
                if "preempted" in str(exc):  # our own stop replaced it
                    break
                raise self._raise_motion(exc) from exc
            t = self.t
            if t >= t_end:
                break
            if t != last_t:
                last_t, last_wall = t, time.monotonic()
            elif time.monotonic() - last_wall > self._timeout:
                raise self._lost(f"its clock stopped at t = {t:.3f} s for {self._timeout} s"
                                 " of wall time")
        self._t_next = None

    @_keeps_scheduling
    def stop(self, max_time: float = 2.0) -> None:
        """A controlled stop: franky's acceleration- and jerk-limited ramp to zero
        velocity; returns when it has finished or ``max_time`` s of robot time passed.

        Raises
        ------
        DriverError
            The connection is lost.
        """
        # a velocity motion to rest, as the commands are (franky's JointVelocityStopMotion
        # can step the acceleration: jerk up to 1.4x the set limit was seen)
        f = self._franky
        self._move(f.JointVelocityWaypointMotion([f.JointVelocityWaypoint(np.zeros(7))]))
        self._join(self.t + max_time)

    @_keeps_scheduling
    def move_to(self, q: np.ndarray, speed: float = 0.3, settle: float = 1.0,
                settle_speed: float = 0.01) -> None:
        """Move to the configuration ``q`` with franky's joint position motion (a setup
        move, not servoing: nothing is recorded); returns when it has finished and every
        joint is slower than ``settle_speed`` rad/s, or ``settle`` s of robot time later.

        Parameters
        ----------
        q : numpy.ndarray
            Target configuration (7), within the position limits.
        speed : float
            franky's relative dynamics factor in (0, 1].
        settle, settle_speed : float
            Robot time, s, and joint speed, rad/s, of the settling wait.

        Raises
        ------
        InvalidRobotInputError
            ``q`` not 7 finite numbers.
        DriverError
            The connection is lost, or the robot refused the motion.
        """
        q = check_vector(q, self.robot.nq, "q")
        f = self._franky
        try:
            self._arm.move(f.JointMotion(q, relative_dynamics_factor=float(speed)),
                           asynchronous=True)
        except self._errors as exc:
            raise self._raise_motion(exc) from exc
        self._join(np.inf)
        # the motion ends on franky's side; let the arm settle (at most `settle` s)
        self._wait_until(self.t + settle,
                         done=lambda s: float(np.max(np.abs(s.dq))) < settle_speed)
