"""Signal log of a run: one preallocated row per tick, named column blocks, one ``.npz``.

Every signal is a block of columns of one 2-D buffer, so compiled kernels write a whole
tick with one array argument and the column offsets of :attr:`SignalLog.offsets`. Poses
are stored as the 3x4 matrix ``[R | x]`` (no quaternion per tick) and read back as
``[x, y, z, qx, qy, qz, qw]`` (pinocchio's order).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["SignalLog", "POSES"]

POSES = ("camera_pose", "body_pose")  # stored (3, 4), read (7,)


def _xyzquat(M: np.ndarray) -> np.ndarray:
    from armservo.sim.truth import quaternions

    q = quaternions(np.ascontiguousarray(M[:, :, :3]))  # (2-15) of R: Hamilton of R^T
    return np.column_stack((M[:, :, 3], -q[:, 1:], q[:, :1]))


class SignalLog:
    """Fixed-capacity log of named signals, one row per tick.

    Parameters
    ----------
    capacity : int
        Maximum number of ticks.
    shapes : dict of str to tuple
        Shape of one sample of each signal (``()`` for scalars), in column order.
    """

    def __init__(self, capacity: int, shapes: dict[str, tuple[int, ...]]):
        self.capacity = int(capacity)
        self.shapes: dict[str, tuple[int, ...]] = {}
        self.columns: dict[str, int] = {}
        width = 0
        for name, shape in shapes.items():
            self.shapes[name] = (3, 4) if name in POSES else tuple(shape)
            self.columns[name] = width
            width += math.prod(self.shapes[name])
        self.width = width
        self.buffer = np.full((self.capacity, width), np.nan)
        self.extra: dict[str, np.ndarray] = {}
        self.n = 0

    def offsets(self, names: list[str]) -> np.ndarray:
        """Column offsets of ``names`` (-1 for a signal the log does not have)."""
        return np.array([self.columns.get(k, -1) for k in names], dtype=np.int64)

    def append(self, **values) -> None:
        """Store one tick; signals not given stay NaN."""
        if self.n >= self.capacity:
            return
        row = self.buffer[self.n]
        for name, v in values.items():
            c = self.columns[name]
            row[c:c + math.prod(self.shapes[name])] = np.ravel(v)
        self.n += 1

    def add(self, name: str, values: np.ndarray) -> None:
        """Add a signal computed after the run (one row per stored tick)."""
        self.extra[name] = np.asarray(values, dtype=float)[: self.n]

    def __getitem__(self, name: str) -> np.ndarray:
        if name in self.extra:
            return self.extra[name]
        c, shape = self.columns[name], self.shapes[name]
        block = self.buffer[: self.n, c:c + math.prod(shape)].reshape(self.n, *shape)
        return _xyzquat(block) if name in POSES else block

    def __contains__(self, name: str) -> bool:
        return name in self.columns or name in self.extra

    def names(self) -> list[str]:
        """Every signal, logged and added."""
        return [*self.columns, *self.extra]

    def last(self, name: str) -> np.ndarray:
        """The last stored sample of a signal."""
        return self[name][-1]

    def save(self, path: Path, **extra) -> Path:
        """Write every signal (trimmed to the ticks run) and extra arrays to ``path``."""
        arrays = {k: self[k] for k in self.names()}
        arrays.update({k: np.asarray(v) for k, v in extra.items()})
        np.savez_compressed(path, **arrays)
        return Path(path)
