"""A run's signals: the log, in chunks of at most one second of simulated time.

Each chunk is a ``.npy`` file of rows (ticks) by columns, written to a temporary name and
renamed, so a killed process loses at most the chunk being written. In a folder removed
after use (:func:`~armservo.sim.files.scratch`: a sweep's run) the chunks stay in memory,
up to :data:`MEMORY_LIMIT` bytes, and are written only beyond it. ``columns.json``
names the column blocks. Signals computed after the run (ground truth) are a second
series of chunks (``truth_*.npy``) with their own columns. :func:`load_signals` reads it
all.
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from armservo.errors import OutputError
from armservo.sim.files import atomic_write, describe, in_scratch

__all__ = ["ChunkWriter", "MEMORY_LIMIT", "load_signals", "iter_chunks", "kept_ticks"]

MEMORY_LIMIT = 1 << 28
"""Bytes of chunks a writer keeps in memory inside :func:`~armservo.sim.files.scratch`."""


def kept_ticks(rows: int) -> str:
    """``"ticks 0..N-1"``, or ``"none"``."""
    return f"ticks 0..{rows - 1}" if rows else "none"




class ChunkWriter:
    """Writes a log's rows as chunk files ``<prefix>_NNNNNN.npy`` under ``folder``.

    Parameters
    ----------
    folder : path
        The ``signals`` folder (created).
    columns : dict of str to [offset, shape]
        The column blocks of a row.
    width : int
        Columns of a row.
    prefix : str
        ``"chunk"`` for the logged signals, ``"truth"`` for those computed after the run.

    Raises
    ------
    OutputError
        The folder or ``columns.json`` cannot be written.
    """

    def __init__(self, folder: str | Path, columns: dict[str, tuple[int, tuple[int, ...]]],
                 width: int, prefix: str = "chunk") -> None:
        self.folder, self.prefix, self.width = Path(folder), prefix, int(width)
        self.rows = 0  # rows written so far
        self.chunks = 0
        self._memory: list[np.ndarray] | None = [] if in_scratch() else None
        self._bytes = 0
        meta = {"width": self.width,
                "columns": {k: [int(c), list(s)] for k, (c, s) in columns.items()}}
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            atomic_write(self.folder / f"{prefix}_columns.json", json.dumps(meta).encode())
        except OSError as err:
            raise OutputError(f"cannot write the signals in {self.folder}: "
                              f"{describe(err)}") from err

    def write(self, rows: np.ndarray, first: int) -> None:
        """Append a chunk of rows whose first row is tick ``first``.

        Raises
        ------
        OutputError
            The chunk cannot be written; the earlier chunks are kept.
        """
        rows = np.ascontiguousarray(rows, dtype=np.float64)
        if self._memory is not None and self._bytes + rows.nbytes > MEMORY_LIMIT:
            kept, self._memory = self._memory, None
            for k, chunk in enumerate(kept):  # beyond the limit: to disk after all
                self._save(k, chunk, sum(len(c) for c in kept[:k]))
        if self._memory is not None:
            self._memory.append(rows.copy())  # the log reuses its buffer
            self._bytes += rows.nbytes
        else:
            self._save(self.chunks, rows, self.rows)
        self.rows += len(rows)
        self.chunks += 1

    def _save(self, k: int, rows: np.ndarray, before: int) -> None:
        """Chunk ``k`` to its file (``before``: the rows written ahead of it)."""
        path = self.folder / f"{self.prefix}_{k:06d}.npy"
        buf = io.BytesIO()
        np.save(buf, rows)
        try:
            atomic_write(path, buf.getbuffer())
        except OSError as err:
            raise OutputError(f"cannot write {path.name}: {describe(err, self.folder)} "
                              f"(signals kept: {kept_ticks(before)})") from err

    def written(self) -> Iterator[np.ndarray]:
        """The chunks written so far, in order (from memory, else their files)."""
        if self._memory is not None:
            yield from self._memory
        else:
            yield from iter_chunks(self.folder, self.prefix)


def _meta(folder: Path, prefix: str) -> dict | None:
    path = folder / f"{prefix}_columns.json"
    return json.loads(path.read_text()) if path.exists() else None


def iter_chunks(folder: str | Path, prefix: str = "chunk") -> Iterator[np.ndarray]:
    """The chunk arrays of a ``signals`` folder, in order (one in memory at a time)."""
    folder = Path(folder)
    k = 0
    while (path := folder / f"{prefix}_{k:06d}.npy").exists():
        yield np.load(path)
        k += 1


def _split(rows: np.ndarray, meta: dict) -> dict[str, np.ndarray]:
    out = {}
    for name, (c, shape) in meta["columns"].items():
        out[name] = rows[:, c:c + math.prod(shape)].reshape(len(rows), *shape)
    return out


def load_signals(path: str | Path) -> dict[str, np.ndarray]:
    """Every signal of a run, one row per tick: the logged ones and those computed after
    the run. Poses are ``[x, y, z, qx, qy, qz, qw]``.

    Parameters
    ----------
    path : path
        The run folder (or its ``signals`` folder).

    Returns
    -------
    dict of str to numpy.ndarray
        Chunks that were never completed (a killed run) are simply absent; empty when no
        signal was written at all.
    """
    from armservo.sim.log import POSES, pose_rows_to_xyzquat

    folder = Path(path)
    if (folder / "signals").is_dir():
        folder = folder / "signals"
    out: dict[str, np.ndarray] = {}
    for prefix in ("chunk", "truth"):
        meta = _meta(folder, prefix)
        if meta is None:
            continue
        parts = list(iter_chunks(folder, prefix))
        rows = np.concatenate(parts) if parts else np.zeros((0, meta["width"]))
        for name, block in _split(rows, meta).items():
            out[name] = pose_rows_to_xyzquat(block) if name in POSES and prefix == "chunk" \
                else block
    n = len(out["t"]) if "t" in out else 0
    return {k: v[:n] for k, v in out.items()}  # truth chunks may trail a killed run
