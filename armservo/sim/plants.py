"""Plants: what realises the commanded body twist of the controlled frame, and what the
camera then sees.

A plant is a *body* (the controlled frame: a free-flying rigid body, or a frame of a
robot arm moved through the QP resolver), a *camera mount* (on the body, fixed in the
world, or on a scripted path) and the feature geometry: points fixed in the world,
points carried by the body (a patch) and directions (points at infinity).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import pinocchio as pin

from armservo.robot import Robot, VelocityResolver, integrate
from armservo.robot.inputs import check_start
from armservo.robot.qp_kernels import ramp_in

__all__ = ["Body", "FreeBody", "ArmBody", "CameraMount", "Plant", "ServoPlant", "ramp_share",
           "command_signals",
           "stop_ratios",
           "STOP_LIMIT_S"]

STOP_LIMIT_S = 5.0  # s of robot time a controlled stop may take at most


class Body(Protocol):
    """The controlled frame."""

    def forward(self) -> None:
        """Compute the kinematics of the current state."""

    def pose(self) -> pin.SE3:
        """World pose of the controlled frame (after :meth:`forward`)."""

    def state(self) -> dict[str, np.ndarray | float]:
        """State signals of this tick (an arm's q)."""

    def apply(self, twist: np.ndarray, dt: float) -> dict[str, np.ndarray | float]:
        """Realise a body twist for one step; return the step's command signals."""

    def idle(self) -> dict[str, np.ndarray | float]:
        """Command signals of a tick that applies nothing."""

    def stop(self) -> None:
        """Stop moving."""

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """Shapes of the signals of :meth:`state` and :meth:`apply`."""


class FreeBody:
    """A frame whose body twist is realised exactly: ``T <- T exp(xi dt)`` on SE(3), the
    dissertation's unconstrained setting.

    Parameters
    ----------
    T0 : pinocchio.SE3
        Initial world pose.
    """

    def __init__(self, T0: pin.SE3):
        self.T = pin.SE3(T0)

    def forward(self) -> None:
        """Nothing to compute."""

    def pose(self) -> pin.SE3:
        """Current world pose."""
        return self.T

    def apply(self, twist: np.ndarray, dt: float) -> dict[str, np.ndarray | float]:
        """Integrate the body twist ``(v, w)`` exactly over ``dt`` (zero-order hold)."""
        self.T = self.T * pin.exp6(pin.Motion(np.asarray(twist, dtype=float) * dt))
        return {}

    def stop(self) -> None:
        """No velocity state."""

    def state(self) -> dict[str, np.ndarray | float]:
        """No extra signals."""
        return {}

    def idle(self) -> dict[str, np.ndarray | float]:
        """No extra signals."""
        return {}

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """No extra signals."""
        return {}


class ArmBody:
    """A frame of a robot arm, moved by the QP resolver and the limit-safe integrator.

    Parameters
    ----------
    robot : Robot
    frame_id : int
        The controlled frame (the camera frame, or a patch frame).
    q0 : numpy.ndarray
        Initial configuration, within the limits.
    resolver : VelocityResolver
        Built for ``frame_id``.

    Raises
    ------
    JointLimitError
        ``q0`` outside the joint limits.
    """

    def __init__(self, robot: Robot, frame_id: int, q0: np.ndarray, resolver: VelocityResolver):
        self.robot = robot
        self.frame_id = int(frame_id)
        self.q = check_start(robot, q0)
        self.qd = np.zeros(robot.nv)
        self.resolver = resolver

    def forward(self) -> None:
        """Forward kinematics and Jacobians at the current ``q``."""
        self.robot.forward(self.q)

    def pose(self) -> pin.SE3:
        """World pose of the controlled frame."""
        return self.robot.frame_pose(self.frame_id)

    def frame_pose(self, frame_id: int) -> pin.SE3:
        """World pose of another frame of the robot."""
        return self.robot.frame_pose(frame_id)

    def state(self) -> dict[str, np.ndarray | float]:
        """The configuration of this tick and its limit violation (0 inside the limits)."""
        return {"q": self.q.copy(), "joint_limit_violation": self.robot.limit_violation(self.q)}

    def apply(self, twist: np.ndarray, dt: float) -> dict[str, np.ndarray | float]:
        """Resolve ``twist`` on the kinematics of this tick (committed), then
        :meth:`realise` it; return the command of the step."""
        res = self.resolver.solve(self.q, twist, forward=False)
        self.resolver.commit(res.qd)  # the acceleration and jerk limits count from it
        return self.realise(res, dt)

    def realise(self, res, dt: float) -> dict[str, np.ndarray | float]:
        """Integrate the resolved command ``res.qd`` (a
        :class:`~armservo.robot.ResolverResult`, committed) over one step; return the
        command signals of the step."""
        self.qd[:] = res.qd
        integrate(self.robot, self.q, res.qd, dt, out=self.q)
        return command_signals(res)

    def stop(self) -> dict:
        """A controlled stop: with the resolver's dynamics limits, ticks of
        :meth:`VelocityResolver.stop_step` integrated until every joint is at rest (at
        most ``STOP_LIMIT_S`` of robot time), else the velocity zeroed at once.

        Returns
        -------
        dict
            ``ticks``, ``time_s`` (robot time to rest), ``distance_rad`` (largest joint
            travel), ``at_rest`` and, with the dynamics limits, the stop's largest
            acceleration and jerk over their limits (``max_acceleration_ratio``,
            ``max_jerk_ratio``).
        """
        res, dt = self.resolver, self.resolver.dt
        q0, ticks, out = self.q.copy(), 0, {}
        if getattr(res, "dynamics_limits", False):
            cmds = [res.previous_command - res.previous_acceleration * dt,
                    res.previous_command]
            for _ in range(int(STOP_LIMIT_S / dt)):
                qd = res.stop_step(self.q)
                integrate(self.robot, self.q, qd, dt, out=self.q)
                cmds.append(qd)
                if not qd.any():
                    break
            ticks = len(cmds) - 2
            out = stop_ratios(cmds, dt, self.robot)
            at_rest = not res.previous_command.any()
        else:
            if hasattr(res, "reset_motion"):
                res.reset_motion()  # at rest at once
            at_rest = True
        self.qd[:] = 0.0
        travel = float(np.max(np.abs(self.q - q0))) if self.q.size else 0.0
        return {"ticks": ticks, "time_s": ticks * dt, "distance_rad": travel,
                "at_rest": bool(at_rest), **out}

    def idle(self) -> dict[str, np.ndarray | float]:
        """The command signals of a tick that applies nothing (the last one)."""
        return {"qd": np.zeros(self.robot.nv), "achieved_twist": np.zeros(6),
                "active_bounds": 0.0, "singularity_damping": 0.0,
                "below_singular_threshold": 0.0}

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """Joint signals logged every tick."""
        return {"q": (self.robot.nq,), "qd": (self.robot.nv,), "achieved_twist": (6,),
                "joint_limit_violation": (), "active_bounds": (), "singularity_damping": (),
                "below_singular_threshold": ()}


def command_signals(res) -> dict[str, np.ndarray | float]:
    """The logged signals of a resolved command (a
    :class:`~armservo.robot.ResolverResult`)."""
    active = float(np.count_nonzero(res.active_lower | res.active_upper))
    return {"qd": res.qd, "achieved_twist": res.achieved_twist, "active_bounds": active,
            "singularity_damping": res.singularity_damping,
            "below_singular_threshold": float(res.below_threshold)}


def ramp_share(plant) -> float:
    """The share of ``dt`` a law's estimates advance this tick: the ramp-in's scale of its
    resolver (:meth:`VelocityResolver.ramp_scale`; 1 without a resolver)."""
    P = getattr(getattr(getattr(plant, "body", None), "resolver", None), "P", None)
    return 1.0 if P is None else float(ramp_in(P))


def stop_ratios(cmds: list[np.ndarray], dt: float, robot) -> dict[str, float]:
    """The largest joint acceleration and jerk of a stop over their limits.

    Parameters
    ----------
    cmds : list of numpy.ndarray
        The command before the last one sent, the last one, then the stop's commands
        (the first is ``previous_command - previous_acceleration dt``).
    dt : float
        Control period, s.
    robot : Robot
        Its ``a_max`` and ``j_max``.
    """
    acc = np.diff(np.array(cmds), axis=0) / dt
    return {"max_acceleration_ratio": float(np.max(np.abs(acc[1:]) / robot.a_max)),
            "max_jerk_ratio": float(np.max(np.abs(np.diff(acc, axis=0)) / dt / robot.j_max))}


@dataclass(frozen=True)
class CameraMount:
    """Where the camera is: on the controlled body, fixed in the world, or on a path.

    Attributes
    ----------
    on_body : pinocchio.SE3 or None
        Placement of the camera in the controlled frame.
    path : callable or None
        ``t -> T_world_camera`` of a camera not on the body (fixed or scripted).
    """

    on_body: pin.SE3 | None = None
    path: Callable[[float], pin.SE3] | None = None

    @staticmethod
    def fixed(T_world_camera: pin.SE3) -> CameraMount:
        """A camera that does not move."""
        T = pin.SE3(T_world_camera)
        return CameraMount(path=lambda t: T)

    def pose(self, t: float, T_body: pin.SE3) -> pin.SE3:
        """``T_world_camera`` at time ``t`` with the body at ``T_body``."""
        if self.on_body is not None:
            return T_body * self.on_body
        return self.path(t)


class Plant(Protocol):
    """What the loop needs from whatever moves the controlled frame."""

    def sense(self, t: float) -> tuple[pin.SE3, np.ndarray, np.ndarray | None]:
        """Kinematics at ``t``: ``T_world_camera``, the world feature points (N, 3) and the
        world directions (M, 3) or None."""

    def body_pose(self) -> pin.SE3:
        """The controlled frame's pose at the last :meth:`sense`."""

    def state(self) -> dict[str, np.ndarray | float]:
        """State signals of this tick."""

    def apply(self, twist: np.ndarray, dt: float) -> dict[str, np.ndarray | float]:
        """Realise a body twist of the controlled frame for one step; return log signals."""

    def idle(self) -> dict[str, np.ndarray | float]:
        """Command signals of a tick that applies nothing."""

    def stop(self) -> None:
        """Stop moving."""

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """Shapes of the signals of :meth:`state` and :meth:`apply`."""


class ServoPlant:
    """A body, its camera and the feature points (see the module docstring).

    Measurement rows: the body's points, then the world's points, then the directions.

    Parameters
    ----------
    body : FreeBody or ArmBody
    mount : CameraMount
    world_points : numpy.ndarray, shape (N, 3), optional
    body_points : numpy.ndarray, shape (M, 3), optional
        In the controlled frame.
    directions : numpy.ndarray, shape (K, 3), optional
        World directions of vanishing points.
    """

    def __init__(self, body, mount: CameraMount, world_points: np.ndarray | None = None,
                 body_points: np.ndarray | None = None, directions: np.ndarray | None = None):
        self.body = body
        self.mount = mount
        self.world_points = None if world_points is None else np.asarray(world_points, float)
        self.body_points = None if body_points is None else np.asarray(body_points, float)
        self.directions = None if directions is None else np.asarray(directions, float)
        nb = 0 if self.body_points is None else len(self.body_points)
        nw = 0 if self.world_points is None else len(self.world_points)
        self._points = np.empty((nb + nw, 3))
        if nw:
            self._points[nb:] = self.world_points
        self._nb = nb
        self._T_wc = pin.SE3.Identity()
        self._T_body = pin.SE3.Identity()

    @property
    def n_points(self) -> int:
        """Feature points measured (directions not counted)."""
        return self._points.shape[0]

    def sense(self, t: float) -> tuple[pin.SE3, np.ndarray, np.ndarray | None]:
        """Kinematics at ``t``: camera pose, world points, world directions."""
        self.body.forward()
        self._T_body = self.body.pose()
        self._T_wc = self.mount.pose(t, self._T_body)
        if self._nb:
            R, x = self._T_body.rotation, self._T_body.translation
            np.matmul(self.body_points, R.T, out=self._points[:self._nb])
            self._points[:self._nb] += x
        return self._T_wc, self._points, self.directions

    def camera_pose(self) -> pin.SE3:
        """The camera pose at the last :meth:`sense`."""
        return self._T_wc

    def body_pose(self) -> pin.SE3:
        """The controlled frame's pose at the last :meth:`sense`."""
        return self._T_body

    def state(self) -> dict[str, np.ndarray | float]:
        """The body's state signals of this tick."""
        return self.body.state()

    def apply(self, twist: np.ndarray, dt: float) -> dict[str, np.ndarray | float]:
        """Realise the body twist for one step."""
        return self.body.apply(twist, dt)

    def idle(self) -> dict[str, np.ndarray | float]:
        """The command signals of a tick that applies nothing."""
        return self.body.idle()

    def stop(self) -> dict:
        """Stop the body (its record of the stop, or an empty dict)."""
        return self.body.stop() or {}

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """The body's signals."""
        return self.body.log_shapes()

    @property
    def q(self) -> np.ndarray:
        """Joint configuration of an arm body (empty for a free body)."""
        return getattr(self.body, "q", np.zeros(0))

    @property
    def qd(self) -> np.ndarray:
        """Joint velocity of an arm body (empty for a free body)."""
        return getattr(self.body, "qd", np.zeros(0))
