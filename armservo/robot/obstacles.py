"""Obstacles of a scene and the collision settings, as plain objects.

A scene is a tuple of :class:`Obstacle` (boxes, cylinders, spheres, half-spaces) placed
in the world frame (the robot's base frame) and a :class:`CollisionSettings`. It is
declared in a scenario or in a TOML scene file::

    [collision]
    d_min = 0.02          # m, the smallest distance kept
    d_influence = 0.10    # m, pairs closer than this are constrained
    gain = 0.5            # the velocity damper's xi, in (0, 1]
    buffer = 0.0005       # m kept beyond d_min (the dampers' linearization error)
    self_collision = true # non-adjacent links of the robot as well

    [[obstacle]]
    name = "pole"
    shape = "cylinder"    # box | cylinder | sphere | plane
    radius = 0.04
    length = 1.2
    position = [0.45, 0.25, 0.6]
    rpy = [0.0, 0.0, 0.0]

A box has ``size = [x, y, z]`` (full lengths), a cylinder ``radius`` and ``length``
(along its z axis), a sphere ``radius``; a plane is the half-space below the plane
through ``position`` normal to its z axis (the table's top, ``rpy = [0, 0, 0]``).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from armservo.errors import ConfigError

__all__ = ["SHAPES", "CollisionSettings", "Obstacle", "Scene", "load_scene", "scene_from_dict"]

SHAPES = ("box", "cylinder", "sphere", "plane")
_SIZE_KEYS = {"box": ("size",), "cylinder": ("radius", "length"), "sphere": ("radius",),
              "plane": ()}


@dataclass(frozen=True, eq=False)
class Obstacle:
    """A fixed obstacle in the world frame.

    Attributes
    ----------
    name : str
        Unique within the scene; reported with the closest pair.
    shape : str
        One of :data:`SHAPES`.
    dims : tuple of float
        box: full lengths (x, y, z); cylinder: (radius, length along z); sphere:
        (radius,); plane: ().
    pose : pinocchio.SE3
        Placement in the world frame (a plane: a point on it and its normal, z).
    color : tuple of float
        RGBA for the viewer.
    """

    name: str
    shape: str
    dims: tuple[float, ...]
    pose: pin.SE3
    color: tuple[float, float, float, float] = (0.55, 0.45, 0.35, 0.9)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or "/" in self.name:
            raise ConfigError(f"an obstacle name must be a non-empty string without '/', "
                              f"got {self.name!r}")
        if self.shape not in SHAPES:
            raise ConfigError(f"obstacle {self.name!r}: unknown shape {self.shape!r}; "
                              f"expected one of {list(SHAPES)}")
        n = {"box": 3, "cylinder": 2, "sphere": 1, "plane": 0}[self.shape]
        if len(self.dims) != n or not all(math.isfinite(d) and d > 0 for d in self.dims):
            raise ConfigError(f"obstacle {self.name!r}: a {self.shape} needs {n} positive "
                              f"finite dimensions, got {self.dims}")

    @property
    def normal(self) -> np.ndarray:
        """A plane's normal (its z axis) in the world frame."""
        return self.pose.rotation[:, 2].copy()


@dataclass(frozen=True)
class CollisionSettings:
    """How close the robot may come to obstacles and to itself.

    Attributes
    ----------
    d_min : float
        m, the smallest distance kept between any constrained pair.
    d_influence : float
        m, > d_min: pairs closer than this get a constraint.
    gain : float
        The velocity damper's xi in (0, 1]: ``d_dot >= -xi (d - d_min - buffer) / dt``
        for every pair closer than ``d_influence`` (see the backends).
    buffer : float
        m, what the dampers keep beyond ``d_min``: the first-order damper overshoots by
        its linearization error (measured: up to 7e-7 m in the pinocchio backend, 4e-5 m
        in mink's on arm-obstacle), so that ``d_min`` itself is never crossed.
    self_collision : bool
        Constrain the robot's non-adjacent links too.
    enabled : bool
        False: distances are still measured and reported, nothing is constrained
        (``--no-collision``).
    """

    d_min: float = 0.02
    d_influence: float = 0.10
    gain: float = 0.5
    buffer: float = 5e-4
    self_collision: bool = True
    enabled: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.d_min) and self.d_min >= 0):
            raise ConfigError(f"collision.d_min must be >= 0 m, got {self.d_min!r}")
        if not (math.isfinite(self.d_influence) and self.d_influence > self.d_min):
            raise ConfigError(f"collision.d_influence must exceed d_min ({self.d_min}), got "
                              f"{self.d_influence!r}")
        if not (math.isfinite(self.buffer) and 0 <= self.buffer < self.d_influence - self.d_min):
            raise ConfigError(f"collision.buffer must be in [0, d_influence - d_min), got "
                              f"{self.buffer!r}")
        if not (math.isfinite(self.gain) and 0 < self.gain <= 1):
            raise ConfigError(f"collision.gain must be in (0, 1], got {self.gain!r}")


@dataclass(frozen=True)
class Scene:
    """Obstacles and collision settings."""

    obstacles: tuple[Obstacle, ...] = ()
    settings: CollisionSettings = field(default_factory=CollisionSettings)

    def __post_init__(self) -> None:
        names = [o.name for o in self.obstacles]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ConfigError(f"obstacle names must be unique, repeated: {dup}")

    def with_settings(self, **changes: Any) -> Scene:
        """A copy with some settings changed (e.g. ``enabled=False``)."""
        s = self.settings
        return Scene(self.obstacles, CollisionSettings(**{**s.__dict__, **changes}))


def _vector(d: dict, key: str, n: int, default: list[float], where: str) -> np.ndarray:
    v = d.get(key, default)
    try:
        a = np.array(v, dtype=float).reshape(-1)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{where}: {key} must be {n} numbers, got {v!r}") from err
    if a.shape != (n,) or not np.isfinite(a).all():
        raise ConfigError(f"{where}: {key} must be {n} finite numbers, got {v!r}")
    return a


def scene_from_dict(data: dict[str, Any], where: str = "scene") -> Scene:
    """A :class:`Scene` from the parsed TOML of a scene file (see the module docstring).

    Parameters
    ----------
    data : dict
        ``{"collision": {...}, "obstacle": [{...}, ...]}``; both optional.
    where : str
        Named in error messages.

    Returns
    -------
    Scene

    Raises
    ------
    ConfigError
        An unknown key or shape, a missing or invalid dimension.
    """
    unknown = set(data) - {"collision", "obstacle"}
    if unknown:
        raise ConfigError(f"{where}: unknown keys {sorted(unknown)}; expected [collision] "
                          "and [[obstacle]]")
    col = dict(data.get("collision", {}))
    fields = set(CollisionSettings.__dataclass_fields__)
    if set(col) - fields:
        raise ConfigError(f"{where}: unknown [collision] keys {sorted(set(col) - fields)}")
    try:
        settings = CollisionSettings(**col)
    except TypeError as err:
        raise ConfigError(f"{where}: [collision]: {err}") from err
    obstacles = []
    for i, o in enumerate(data.get("obstacle", [])):
        label = o.get("name", "unnamed") if isinstance(o, dict) else repr(o)
        w = f"{where}: [[obstacle]] number {i + 1} ({label})"
        if not isinstance(o, dict) or "shape" not in o:
            raise ConfigError(f"{w}: needs a shape")
        shape = o["shape"]
        if shape not in SHAPES:
            raise ConfigError(f"{w}: unknown shape {shape!r}; expected one of {list(SHAPES)}")
        keys = {"name", "shape", "position", "rpy", "color", *_SIZE_KEYS[shape]}
        if set(o) - keys:
            raise ConfigError(f"{w}: unknown keys {sorted(set(o) - keys)} for a {shape}")
        missing = [k for k in _SIZE_KEYS[shape] if k not in o]
        if missing:
            raise ConfigError(f"{w}: a {shape} needs {missing}")
        dims = _vector(o, "size", 3, [], w) if shape == "box" else \
            np.array([o[k] for k in _SIZE_KEYS[shape]], dtype=float)
        pose = pin.SE3(pin.rpy.rpyToMatrix(*_vector(o, "rpy", 3, [0, 0, 0], w)),
                       _vector(o, "position", 3, [0, 0, 0], w))
        color = tuple(float(c) for c in _vector(o, "color", 4, [0.55, 0.45, 0.35, 0.9], w))
        obstacles.append(Obstacle(str(o.get("name", f"{shape}{i}")), shape,
                                  tuple(float(x) for x in dims), pose, color))
    return Scene(tuple(obstacles), settings)


def load_scene(path: str | Path) -> Scene:
    """Read a scene TOML file (see the module docstring).

    Raises
    ------
    ConfigError
        The file is missing, not TOML, or invalid.
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except OSError as err:
        raise ConfigError(f"cannot read the scene file {p}: {err}") from err
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{p}: not valid TOML: {' '.join(str(err).split())}") from None
    except UnicodeDecodeError as err:  # a binary file
        raise ConfigError(f"{p}: not a TOML text file (not UTF-8: byte {err.start} is"
                          f" {err.object[err.start:err.start + 1]!r})") from None
    return scene_from_dict(data, str(p))
