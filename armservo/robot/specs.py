"""The records of a robot config, each checked when it is made: the camera
(:class:`CameraSpec`), where it is mounted (:class:`CameraMount`) and the robot
(:class:`RobotConfig`), with the defaults of the keys a TOML file may leave out."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio

from armservo.errors import CameraParameterError, ConfigError

__all__ = [
    "CAMERA_MODELS",
    "DEFAULT_ACCELERATION_LIMIT",
    "DEFAULT_JERK_LIMIT",
    "DEFAULT_VELOCITY_LIMIT",
    "FRAME_TYPES",
    "MODEL_SOURCES",
    "RESOLVER_BACKENDS",
    "SECONDARY_OBJECTIVES",
    "CameraMount",
    "CameraSpec",
    "RobotConfig",
    "frame_type",
]

CAMERA_MODELS = ("pinhole", "catadioptric")
MODEL_SOURCES = ("example-robot-data", "urdf")
# the resolver backends (armservo.robot.backends)
RESOLVER_BACKENDS = ("pinocchio", "mink")
# null-space objectives of arms with more than 6 joints (armservo.robot.redundancy)
SECONDARY_OBJECTIVES = ("posture", "margin", "none")
# names of pinocchio.FrameType, for model.end_effector_frame_type / camera_mount.parent_frame_type
FRAME_TYPES = ("BODY", "FIXED_JOINT", "OP_FRAME", "JOINT", "SENSOR")
# rad/s (or m/s): velocity limit of joints whose URDF limit is not finite and positive
DEFAULT_VELOCITY_LIMIT = 1.0
# rad/s^2 and rad/s^3: a config without [dynamics_limits] gets the FR3's (the strictest
# shipped arm's), so that a new arm's commands are smooth until its own are stated
DEFAULT_ACCELERATION_LIMIT = 10.0
DEFAULT_JERK_LIMIT = 5000.0


def frame_type(name: str | pinocchio.FrameType) -> pinocchio.FrameType:
    """Return the ``pinocchio.FrameType`` named ``name``.

    Parameters
    ----------
    name : str or pinocchio.FrameType
        One of :data:`FRAME_TYPES` (case-insensitive), or a ``pinocchio.FrameType``.

    Returns
    -------
    pinocchio.FrameType

    Raises
    ------
    ConfigError
        If ``name`` is not a frame type.
    """
    if isinstance(name, pinocchio.FrameType):
        return name
    if isinstance(name, str) and name.upper() in FRAME_TYPES:
        return pinocchio.FrameType.names[name.upper()]
    raise ConfigError(f"unknown frame type {name!r}; expected one of {list(FRAME_TYPES)}")


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


# --- camera ------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class CameraSpec:
    """Camera model and intrinsics.

    Parameters
    ----------
    model : str
        ``"pinhole"`` or ``"catadioptric"`` (unified central model, needs ``xi``).
    A : numpy.ndarray
        3x3 intrinsic matrix ``[[fx, skew, cx], [0, fy, cy], [0, 0, 1]]`` in pixels:
        upper triangular, positive diagonal, ``A[2, 2] == 1``.
    resolution : tuple of int
        Image (width, height) in pixels, both positive.
    xi : float or None
        Mirror parameter of the catadioptric model, ``0 < xi <= 1``; None for pinhole.
    distortion : tuple of float or None
        The pinhole's lens, OpenCV's ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``
        (:class:`~armservo.geometry.camera.lens.Lens`); None: no lens.

    Raises
    ------
    CameraParameterError
        If any of the above does not hold.
    """

    model: str
    A: np.ndarray
    resolution: tuple[int, int]
    xi: float | None = None
    distortion: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.model not in CAMERA_MODELS:
            raise CameraParameterError(
                f"unknown camera model {self.model!r}; expected one of {list(CAMERA_MODELS)}"
            )
        if self.model == "catadioptric":
            if self.xi is None or not math.isfinite(self.xi) or not 0.0 < self.xi <= 1.0:
                raise CameraParameterError(
                    f"catadioptric camera needs 0 < xi <= 1, got xi={self.xi!r}"
                )
        elif self.xi is not None:
            raise CameraParameterError(
                f"xi is only used by the catadioptric model, not {self.model!r}"
            )
        try:
            A = np.array(self.A, dtype=float)
        except (TypeError, ValueError) as exc:
            raise CameraParameterError(f"camera matrix A is not numeric: {exc}") from exc
        if A.shape != (3, 3) or not np.isfinite(A).all():
            raise CameraParameterError(f"camera matrix A must be a finite 3x3 matrix, got {A!r}")
        if A[1, 0] != 0.0 or A[2, 0] != 0.0 or A[2, 1] != 0.0:
            raise CameraParameterError(f"camera matrix A must be upper triangular, got\n{A}")
        if not (A[0, 0] > 0.0 and A[1, 1] > 0.0):
            raise CameraParameterError(
                f"camera matrix A needs positive focal lengths, got fx={A[0, 0]}, fy={A[1, 1]}"
            )
        if A[2, 2] != 1.0:
            raise CameraParameterError(f"camera matrix A must have A[2, 2] == 1, got {A[2, 2]}")
        res = tuple(self.resolution)
        if (
            len(res) != 2
            or not all(isinstance(r, int | np.integer) and not isinstance(r, bool) for r in res)
            or not all(r > 0 for r in res)
        ):
            raise CameraParameterError(
                f"resolution must be two positive integers (width, height), got {self.resolution!r}"
            )
        object.__setattr__(self, "A", _readonly(A))
        object.__setattr__(self, "resolution", (int(res[0]), int(res[1])))
        if self.distortion is not None:
            from armservo.geometry.camera.lens import Lens

            if self.model != "pinhole":
                raise CameraParameterError("distortion is the pinhole's lens model; the "
                                           f"{self.model} camera takes none")
            lens = Lens(self.distortion)
            lens.check_invertible(A, self.resolution)
            object.__setattr__(self, "distortion", lens.coefficients)

    @property
    def lens(self):
        """The :class:`~armservo.geometry.camera.lens.Lens`, or None (no distortion)."""
        if self.distortion is None or not any(self.distortion):
            return None
        from armservo.geometry.camera.lens import Lens

        return Lens(self.distortion)

    @property
    def width(self) -> int:
        """Image width in pixels."""
        return self.resolution[0]

    @property
    def height(self) -> int:
        """Image height in pixels."""
        return self.resolution[1]


@dataclass(frozen=True, eq=False)
class CameraMount:
    """Where the camera sits on the robot.

    Parameters
    ----------
    parent_frame : str
        Name of the robot frame the camera is attached to.
    placement : pinocchio.SE3
        Pose of the camera frame in the parent frame (parent -> camera). The camera frame
        has z along the optical axis, x to the image right and y down.
    parent_frame_type : str or None
        Type of the parent frame (one of :data:`FRAME_TYPES`), to pick among frames of
        the same name; None if the name is unique.
    """

    parent_frame: str
    placement: pinocchio.SE3
    parent_frame_type: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.parent_frame, str) or not self.parent_frame:
            raise ConfigError(
                f"camera_mount.parent_frame must be a frame name, got {self.parent_frame!r}"
            )
        if not isinstance(self.placement, pinocchio.SE3):
            raise ConfigError(
                f"camera_mount.placement must be a pinocchio.SE3, got {self.placement!r}"
            )
        if self.parent_frame_type is not None:
            t = frame_type(self.parent_frame_type)  # raises ConfigError
            object.__setattr__(self, "parent_frame_type", str(t.name))
        object.__setattr__(self, "placement", pinocchio.SE3(self.placement))  # own copy


# --- robot -------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class RobotConfig:
    """Everything needed to build a :class:`armservo.robot.Robot`.

    Parameters
    ----------
    name : str
        Robot name (e.g. ``"ur5"``).
    source : str
        ``"example-robot-data"`` or ``"urdf"``.
    erd_name : str or None
        example-robot-data robot name, for ``source = "example-robot-data"``.
    urdf : pathlib.Path or None
        URDF file, for ``source = "urdf"``.
    package_dirs : tuple of pathlib.Path
        Folders where ``package://`` URIs of the URDF are looked up.
    locked_joints : tuple of str
        Joints removed from the model (fixed at the reference configuration).
    end_effector_frame : str
        Frame controlled by default.
    home : numpy.ndarray
        Home configuration of the REDUCED model, as given: either one angle (rad, or m
        for a prismatic joint) per joint, also for continuous joints, or a full
        configuration of length nq (a continuous joint as its (cos, sin) pair).
        :class:`armservo.robot.Robot` turns it into ``q_home`` (length nq).
    camera_mount : CameraMount
        Camera placement on the robot.
    camera : CameraSpec
        Camera intrinsics.
    velocity_limit_scale : float
        Factor in (0, 1] applied to the model's joint velocity limits.
    path : pathlib.Path or None
        TOML file this config was read from.
    end_effector_frame_type : str or None
        Type of the end-effector frame (one of :data:`FRAME_TYPES`), to pick among frames
        of the same name; None if the name is unique.
    default_velocity_limit : float or None
        Velocity limit (rad/s, or m/s) given to joints whose model limit is not finite and
        positive (inf, NaN, <= 0 or beyond ``LIMIT_INFINITY``), before
        ``velocity_limit_scale``. None gives no default: such joints are a ConfigError.
    resolver : str
        The resolver backend, one of :data:`RESOLVER_BACKENDS` (default ``"pinocchio"``).
    mjcf : pathlib.Path or None
        An MJCF file for the ``mink`` backend; None builds the MuJoCo model from the URDF.
    secondary : str
        The null-space objective on arms with more than 6 joints, one of
        :data:`SECONDARY_OBJECTIVES` (default ``"posture"``, towards home).
    secondary_gain : float
        Its gain, 1/s.
    acceleration_limits, jerk_limits : tuple of float or None
        Joint acceleration (rad/s^2, or m/s^2) and jerk (rad/s^3) limits: one for every
        joint or one per velocity; None gives :data:`DEFAULT_ACCELERATION_LIMIT` and
        :data:`DEFAULT_JERK_LIMIT`. The ``[dynamics_limits]`` table.
    dynamics_limits_source : str
        Where those numbers come from (a datasheet), as the config states it.
    """

    name: str
    source: str
    erd_name: str | None
    urdf: Path | None
    package_dirs: tuple[Path, ...]
    locked_joints: tuple[str, ...]
    end_effector_frame: str
    home: np.ndarray
    camera_mount: CameraMount
    camera: CameraSpec
    velocity_limit_scale: float = 1.0
    path: Path | None = field(default=None)
    end_effector_frame_type: str | None = None
    default_velocity_limit: float | None = DEFAULT_VELOCITY_LIMIT
    resolver: str = "pinocchio"
    mjcf: Path | None = None
    secondary: str = "posture"
    secondary_gain: float = 1.0
    acceleration_limits: tuple[float, ...] | None = None
    jerk_limits: tuple[float, ...] | None = None
    dynamics_limits_source: str = ""

    def __post_init__(self) -> None:
        where = f" in {self.path}" if self.path else ""
        if self.resolver not in RESOLVER_BACKENDS:
            raise ConfigError(f"resolver must be one of {list(RESOLVER_BACKENDS)}, got "
                              f"{self.resolver!r}{where}")
        if self.secondary not in SECONDARY_OBJECTIVES:
            raise ConfigError(f"redundancy.objective must be one of "
                              f"{list(SECONDARY_OBJECTIVES)}, got {self.secondary!r}{where}")
        g = self.secondary_gain
        if isinstance(g, bool) or not (isinstance(g, int | float) and math.isfinite(g) and g > 0):
            raise ConfigError(f"redundancy.gain must be a number > 0, got {g!r}{where}")
        if self.source not in MODEL_SOURCES:
            raise ConfigError(
                f"model.source must be one of {list(MODEL_SOURCES)}, got {self.source!r}{where}"
            )
        if self.source == "example-robot-data" and not self.erd_name:
            raise ConfigError(f"model.name (example-robot-data robot) is missing{where}")
        if self.source == "urdf" and self.urdf is None:
            raise ConfigError(f"model.urdf is missing for source = 'urdf'{where}")
        home = np.array(self.home, dtype=float).reshape(-1)
        if home.size == 0 or not np.isfinite(home).all():
            raise ConfigError(f"model.home must be a non-empty list of finite numbers{where}")
        s = self.velocity_limit_scale
        if not (isinstance(s, int | float) and math.isfinite(s) and 0.0 < s <= 1.0):
            raise ConfigError(f"model.velocity_limit_scale must be in (0, 1], got {s!r}{where}")
        d = self.default_velocity_limit
        if d is not None:
            if isinstance(d, bool) or not (isinstance(d, int | float) and math.isfinite(d)
                                           and d > 0.0):
                raise ConfigError(
                    f"model.default_velocity_limit must be a finite number > 0, got {d!r}{where}"
                )
            object.__setattr__(self, "default_velocity_limit", float(d))
        if self.end_effector_frame_type is not None:
            try:
                t = frame_type(self.end_effector_frame_type)
            except ConfigError as exc:
                raise ConfigError(f"model.end_effector_frame_type: {exc}{where}") from exc
            object.__setattr__(self, "end_effector_frame_type", str(t.name))
        object.__setattr__(self, "home", _readonly(home))
        object.__setattr__(self, "package_dirs", tuple(Path(p) for p in self.package_dirs))
        object.__setattr__(self, "locked_joints", tuple(self.locked_joints))
        object.__setattr__(self, "velocity_limit_scale", float(s))
        for key in ("acceleration_limits", "jerk_limits"):
            v = getattr(self, key)
            if v is None:
                continue
            try:
                v = tuple(np.asarray(v, dtype=float).reshape(-1).tolist())
            except (TypeError, ValueError):
                v = ()
            if not v or not all(math.isfinite(x) and x > 0 for x in v):
                raise ConfigError(f"dynamics_limits.{key.split('_')[0]} must be numbers > 0,"
                                  f" got {v!r}{where}")
            object.__setattr__(self, key, v)

