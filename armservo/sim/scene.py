"""Scene objects of the simulations: planar feature patches and rigid poses.

A pose ``(R, x)`` maps coordinates of a patch frame into a camera frame,
``m_bar = R O + x`` (2-2); helpers turn poses into pinocchio ``SE3`` and back.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from armservo.errors import ConfigError, DegenerateFeaturesError, InvalidMeasurementError

__all__ = ["PlanarPatch", "square_patch", "points_in_frame", "look_at",
           "SceneDescription"]


@dataclass(frozen=True)
class PlanarPatch:
    """Coplanar feature points ``O_i`` in the patch frame (z = 0 plane).

    Attributes
    ----------
    points : numpy.ndarray, shape (N, 3)
    name : str
    """

    points: np.ndarray
    name: str = "target"

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
            raise InvalidMeasurementError(f"patch points must be finite (N, 3), got {pts.shape}")
        if pts.shape[0] < 4:
            raise DegenerateFeaturesError(f"a patch needs at least 4 points, got {pts.shape[0]}")
        if np.abs(pts[:, 2]).max() > 1e-12:
            raise InvalidMeasurementError("patch points must lie in the z = 0 plane of the patch")
        object.__setattr__(self, "points", pts)

    @property
    def n(self) -> int:
        """Number of feature points."""
        return self.points.shape[0]


def square_patch(half_side: float, name: str = "target") -> PlanarPatch:
    """The square of (3-47): O1 = (s, s), O2 = (s, -s), O3 = (-s, s), O4 = (-s, -s)."""
    s = float(half_side)
    return PlanarPatch(np.array([[s, s, 0.0], [s, -s, 0.0], [-s, s, 0.0], [-s, -s, 0.0]]), name)



def points_in_frame(T_frame_world: pin.SE3, points_world: np.ndarray,
                    out: np.ndarray | None = None) -> np.ndarray:
    """Coordinates in a frame of points given in the world: ``R p + x`` row-wise."""
    R = T_frame_world.rotation
    x = T_frame_world.translation
    res = np.matmul(points_world, R.T, out=out)
    res += x
    return res


def look_at(eye, target, up=(0.0, 0.0, 1.0), roll: float = 0.0) -> pin.SE3:
    """``T_world_camera`` of a camera at ``eye`` whose optical axis (z) points at
    ``target``, its image up along ``up`` (x = z x up, y = z x x), turned by ``roll``
    (rad) about the optical axis.

    Raises
    ------
    ConfigError
        If the optical axis is parallel to ``up``.
    """
    eye, target, up = (np.asarray(a, dtype=float) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ConfigError("look_at: the optical axis is parallel to 'up'; give another up")
    x /= np.linalg.norm(x)
    R = np.column_stack((x, np.cross(z, x), z))
    c, s = np.cos(roll), np.sin(roll)
    return pin.SE3(R @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), eye)


@dataclass
class SceneDescription:
    """What the viewer draws.

    Attributes
    ----------
    robot : Robot or None
    camera : camera model of the measuring camera
    controlled : str
        ``"camera"`` or ``"patch"``.
    world_points, body_points : numpy.ndarray or None
    target_pose : pinocchio.SE3
        Pose of the world target (camera-in-hand) or of the patch at the start.
    reference_pose : pinocchio.SE3
        The controlled frame's reference pose.
    desired_poses, desired_times : numpy.ndarray
        Desired poses of the controlled frame (K, 7) and their times.
    fixed_camera_pose : pinocchio.SE3 or None
        The measuring camera when it is not on the body (at t = 0).
    teaching_camera : tuple or None
        ``(camera, pose)`` of a separate camera that filmed the desired images.
    """

    robot: object | None
    camera: object
    controlled: str
    world_points: np.ndarray | None
    body_points: np.ndarray | None
    target_pose: pin.SE3
    reference_pose: pin.SE3
    desired_poses: np.ndarray
    desired_times: np.ndarray
    fixed_camera_pose: pin.SE3 | None = None
    teaching_camera: tuple | None = None
    obstacles: tuple = ()
