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
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio

from armservo.errors import CameraParameterError, ConfigError, UnknownRobotError
from armservo.robot.config_paths import (
    example_robot_data_share,
    robot_config_dirs,
    shipped_robot_configs,
)
from armservo.robot.specs import (
    CAMERA_MODELS,
    DEFAULT_VELOCITY_LIMIT,
    FRAME_TYPES,
    MODEL_SOURCES,
    RESOLVER_BACKENDS,
    SECONDARY_OBJECTIVES,
    CameraMount,
    CameraSpec,
    RobotConfig,
    frame_type,
)

# load_robot_config, and the names of armservo.robot.specs and config_paths, re-exported
__all__ = ["load_robot_config", "CAMERA_MODELS", "DEFAULT_VELOCITY_LIMIT", "FRAME_TYPES",
           "MODEL_SOURCES", "RESOLVER_BACKENDS", "SECONDARY_OBJECTIVES", "CameraMount",
           "CameraSpec", "RobotConfig", "frame_type", "example_robot_data_share",
           "robot_config_dirs", "shipped_robot_configs"]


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
    dist = t.raw("distortion", None)
    if dist is not None and not (isinstance(dist, list) and all(
            isinstance(x, int | float) and not isinstance(x, bool) for x in dist)):
        raise t.err("distortion", f"expected a list of 4, 5 or 8 numbers (k1, k2, p1, p2[, "
                    f"k3[, k4, k5, k6]]), got {dist!r}")
    t.check_unused()
    return CameraSpec(model=model, A=A, resolution=(res[0], res[1]), xi=xi,
                      distortion=None if dist is None else tuple(dist))


def _limits(t: _Table, k: str) -> tuple[float, ...] | None:
    """``[dynamics_limits]``'s ``k``: one number for every joint or one per joint, > 0."""
    v = t.raw(k, None)
    if v is None:
        return None
    vals = [v] if isinstance(v, int | float) and not isinstance(v, bool) else v
    if not isinstance(vals, list) or not vals or not all(
            isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
            and x > 0 for x in vals):
        raise t.err(k, f"expected a number > 0 or a list of them (one per joint), got {v!r}")
    return tuple(float(x) for x in vals)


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
    accel, jerk, limits_source = None, None, ""
    if top.has("dynamics_limits"):
        d = top.table("dynamics_limits")
        accel = _limits(d, "acceleration")
        jerk = _limits(d, "jerk")
        limits_source = d.str_("source", "")
        d.check_unused()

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
        acceleration_limits=accel,
        jerk_limits=jerk,
        dynamics_limits_source=limits_source,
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
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc}") from exc
    cfg = _PARSED.get((path, raw))
    if cfg is not None and all(f is None or f.is_file() for f in (cfg.urdf, cfg.mjcf)):
        return cfg  # the same text, its files still there: the same (immutable) config
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {' '.join(str(exc).split())}") from None
    except UnicodeDecodeError as exc:  # a binary file
        raise ConfigError(f"{path}: not a TOML text file (not UTF-8: byte {exc.start} is"
                          f" {exc.object[exc.start:exc.start + 1]!r})") from None
    cfg = _parse(data, path)
    if len(_PARSED) >= _PARSED_MAX:
        _PARSED.clear()
    _PARSED[(path, raw)] = cfg
    return cfg


_PARSED: dict[tuple[Path, bytes], RobotConfig] = {}  # (file, its text) -> its config
_PARSED_MAX = 64
