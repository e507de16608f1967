"""Robot configurations read from TOML files.

A robot config names the kinematic model (an example-robot-data robot or a URDF file),
the joints to lock, the end-effector frame, a home configuration, where the camera is
mounted and the camera's intrinsics. ``robots/ur5.toml`` documents the format.

A minimal config needs ``name``, ``[model]`` (``source`` with ``name`` or ``urdf``,
``end_effector_frame``, ``home``), ``[camera_mount]`` (``parent_frame``) and ``[camera]``;
every other key has a default.
"""

from __future__ import annotations

import math
import os
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio

from armservo.errors import CameraParameterError, ConfigError, UnknownRobotError

__all__ = [
    "CAMERA_MODELS",
    "DEFAULT_VELOCITY_LIMIT",
    "FRAME_TYPES",
    "MODEL_SOURCES",
    "RESOLVER_BACKENDS",
    "SECONDARY_OBJECTIVES",
    "CameraMount",
    "CameraSpec",
    "RobotConfig",
    "example_robot_data_share",
    "frame_type",
    "load_robot_config",
    "robot_config_dirs",
    "shipped_robot_configs",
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

    Raises
    ------
    CameraParameterError
        If any of the above does not hold.
    """

    model: str
    A: np.ndarray
    resolution: tuple[int, int]
    xi: float | None = None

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


# --- where things are --------------------------------------------------------------
def example_robot_data_share() -> Path:
    """Return the share folder holding ``example-robot-data/`` (for ``package://`` URIs).

    Returns
    -------
    pathlib.Path
        Usually ``<site-packages>/cmeel.prefix/share``.

    Raises
    ------
    ConfigError
        If example-robot-data is not installed.
    """
    try:
        import example_robot_data

        # getModelPath returns <share>/example-robot-data/robots
        robots = Path(example_robot_data.getModelPath("ur_description")).resolve()
        if (robots / "ur_description").is_dir():
            return robots.parents[1]
    except (ImportError, OSError):
        pass
    for entry in sys.path:  # fall back on the cmeel layout of the wheel
        cand = Path(entry) / "cmeel.prefix" / "share"
        if (cand / "example-robot-data" / "robots").is_dir():
            return cand.resolve()
    raise ConfigError("cannot find the example-robot-data share folder; is it installed?")


def robot_config_dirs() -> list[Path]:
    """Return the folders searched for shipped robot configs, in priority order.

    Returns
    -------
    list of pathlib.Path
        ``$ARMSERVO_ROBOTS_DIR`` (``os.pathsep``-separated) if set, the source
        checkout's ``robots/`` and ``<sys.prefix>/share/armservo/robots``; only
        existing folders.
    """
    dirs: list[Path] = []
    env = os.environ.get("ARMSERVO_ROBOTS_DIR")
    if env:
        dirs += [Path(p) for p in env.split(os.pathsep) if p]
    dirs.append(Path(__file__).resolve().parents[2] / "robots")
    dirs.append(Path(sys.prefix) / "share" / "armservo" / "robots")
    return [d for d in dirs if d.is_dir()]


def shipped_robot_configs() -> dict[str, Path]:
    """Return the shipped robot configs by name (the TOML file's stem).

    Returns
    -------
    dict of str to pathlib.Path
        A name found in several folders maps to the first in :func:`robot_config_dirs`.
    """
    found: dict[str, Path] = {}
    for d in robot_config_dirs():
        for p in sorted(d.glob("*.toml")):
            found.setdefault(p.stem, p.resolve())
    return found


# --- TOML parsing --------------------------------------------------------------------
class _Table:
    """A TOML table with typed, key-naming accessors."""

    def __init__(self, data: dict[str, Any], prefix: str, file: Path) -> None:
        self.data = data
        self.prefix = prefix
        self.file = file
        self.used: set[str] = set()

    def key(self, k: str) -> str:
        return f"{self.prefix}{k}"

    def err(self, k: str, msg: str) -> ConfigError:
        return ConfigError(f"{self.file}: key '{self.key(k)}': {msg}")

    def has(self, k: str) -> bool:
        return k in self.data

    def raw(self, k: str, default: Any = ...) -> Any:
        self.used.add(k)
        if k not in self.data:
            if default is ...:
                raise ConfigError(f"{self.file}: missing key '{self.key(k)}'")
            return default
        return self.data[k]

    def str_(self, k: str, default: Any = ...) -> Any:
        v = self.raw(k, default)
        if v is not default and not isinstance(v, str):
            raise self.err(k, f"expected a string, got {v!r}")
        return v

    def float_(self, k: str, default: Any = ...) -> Any:
        v = self.raw(k, default)
        if v is default:
            return v
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise self.err(k, f"expected a finite number, got {v!r}")
        return float(v)

    def floats(self, k: str, n: int | None = None, default: Any = ...) -> Any:
        v = self.raw(k, default)
        if v is default:
            return v
        if not isinstance(v, list) or not all(
            isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in v
        ):
            raise self.err(k, f"expected a list of finite numbers, got {v!r}")
        if n is not None and len(v) != n:
            raise self.err(k, f"expected {n} numbers, got {len(v)}")
        return [float(x) for x in v]

    def strs(self, k: str, default: Any = ...) -> Any:
        v = self.raw(k, default)
        if v is default:
            return v
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            raise self.err(k, f"expected a list of strings, got {v!r}")
        return list(v)

    def table(self, k: str) -> _Table:
        v = self.raw(k)
        if not isinstance(v, dict):
            raise self.err(k, f"expected a table [{self.key(k)}], got {v!r}")
        return _Table(v, f"{self.key(k)}.", self.file)

    def check_unused(self) -> None:
        extra = sorted(set(self.data) - self.used)
        if extra:
            raise ConfigError(
                f"{self.file}: unknown key(s) {[self.key(k) for k in extra]}"
                f" (known: {sorted(self.key(k) for k in self.used)})"
            )


def _resolve(p: str, base: Path) -> Path:
    path = Path(p).expanduser()
    return (path if path.is_absolute() else base / path).resolve()


def _frame_type_key(t: _Table, k: str) -> str | None:
    v = t.str_(k, None)
    if v is None:
        return None
    try:
        return str(frame_type(v).name)
    except ConfigError:
        raise t.err(k, f"expected one of {list(FRAME_TYPES)}, got {v!r}") from None


def _parse_camera(t: _Table) -> CameraSpec:
    model = t.str_("model", "pinhole")
    if t.has("A") and any(t.has(k) for k in ("fx", "fy", "cx", "cy", "skew")):
        raise t.err("A", "give either A or fx, fy, cx, cy (and skew), not both")
    if t.has("A"):
        rows = t.raw("A")
        if (
            not isinstance(rows, list)
            or len(rows) != 3
            or not all(isinstance(r, list) and len(r) == 3 for r in rows)
        ):
            raise t.err("A", f"expected a 3x3 list of lists, got {rows!r}")
        try:
            A = np.array(rows, dtype=float)
        except (TypeError, ValueError) as exc:
            raise t.err("A", f"not numeric: {exc}") from exc
    else:
        fx, fy = t.float_("fx"), t.float_("fy")
        cx, cy = t.float_("cx"), t.float_("cy")
        skew = t.float_("skew", 0.0)
        A = np.array([[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    res = t.raw("resolution")
    if (
        not isinstance(res, list)
        or len(res) != 2
        or not all(isinstance(r, int) and not isinstance(r, bool) for r in res)
    ):
        raise t.err("resolution", f"expected [width, height] integers, got {res!r}")
    xi = t.float_("xi", None)
    t.check_unused()
    return CameraSpec(model=model, A=A, resolution=(res[0], res[1]), xi=xi)


def _parse(data: dict[str, Any], file: Path) -> RobotConfig:
    base = file.parent
    top = _Table(data, "", file)
    name = top.str_("name")
    resolver = top.str_("resolver", "pinocchio")
    if resolver not in RESOLVER_BACKENDS:
        raise top.err("resolver", f"expected one of {list(RESOLVER_BACKENDS)}, got {resolver!r}")
    secondary, secondary_gain = "posture", 1.0
    if top.has("redundancy"):
        r = top.table("redundancy")
        secondary = r.str_("objective", "posture")
        if secondary not in SECONDARY_OBJECTIVES:
            raise r.err("objective", f"expected one of {list(SECONDARY_OBJECTIVES)}, got "
                        f"{secondary!r}")
        secondary_gain = r.float_("gain", 1.0)
        if secondary_gain <= 0:
            raise r.err("gain", f"expected a number > 0, got {secondary_gain!r}")
        r.check_unused()

    m = top.table("model")
    source = m.str_("source")
    if source not in MODEL_SOURCES:
        raise m.err("source", f"expected one of {list(MODEL_SOURCES)}, got {source!r}")
    erd_name: str | None = None
    urdf: Path | None = None
    if source == "example-robot-data":
        erd_name = m.str_("name")
    else:
        urdf = _resolve(m.str_("urdf"), base)
        if not urdf.is_file():
            raise m.err("urdf", f"file not found: {urdf}")
    pkg = [_resolve(p, base) for p in m.strs("package_dirs", [])]
    share = example_robot_data_share()
    if share not in pkg:
        pkg.append(share)  # so package://example-robot-data/... always resolves
    locked = m.strs("locked_joints", [])
    ee = m.str_("end_effector_frame")
    ee_type = _frame_type_key(m, "end_effector_frame_type")
    home = m.floats("home")
    scale = m.float_("velocity_limit_scale", 1.0)
    v_default = m.float_("default_velocity_limit", DEFAULT_VELOCITY_LIMIT)
    mjcf = m.str_("mjcf", None)
    mjcf = None if mjcf is None else _resolve(mjcf, base)
    if mjcf is not None and not mjcf.is_file():
        raise m.err("mjcf", f"file not found: {mjcf}")
    if v_default <= 0.0:
        raise m.err("default_velocity_limit", f"expected a number > 0, got {v_default!r}")
    m.check_unused()

    cm = top.table("camera_mount")
    parent = cm.str_("parent_frame")
    parent_type = _frame_type_key(cm, "parent_frame_type")
    translation = cm.floats("translation", 3, [0.0, 0.0, 0.0])
    rpy = cm.floats("rpy", 3, [0.0, 0.0, 0.0])
    cm.check_unused()
    placement = pinocchio.SE3(
        pinocchio.rpy.rpyToMatrix(np.array(rpy)), np.array(translation, dtype=float)
    )

    try:
        camera = _parse_camera(top.table("camera"))
    except CameraParameterError as exc:
        raise CameraParameterError(f"{file}: [camera]: {exc}") from exc
    top.check_unused()

    # RobotConfig's own checks name the file (path=file)
    return RobotConfig(
        name=name,
        source=source,
        erd_name=erd_name,
        urdf=urdf,
        package_dirs=tuple(pkg),
        locked_joints=tuple(locked),
        end_effector_frame=ee,
        home=np.array(home),
        camera_mount=CameraMount(
            parent_frame=parent, placement=placement, parent_frame_type=parent_type
        ),
        camera=camera,
        velocity_limit_scale=scale,
        path=file,
        end_effector_frame_type=ee_type,
        default_velocity_limit=v_default,
        resolver=resolver,
        mjcf=mjcf,
        secondary=secondary,
        secondary_gain=secondary_gain,
    )


def load_robot_config(name_or_path: str | Path) -> RobotConfig:
    """Read a robot config.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        A shipped robot name (see :func:`shipped_robot_configs`, e.g. ``"ur5"``) or the
        path of a TOML file.

    Returns
    -------
    RobotConfig

    Raises
    ------
    UnknownRobotError
        If it is neither a shipped name nor an existing file.
    ConfigError
        If the file is not valid TOML (or not text), or a key is missing, unknown or of
        the wrong type (the message names the key and the file).
    CameraParameterError
        If the camera intrinsics are invalid.
    """
    path = Path(name_or_path).expanduser()
    if not path.is_file():
        shipped = shipped_robot_configs()
        if isinstance(name_or_path, str) and name_or_path in shipped:
            path = shipped[name_or_path]
        else:
            raise UnknownRobotError(
                f"unknown robot {str(name_or_path)!r}: not an existing TOML file nor a shipped"
                f" robot config (shipped: {sorted(shipped)})"
            )
    path = path.resolve()
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {' '.join(str(exc).split())}") from None
    except UnicodeDecodeError as exc:  # a binary file
        raise ConfigError(f"{path}: not a TOML text file (not UTF-8: byte {exc.start} is"
                          f" {exc.object[exc.start:exc.start + 1]!r})") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc}") from exc
    return _parse(data, path)
