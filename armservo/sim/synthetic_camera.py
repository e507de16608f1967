"""A synthetic camera on an arm: fixed world points seen from the robot's camera frame.

It stands in for the user's camera and detector in a loop around :class:`armservo.Servo`
(and in tests): ``pixels(q)`` is the pinhole view (2-3), (2-6) of the target from the
camera frame at ``q``, then of the vanishing points of fixed world directions
(``p_v = A R^T d``, the points at infinity of Chapters 6 and 7). It keeps its own copy
of the robot model, so the servo's model is never disturbed.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from armservo.errors import ConfigError
from armservo.geometry.checks import as_points
from armservo.sim.scene import points_in_frame, square_patch
from armservo.sim.truth import project_pinhole

__all__ = ["SyntheticCamera"]


class SyntheticCamera:
    """The robot's camera looking at fixed world points.

    Parameters
    ----------
    robot : Robot
        The arm; its camera frame and intrinsics ``A`` (the config's camera) are used.
    points_world : array_like, shape (N, 3)
        The target's feature points in the world frame, m.
    directions_world : array_like, shape (M, 3), optional
        World directions whose vanishing points follow the features.

    Raises
    ------
    InvalidMeasurementError
        Points or directions not (N, 3) finite numbers.
    """

    def __init__(self, robot, points_world, directions_world=None):
        from armservo.robot import Robot

        self.points = as_points(points_world, 3, "points_world").copy()
        self.directions = np.zeros((0, 3)) if directions_world is None else \
            as_points(directions_world, 3, "directions_world").copy()
        self.robot = Robot.from_config(robot.config)  # its own model and data
        self.A = np.array(robot.config.camera.A, dtype=float)

    @classmethod
    def facing(cls, robot, q: np.ndarray, depth: float = 0.4, half_side: float = 0.05,
               directions=None) -> SyntheticCamera:
        """A square target (3-47) of ``half_side`` facing the camera at ``q``, ``depth`` m
        along its optical axis (its plane's normal in that camera frame is ``(0, 0, 1)``),
        and the vanishing points of ``directions`` (M, 3), given in that camera frame.

        Raises
        ------
        ConfigError
            ``depth`` or ``half_side`` not a number > 0.
        """
        for name, x in (("depth", depth), ("half_side", half_side)):
            if not (isinstance(x, int | float) and np.isfinite(x) and x > 0):
                raise ConfigError(f"{name} must be a number > 0, got {x!r}")
        robot.forward(q)
        T = robot.camera_pose()  # world <- camera
        pts = square_patch(half_side).points + [0.0, 0.0, float(depth)]
        D = None if directions is None else \
            as_points(directions, 3, "directions") @ T.rotation.T
        return cls(robot, points_in_frame(T, pts), D)

    def camera_pose(self, q: np.ndarray) -> pin.SE3:
        """World pose of the camera frame at ``q``."""
        self.robot.forward(q)
        return self.robot.camera_pose()

    def pixels(self, q: np.ndarray) -> np.ndarray:
        """The target's pixels (N, 2) seen at ``q``, then the M vanishing points; NaN rows
        for points (directions) not in front of the camera (a measurement the servo
        rejects).

        Raises
        ------
        InvalidRobotInputError
            ``q`` not nq finite numbers.
        """
        T = self.camera_pose(q)
        X = np.vstack((points_in_frame(T.inverse(), self.points), self.directions @ T.rotation))
        behind = ~(X[:, 2] > 1e-9)
        X[behind, 2] = 1.0
        p = project_pinhole(self.A, X)
        p[behind] = np.nan
        return p
