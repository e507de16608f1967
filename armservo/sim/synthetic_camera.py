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

from armservo.errors import ArmservoError, ConfigError
from armservo.geometry.checks import as_points
from armservo.sim.scene import points_in_frame, square_patch
from armservo.sim.truth import project_pinhole

__all__ = ["SyntheticCamera"]


class SyntheticCamera:
    """The robot's camera looking at fixed world points (camera in hand), or a fixed
    camera looking at points on a robot frame (:meth:`watching`, camera to hand).

    Parameters
    ----------
    robot : Robot
        The arm; its camera frame and intrinsics ``A`` (the config's camera) are used.
    points_world : array_like, shape (N, 3)
        The target's feature points in the world frame, m.
    directions_world : array_like, shape (M, 3), optional
        World directions whose vanishing points follow the features.
    sensor : camera, optional
        What images the points: a camera with ``project(points, check_bounds)``, e.g. a
        :class:`~armservo.geometry.catadioptric.CatadioptricCamera`; default the pinhole
        of the robot config's ``A``.

    Raises
    ------
    InvalidMeasurementError
        Points or directions not (N, 3) finite numbers.
    """

    def __init__(self, robot, points_world, directions_world=None, sensor=None):
        from armservo.robot import Robot

        self.points = as_points(points_world, 3, "points_world").copy()
        self.directions = np.zeros((0, 3)) if directions_world is None else \
            as_points(directions_world, 3, "directions_world").copy()
        self.robot = Robot.from_config(robot.config)  # its own model and data
        self.A = np.array(robot.config.camera.A, dtype=float)
        self.sensor = sensor
        self.T_wc: pin.SE3 | None = None  # a fixed camera's pose (None: the robot's camera)
        self.points_frame: int | None = None  # the points' robot frame (None: the world)

    @classmethod
    def facing(cls, robot, q: np.ndarray, depth: float = 0.4, half_side: float = 0.05,
               directions=None, sensor=None) -> SyntheticCamera:
        """A square target (3-47) of ``half_side`` facing the camera at ``q``, ``depth`` m
        along its optical axis (its plane's normal in that camera frame is ``(0, 0, 1)``),
        and the vanishing points of ``directions`` (M, 3), given in that camera frame,
        imaged by ``sensor`` (default the config's pinhole).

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
        return cls(robot, points_in_frame(T, pts), D, sensor)

    @classmethod
    def watching(cls, robot, q: np.ndarray, frame: str, depth: float = 0.5,
                 half_side: float = 0.05) -> SyntheticCamera:
        """A fixed camera facing a square patch (3-47) of ``half_side`` in the x-y plane
        of the robot frame ``frame``, ``depth`` m along that frame's z axis at ``q``
        (Section 3.4; the patch's normal in the camera frame is ``(0, 0, 1)``).

        Raises
        ------
        ConfigError
            ``depth`` or ``half_side`` not a number > 0.
        UnknownFrameError
            No such frame in the robot's model.
        """
        for name, x in (("depth", depth), ("half_side", half_side)):
            if not (isinstance(x, int | float) and np.isfinite(x) and x > 0):
                raise ConfigError(f"{name} must be a number > 0, got {x!r}")
        cam = cls(robot, square_patch(half_side).points)
        cam.points_frame = cam.robot.frame_id(frame)
        cam.robot.forward(q)
        T_wf = cam.robot.frame_pose(cam.points_frame)
        cam.T_wc = T_wf * pin.SE3(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, float(depth)]))
        return cam

    def camera_pose(self, q: np.ndarray) -> pin.SE3:
        """World pose of the camera frame at ``q`` (the robot's camera, or fixed)."""
        self.robot.forward(q)
        return self.robot.camera_pose() if self.T_wc is None else self.T_wc

    def rotation_to(self, q: np.ndarray) -> np.ndarray:
        """The orientation of the points' frame relative to the camera at ``q``: Section
        3.4's ``R*`` when ``q`` is the reference."""
        T = self.camera_pose(q)
        R = np.eye(3) if self.points_frame is None else \
            self.robot.frame_pose(self.points_frame).rotation
        return T.rotation.T @ R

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
        if self.points_frame is not None:  # on the robot: T_cw T_wf s
            T = T.inverse() * self.robot.frame_pose(self.points_frame)
            X = points_in_frame(T, self.points)
        else:
            X = np.vstack((points_in_frame(T.inverse(), self.points),
                           self.directions @ T.rotation))
        if self.sensor is not None:
            try:
                return self.sensor.project(X, check_bounds=False)
            except ArmservoError:  # a ray the sensor cannot image
                return np.full((len(X), 2), np.nan)
        behind = ~(X[:, 2] > 1e-9)
        X[behind, 2] = 1.0
        p = project_pinhole(self.A, X)
        p[behind] = np.nan
        return p
