"""The run folder, written so that a fault loses as little as possible.

- :class:`RunFolder`: one run, one folder. A non-empty folder is refused unless
  ``overwrite``; without a path every run gets ``runs/NAME/YYYYMMDD-HHMMSS`` and
  ``runs/NAME/latest`` points at it. Writability is checked when it is created.
- ``summary.json`` is written atomically (a temporary file, then a rename). A provisional
  one (``status: "running"``) is written first, padded to :data:`SUMMARY_RESERVE` bytes:
  when the disk is full the final summary overwrites it in place, so it is never missing.
- ``signals/``: the log, in chunks of at most one second of simulated time. Each chunk is
  a ``.npy`` file of rows (ticks) by columns, written to a temporary name and renamed, so
  a killed process loses at most the chunk being written. ``columns.json`` names the
  column blocks. Signals computed after the run (ground truth) are a second series of
  chunks (``truth_*.npy``) with their own columns. :func:`load_signals` reads it all.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import shutil
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from armservo.errors import OutputError

__all__ = ["RunFolder", "ChunkWriter", "load_signals", "iter_chunks", "kept_ticks",
           "SUMMARY_RESERVE"]

SUMMARY_RESERVE = 1 << 14
"""Bytes the provisional summary occupies, so that the final one fits in place."""


def _describe(err: OSError, path: Path | None = None) -> str:
    full = err.errno == errno.ENOSPC or (err.errno is None and "written" in str(err))
    if not full and err.errno is None and path is not None:  # numpy's short write
        with contextlib.suppress(OSError):
            full = shutil.disk_usage(path).free < 1 << 16
    if full:
        return "the disk is full"
    if err.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return "permission denied (read-only or not writable)"
    return err.strerror or str(err)


def kept_ticks(rows: int) -> str:
    """``"ticks 0..N-1"``, or ``"none"``."""
    return f"ticks 0..{rows - 1}" if rows else "none"


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


class RunFolder:
    """The folder of one run.

    Parameters
    ----------
    path : path
        The folder; created (with its parents) if missing.
    overwrite : bool
        Empty a non-empty folder first instead of refusing it.

    Raises
    ------
    OutputError
        The path is a file or lies under one, the folder is not empty (without
        ``overwrite``), or it cannot be written.
    """

    def __init__(self, path: str | Path, overwrite: bool = False) -> None:
        self.path = Path(path)
        p = self.path
        for parent in [p, *p.parents]:
            if parent.exists() and not parent.is_dir():
                raise OutputError(f"--out {p}: {parent} is a file, not a folder")
        if p.is_dir() and any(p.iterdir()):
            if not overwrite:
                raise OutputError(f"--out {p} is not empty: it holds another run; pass "
                                  "--overwrite to replace it, or choose another folder")
            self._empty()
        try:
            p.mkdir(parents=True, exist_ok=True)
            probe = p / ".armservo-write-test"
            probe.write_bytes(b"x")
            probe.unlink()
        except OSError as err:
            raise OutputError(f"cannot write the run folder {p}: {_describe(err)}") from err

    @classmethod
    def fresh(cls, root: str | Path, name: str) -> RunFolder:
        """A new folder ``root/name/YYYYMMDD-HHMMSS`` (a suffix if taken) and the
        ``root/name/latest`` link to it.

        Raises
        ------
        OutputError
            See :class:`RunFolder`.
        """
        base = Path(root) / name
        stamp = time.strftime("%Y%m%d-%H%M%S")
        path, k = base / stamp, 1
        while path.exists():
            path, k = base / f"{stamp}-{k}", k + 1
        folder = cls(path)
        link = base / "latest"
        with contextlib.suppress(OSError):  # a convenience only (not on every filesystem)
            tmp = base / ".latest.tmp"
            if tmp.is_symlink() or tmp.exists():
                tmp.unlink()
            tmp.symlink_to(path.name, target_is_directory=True)
            os.replace(tmp, link)
        return folder

    def _empty(self) -> None:
        try:
            for child in self.path.iterdir():
                if child.is_dir() and not child.is_symlink():
                    shutil.rmtree(child)
                else:
                    child.unlink()
        except OSError as err:
            raise OutputError(f"cannot empty {self.path} for --overwrite: "
                              f"{_describe(err)}") from err

    def __truediv__(self, name: str) -> Path:
        return self.path / name

    def write_summary(self, summary: dict, provisional: bool = False) -> None:
        """Write ``summary.json`` atomically; ``provisional``: padded to
        :data:`SUMMARY_RESERVE` bytes. On a full disk the final summary overwrites the
        provisional one in place.

        Raises
        ------
        OutputError
            Neither way worked.
        """
        data = json.dumps(summary, indent=2, allow_nan=False).encode()
        path = self.path / "summary.json"
        if provisional:
            data += b" " * max(0, SUMMARY_RESERVE - len(data))
        try:
            _atomic_write(path, data)
            return
        except OSError as err:
            first = err
        try:  # in place, within the provisional file's blocks
            if path.exists() and path.stat().st_size >= len(data):
                with open(path, "r+b") as f:
                    f.write(data + b" " * (path.stat().st_size - len(data)))
                    f.flush()
                    os.fsync(f.fileno())
                return
        except OSError:
            pass
        raise OutputError(f"cannot write {path}: {_describe(first)}") from first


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
        meta = {"width": self.width,
                "columns": {k: [int(c), list(s)] for k, (c, s) in columns.items()}}
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            _atomic_write(self.folder / f"{prefix}_columns.json", json.dumps(meta).encode())
        except OSError as err:
            raise OutputError(f"cannot write the signals in {self.folder}: "
                              f"{_describe(err)}") from err

    def write(self, rows: np.ndarray, first: int) -> None:
        """Append a chunk of rows whose first row is tick ``first``.

        Raises
        ------
        OutputError
            The chunk cannot be written; the earlier chunks are kept.
        """
        path = self.folder / f"{self.prefix}_{self.chunks:06d}.npy"
        tmp = path.with_name(f".{path.name}.tmp")
        try:
            with open(tmp, "wb") as f:
                np.save(f, np.ascontiguousarray(rows, dtype=np.float64))
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except OSError as err:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise OutputError(f"cannot write {path.name}: {_describe(err, self.folder)} "
                              f"(signals kept: {kept_ticks(self.rows)})") from err
        self.rows += len(rows)
        self.chunks += 1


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
