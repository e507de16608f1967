"""A robot arm as the plant: the QP resolver realises the commanded body twist.

Each tick the loop calls :meth:`ArmPlant.sense` (forward kinematics, the camera pose
and, in eye-to-hand set-ups, the pose of the patch carried by the arm), then
:meth:`ArmPlant.apply` (the resolver on the same kinematics, then the limit-safe
integrator).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from armservo.errors import JointLimitError
from armservo.robot import ResolverResult, Robot, VelocityResolver, integrate
from armservo.robot.resolver import ACTIVE_TOLERANCE

__all__ = ["ArmPlant"]


class ArmPlant:
    """An arm whose controlled frame follows body twists through a QP.

    Parameters
    ----------
    robot : Robot
    q0 : numpy.ndarray
        Initial configuration (within limits).
    resolver : VelocityResolver
        Resolves twists of the controlled frame (the camera, or the patch frame).
    patch_frame_id : int, optional
        Eye-to-hand: the robot frame that carries the feature patch; the loop then sees
        the points ``patch_points`` (in that frame) moved by the arm.
    patch_points : numpy.ndarray, shape (N, 3), optional
        Feature points in the frame ``patch_frame_id``.
    external_camera : callable, optional
        Eye-to-hand: ``t -> T_world_camera`` of a camera not on the arm (fixed or
        moving on a scripted path).
    """

    def __init__(self, robot: Robot, q0: np.ndarray, resolver: VelocityResolver,
                 patch_frame_id: int | None = None, patch_points: np.ndarray | None = None,
                 external_camera=None):
        if robot.limit_violation(q0) > 0.0:
            raise JointLimitError(f"initial configuration outside the joint limits: {q0}")
        self.robot = robot
        self.q = np.array(q0, dtype=float)
        self.resolver = resolver
        self.patch_frame_id = patch_frame_id
        self.patch_points = None if patch_points is None else np.asarray(patch_points, float)
        self.external_camera = external_camera
        self._points = None if patch_points is None else np.empty_like(self.patch_points)
        self._T_wc = pin.SE3.Identity()
        self._res = ResolverResult.empty(robot.nv)
        self.qd = np.zeros(robot.nv)
        self._fk_done = False

    def sense(self, t: float) -> tuple[pin.SE3, np.ndarray | None]:
        """Forward kinematics at the current q; the camera pose and the moving points."""
        self.robot.forward(self.q)
        self._fk_done = True
        if self.external_camera is None:
            self._T_wc = self.robot.frame_pose(self.robot.camera_frame_id)
        else:
            self._T_wc = self.external_camera(t)
        if self.patch_frame_id is None:
            return self._T_wc, None
        T = self.robot.frame_pose(self.patch_frame_id)
        np.matmul(self.patch_points, T.rotation.T, out=self._points)
        self._points += T.translation
        return self._T_wc, self._points

    def camera_pose(self) -> pin.SE3:
        """The camera pose at the last :meth:`sense`."""
        return self._T_wc

    def patch_pose(self) -> pin.SE3 | None:
        """Pose of the frame carrying the patch (eye-to-hand), at the last :meth:`sense`."""
        return None if self.patch_frame_id is None else self.robot.frame_pose(self.patch_frame_id)

    def apply(self, twist: np.ndarray, dt: float) -> dict[str, np.ndarray | float]:
        """Resolve ``twist`` (body twist of the controlled frame), integrate one step."""
        extra = {}
        if self.patch_frame_id is not None:  # the patch pose at the sensed q, for the replay
            extra["patch_pose"] = pin.SE3ToXYZQUAT(self.robot.data.oMf[self.patch_frame_id])
        res = self.resolver.solve(self.q, twist, forward=not self._fk_done, out=self._res)
        self._fk_done = False
        self.qd[:] = res.qd
        integrate(self.robot, self.q, res.qd, dt, out=self.q)
        qd, lb, ub = res.qd.tolist(), res.lb.tolist(), res.ub.tolist()
        active = sum(1 for x, lo, hi in zip(qd, lb, ub, strict=True)
                     if x <= lo + ACTIVE_TOLERANCE or x >= hi - ACTIVE_TOLERANCE)
        return {"q": self.q, "qd": res.qd, "achieved_twist": res.achieved_twist,
                "joint_limit_violation": self.robot.limit_violation(self.q),
                "active_bounds": float(active), **extra}

    def stop(self) -> None:
        """Zero the joint velocity: the arm stands still."""
        self.qd[:] = 0.0

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """Joint signals logged every tick."""
        nq, nv = self.robot.nq, self.robot.nv
        shapes = {"q": (nq,), "qd": (nv,), "achieved_twist": (6,), "joint_limit_violation": (),
                  "active_bounds": ()}
        if self.patch_frame_id is not None:
            shapes["patch_pose"] = (7,)
        return shapes
