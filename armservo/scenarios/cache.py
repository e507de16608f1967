"""Process-level caches of the parts of a build that many runs share (a sweep worker
runs many): the robots, the taught paths and the IK starts.

Each value is keyed on a :func:`fingerprint` of everything that determines it, taken
from the exact values (array bytes, float reprs, a pickled Pinocchio model, a function's
code and closure), never from a lossy ``repr``; a value whose inputs cannot be keyed
exactly is computed and not cached. Each cache is bounded (the least recently used
entry goes). A cached value is never handed to a run to mutate: a robot is deep-copied
for each run (its model and Pinocchio ``Data`` are the run's own); a path's arrays are
stored read-only, and what leaves the teaching phase is copied.
"""

from __future__ import annotations

import copy
import dataclasses
import enum
import functools
import hashlib
import pickle
import threading
import types
from collections import OrderedDict
from pathlib import Path

import numpy as np
import pinocchio as pin

__all__ = ["Unkeyable", "fingerprint", "robot_fingerprint", "LRU", "ROBOTS", "TAUGHT",
           "TAUGHT_MAX_POSES", "REACHED", "cached_robot", "clear", "stats"]


class Unkeyable(TypeError):
    """A value that has no exact fingerprint (its result is not cached)."""


_SCALARS = (type(None), bool, int, float, complex, str, bytes)


def _feed(h, v, seen: set) -> None:
    """Hash ``v`` into ``h``: its type and exact contents, recursively."""
    if isinstance(v, _SCALARS):
        h.update(f"{type(v).__name__}:{v!r};".encode())
    elif isinstance(v, np.ndarray | np.generic):
        a = np.ascontiguousarray(v)
        if a.dtype.hasobject:
            raise Unkeyable("an object array")
        h.update(f"nd:{a.dtype.str}:{a.shape};".encode())
        h.update(a.tobytes())
    elif isinstance(v, pin.SE3):
        _feed(h, np.asarray(v.homogeneous), seen)
    elif isinstance(v, pin.Model):
        h.update(b"pin.Model;")
        h.update(pickle.dumps(v))
    elif isinstance(v, Path | enum.Enum):
        h.update(f"{type(v).__qualname__}:{v!s};".encode())
    elif isinstance(v, list | tuple):
        h.update(f"{type(v).__name__}[{len(v)}];".encode())
        for x in v:
            _feed(h, x, seen)
    elif isinstance(v, dict):
        h.update(f"dict[{len(v)}];".encode())
        for k, x in sorted(v.items(), key=lambda kv: fingerprint(kv[0])):
            _feed(h, k, seen)
            _feed(h, x, seen)
    elif isinstance(v, set | frozenset):
        h.update(f"set[{len(v)}];".encode())
        for f in sorted(fingerprint(x) for x in v):
            h.update(f.encode())
    elif dataclasses.is_dataclass(v) and not isinstance(v, type):
        h.update(f"dc:{type(v).__module__}.{type(v).__qualname__};".encode())
        for f in dataclasses.fields(v):
            h.update(f.name.encode())
            _feed(h, getattr(v, f.name), seen)
    elif isinstance(v, functools.partial):
        h.update(b"partial;")
        _feed(h, (v.func, v.args, v.keywords), seen)
    elif isinstance(v, types.FunctionType):
        _feed_function(h, v, seen)
    elif isinstance(v, types.MethodType):
        h.update(b"method;")
        _feed(h, (v.__self__, v.__func__), seen)
    elif isinstance(v, types.CodeType):
        h.update(f"code:{v.co_name}:{v.co_names}:{v.co_varnames};".encode())
        h.update(v.co_code)
        _feed(h, v.co_consts, seen)
    elif isinstance(v, types.BuiltinFunctionType) and not isinstance(
            getattr(v, "__self__", None), types.ModuleType | type(None)):
        raise Unkeyable("a method of a built-in object")
    elif isinstance(v, np.ufunc):
        h.update(f"ufunc:{v.__name__};".encode())
    elif isinstance(v, types.ModuleType | types.BuiltinFunctionType | type):
        h.update(f"ref:{getattr(v, '__module__', '')}.{getattr(v, '__qualname__', v.__name__)};"
                 .encode())
    else:
        raise Unkeyable(f"no exact fingerprint for a {type(v).__qualname__}")


def _feed_function(h, fn: types.FunctionType, seen: set) -> None:
    """A function by its code, defaults, closure and the globals it names."""
    h.update(f"fn:{fn.__module__}.{fn.__qualname__};".encode())
    if id(fn) in seen:  # recursion: named, not hashed again
        return
    seen.add(id(fn))
    _feed(h, fn.__code__, seen)
    _feed(h, (fn.__defaults__, fn.__kwdefaults__), seen)
    for cell in fn.__closure__ or ():
        try:
            value = cell.cell_contents
        except ValueError:  # an empty cell
            raise Unkeyable("a function with an unbound closure variable") from None
        _feed(h, value, seen)
    names = set(fn.__code__.co_names)
    for c in fn.__code__.co_consts:  # nested functions' globals (lambdas, comprehensions)
        if isinstance(c, types.CodeType):
            names.update(c.co_names)
    for name in sorted(names):
        if name in fn.__globals__:  # others are attributes or builtins
            h.update(name.encode())
            _feed(h, fn.__globals__[name], seen)


def fingerprint(*parts) -> str:
    """The sha256 (hex) of ``parts``' exact contents.

    Parameters
    ----------
    *parts
        Numbers, strings, arrays, SE3 poses, Pinocchio models, paths, containers and
        dataclasses of these, and functions (by their code, defaults, closure and the
        globals they name).

    Returns
    -------
    str

    Raises
    ------
    Unkeyable
        A part (or something in it) with no exact fingerprint.
    """
    h = hashlib.sha256()
    _feed(h, parts, set())
    return h.hexdigest()


_NOT_KINEMATIC = ("data", "visual_model", "collision_model")  # not what teaching reads


def robot_fingerprint(robot) -> str | None:
    """A fingerprint of what a robot's kinematics and resolver read: its config, model
    (frames added to it included), limits and home, not its Pinocchio ``Data`` or its
    geometry. None when some attribute cannot be keyed (nothing about it is cached)."""
    try:
        return fingerprint(type(robot).__qualname__,
                           {k: v for k, v in vars(robot).items() if k not in _NOT_KINEMATIC})
    except Unkeyable:
        return None


class LRU:
    """A bounded mapping: :meth:`put` drops the least recently used entry when full.

    Parameters
    ----------
    size : int
        The most entries kept.
    """

    def __init__(self, size: int) -> None:
        self.size = int(size)
        self.data: OrderedDict = OrderedDict()
        self.hits = self.misses = 0
        self._lock = threading.Lock()

    def get(self, key: str | None):
        """The value of ``key`` (now the most recently used), or None (also for a None
        key: nothing could be keyed)."""
        with self._lock:
            if key is None or key not in self.data:
                self.misses += 1
                return None
            self.hits += 1
            self.data.move_to_end(key)
            return self.data[key]

    def put(self, key: str | None, value) -> None:
        """Keep ``value`` under ``key`` (nothing for a None key)."""
        if key is None:
            return
        with self._lock:
            self.data[key] = value
            self.data.move_to_end(key)
            while len(self.data) > self.size:
                self.data.popitem(last=False)

    def clear(self) -> None:
        """Drop every entry and the counts."""
        with self._lock:
            self.data.clear()
            self.hits = self.misses = 0

    def __len__(self) -> int:
        return len(self.data)


ROBOTS = LRU(4)  # pristine robots, never handed out (copied for each run)
TAUGHT = LRU(8)  # a taught path's following by the arm (a few MB each)
TAUGHT_MAX_POSES = 100_000  # a longer path (100 s at 1 kHz) is not kept
REACHED = LRU(64)  # IK reaches from home: the desired starts and the starts


def _source_stamp(cfg) -> tuple:
    """What identifies the model files of a config beyond its text: the URDF's (or MJCF's)
    resolved path, size and modification time (example-robot-data: its name, as the
    model loader keys it)."""
    out: list = [cfg.source, getattr(cfg, "erd_name", None)]
    for name in ("urdf", "mjcf"):
        p = getattr(cfg, name, None)
        if p is None:
            continue
        p = Path(p)
        try:
            st = p.stat()
            out.append((name, str(p.resolve()), st.st_size, st.st_mtime_ns))
        except OSError:
            out.append((name, str(p), None))
    return tuple(out)


def cached_robot(name_or_path: str | Path):
    """:func:`armservo.robot.load_robot` of ``name_or_path``, built once per process: a
    deep copy of the robot built the first time (its own model and ``Data``), for a
    config whose file and model files are unchanged.

    The config is read again every time (its errors are the same as
    :func:`~armservo.robot.load_robot`'s); the key is its parsed contents, exactly, and
    the model files' stamps.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        A shipped robot name or a TOML path.

    Returns
    -------
    Robot
        A robot no other run shares.

    Raises
    ------
    ConfigError
        As :func:`~armservo.robot.load_robot`.
    """
    from armservo.robot.config import load_robot_config
    from armservo.robot.model import Robot

    cfg = load_robot_config(name_or_path)
    try:
        key = fingerprint("robot", cfg, _source_stamp(cfg))
    except Unkeyable:
        key = None
    pristine = ROBOTS.get(key)
    if pristine is None:
        robot = Robot.from_config(cfg)
        if key is None:
            return robot
        ROBOTS.put(key, _copy(robot))  # kept apart from the one this run gets
        return robot
    return _copy(pristine)


def _read_only_arrays(x, found: dict, depth: int = 0) -> dict:
    """``{id: array}`` of the read-only arrays in ``x`` (dataclasses, containers)."""
    if isinstance(x, np.ndarray):
        if not x.flags.writeable:
            found[id(x)] = x
    elif depth < 6 and dataclasses.is_dataclass(x) and not isinstance(x, type):
        for f in dataclasses.fields(x):
            _read_only_arrays(getattr(x, f.name), found, depth + 1)
    elif depth < 6 and isinstance(x, list | tuple | dict):
        for v in (x.values() if isinstance(x, dict) else x):
            _read_only_arrays(v, found, depth + 1)
    return found


def _copy(robot):
    """A deep copy of ``robot`` that shares its read-only arrays (the config's camera
    ``A`` and home): a copy would make them writeable, another type for the kernels that
    take them."""
    return copy.deepcopy(robot, _read_only_arrays(vars(robot), {}))


def clear() -> None:
    """Empty every cache of this module (the next build computes everything again)."""
    for c in (ROBOTS, TAUGHT, REACHED):
        c.clear()


def stats() -> dict:
    """``{cache: {"entries", "hits", "misses"}}`` of this process."""
    return {name: {"entries": len(c), "hits": c.hits, "misses": c.misses}
            for name, c in (("robots", ROBOTS), ("taught", TAUGHT), ("reached", REACHED))}
