"""Signal log of a run: one preallocated row per tick, named column blocks.

Every signal is a block of columns of one 2-D buffer, so compiled kernels write a whole
tick with one array argument and the column offsets of :attr:`SignalLog.offsets`. Poses
are stored as the 3x4 matrix ``[R | x]`` (no quaternion per tick) and read back as
``[x, y, z, qx, qy, qz, qw]`` (pinocchio's order).

With a ``sink`` the buffer holds one chunk: when it is full, :meth:`SignalLog.flush`
hands the rows to the sink (:class:`~armservo.sim.signals.ChunkWriter`) and starts the
next chunk at tick :attr:`SignalLog.base`, so memory does not grow with the run.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["SignalLog", "POSES", "pose_rows_to_xyzquat"]

POSES = ("camera_pose", "body_pose")  # stored (3, 4), read (7,)


def pose_rows_to_xyzquat(M: np.ndarray) -> np.ndarray:
    """``[x, y, z, qx, qy, qz, qw]`` rows of stored ``[R | x]`` poses (K, 3, 4)."""
    from armservo.sim.truth import quaternions

    if len(M) == 0:
        return np.zeros((0, 7))

    q = quaternions(np.ascontiguousarray(M[:, :, :3]))  # (2-15) of R: Hamilton of R^T
    return np.column_stack((M[:, :, 3], -q[:, 1:], q[:, :1]))


class SignalLog:
    """Fixed-capacity log of named signals, one row per tick.

    Parameters
    ----------
    capacity : int
        Rows of the buffer: the whole run, or one chunk with a ``sink``.
    shapes : dict of str to tuple
        Shape of one sample of each signal (``()`` for scalars), in column order.
    sink : callable, optional
        ``sink(rows, first_tick)``: receives each full chunk (:meth:`flush`).
    """

    def __init__(self, capacity: int, shapes: dict[str, tuple[int, ...]], sink=None):
        self.capacity = int(capacity)
        self.sink = sink
        self.base = 0  # the tick of row 0
        self.prev: dict[str, np.ndarray] = {}  # last rows of the previous chunk (truth)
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
        self._poses: dict[str, np.ndarray] | None = None  # read-back logs: poses converted

    @property
    def columns_meta(self) -> dict[str, tuple[int, tuple[int, ...]]]:
        """Offset and stored shape of every column block (for the chunk files)."""
        return {k: (c, self.shapes[k]) for k, c in self.columns.items()}

    @property
    def ticks(self) -> int:
        """Ticks logged so far, flushed chunks included."""
        return self.base + self.n

    def flush(self, keep: bool = False) -> None:
        """Hand the rows of this chunk to the sink and start the next (``keep``: leave
        them in the buffer too, e.g. after the last chunk)."""
        if self.sink is not None and self.n:
            self.sink(self.buffer[: self.n], self.base)
        if not keep:
            self.base += self.n
            self.n = 0
            self.extra.clear()

    @classmethod
    def of_rows(cls, rows: np.ndarray, columns: dict, base: int) -> SignalLog:
        """A log over stored rows (a chunk read back) whose first row is tick ``base``."""
        log = cls.__new__(cls)
        log.capacity, log.sink, log.base, log.prev = len(rows), None, int(base), {}
        log.shapes = {k: tuple(shape) for k, (_, shape) in columns.items()}
        log.columns = {k: int(c) for k, (c, _) in columns.items()}
        log.width = rows.shape[1]
        log.buffer, log.extra, log.n = rows, {}, len(rows)
        log._poses = {}  # stored rows do not change: each pose signal converted once
        return log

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
        if name not in POSES:
            return block
        if self._poses is None:
            return pose_rows_to_xyzquat(block)
        if name not in self._poses:
            self._poses[name] = pose_rows_to_xyzquat(block)
            self._poses[name].flags.writeable = False  # shared by every reader
        return self._poses[name]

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
