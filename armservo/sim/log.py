"""Signal log of a run: preallocated arrays, saved as one ``.npz``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["SignalLog"]


class SignalLog:
    """Fixed-capacity log of named signals, one row per tick.

    Parameters
    ----------
    capacity : int
        Maximum number of ticks.
    shapes : dict of str to tuple
        Shape of one sample of each signal (``()`` for scalars).
    """

    def __init__(self, capacity: int, shapes: dict[str, tuple[int, ...]]):
        self.capacity = int(capacity)
        self.data = {k: np.full((self.capacity, *s), np.nan) for k, s in shapes.items()}
        self.n = 0

    def append(self, **values) -> None:
        """Store one tick; signals not given stay NaN."""
        if self.n >= self.capacity:
            return
        k = self.n
        for name, v in values.items():
            self.data[name][k] = v
        self.n += 1

    def add(self, name: str, values: np.ndarray) -> None:
        """Add a signal computed after the run (one row per stored tick)."""
        values = np.asarray(values, dtype=float)
        full = np.full((self.capacity, *values.shape[1:]), np.nan)
        full[: self.n] = values[: self.n]
        self.data[name] = full

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name][: self.n]

    def __contains__(self, name: str) -> bool:
        return name in self.data

    def last(self, name: str) -> np.ndarray:
        """The last stored sample of a signal."""
        return self.data[name][self.n - 1]

    def save(self, path: Path, **extra) -> Path:
        """Write every signal (trimmed to the ticks run) and extra arrays to ``path``."""
        arrays = {k: v[: self.n] for k, v in self.data.items()}
        arrays.update({k: np.asarray(v) for k, v in extra.items()})
        np.savez_compressed(path, **arrays)
        return Path(path)
