"""The run folder, written so that a fault loses as little as possible.

- :class:`RunFolder`: one run, one folder. A non-empty folder is refused unless
  ``overwrite``, which only ever empties a folder whose summary marks an armservo run,
  and removes only what armservo writes; an empty path, ``.``, ``..``, the home folder
  or a file system root is refused. Without a path every run gets
  ``runs/NAME/YYYYMMDD-HHMMSS`` and ``runs/NAME/latest`` points at it.
  :meth:`RunFolder.check` checks all of it before anything is created or removed.
- ``summary.json`` is written atomically (a temporary file, then a rename). A provisional
  one (``status: "running"``) is written first, padded to :data:`SUMMARY_RESERVE` bytes
  (one block of the file system when less is free): when the disk is full the final
  summary overwrites it in place (its essential keys if it is larger), so it is never
  missing once the provisional one was written.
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

from armservo.errors import OutputError, UnsafeOutputPathError

__all__ = ["RunFolder", "ChunkWriter", "load_signals", "iter_chunks", "kept_ticks",
           "finite_summary", "SUMMARY_RESERVE", "ARTIFACTS"]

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


ARTIFACTS = ("summary.json", "signals", "replay.html", "camera.mp4", "comparison.json",
             "comparison.csv", "comparison.md", ".armservo-write-test")
"""What armservo writes in a run (or comparison) folder, besides ``*.png``, ``*.avi`` and
its own temporary files; ``--overwrite`` removes these and nothing else."""


def _marked(folder: Path) -> bool:
    """Whether ``folder`` holds an armservo run or comparison (its summary says so)."""
    for name, keys in (("summary.json", ("scenario", "status", "started")),
                       ("comparison.json", ("scenario", "controllers", "rows"))):
        path = folder / name
        if path.is_file():
            try:
                doc = json.loads(path.read_text())
            except (OSError, ValueError):
                continue
            if isinstance(doc, dict) and (doc.get("armservo_run") is True
                                          or all(k in doc for k in keys)):
                return True
    return False


def _ours(child: Path) -> bool:
    name = child.name
    if child.is_symlink() or not (child.is_dir() or child.is_file()):
        return False
    if child.is_dir():  # the signals, or a comparison's run of one controller
        return name == "signals" or (not name.startswith(".") and _marked(child))
    return name in ARTIFACTS or name.endswith((".png", ".avi", ".mp4.partial",
                                               ".avi.partial")) or (
        name.startswith(".") and name.endswith(".tmp"))


def _unsafe(path: Path) -> str | None:
    """Why ``path`` must never be a run folder, or None."""
    if str(path).strip() == "":
        return "an empty path is the working directory"
    try:
        full = path.expanduser().resolve()
        cwd, home = Path.cwd().resolve(), Path.home().resolve()
    except (OSError, RuntimeError) as err:
        return f"it cannot be resolved ({err})"
    if full == Path(full.anchor):
        return "it is a file system root"
    if full == home:
        return "it is the home folder"
    if full == cwd or full in cwd.parents:
        return "it is the working directory or one of its parents"
    if full.is_dir() and os.path.ismount(full):
        return "it is a file system root (a mount point)"
    return None


class RunFolder:
    """The folder of one run.

    Parameters
    ----------
    path : path
        The folder; created (with its parents) if missing.
    overwrite : bool
        Empty a folder that holds an earlier armservo run first instead of refusing it.

    Attributes
    ----------
    finalized : bool
        A final (not provisional) summary has been written.

    Raises
    ------
    UnsafeOutputPathError
        An empty path, ``.``, ``..``, the home folder or a file system root; with
        ``overwrite``, a non-empty folder whose summary does not mark an armservo run.
    OutputError
        The path is a file or lies under one, the folder is not empty (without
        ``overwrite``), or it cannot be written.
    """

    def __init__(self, path: str | Path, overwrite: bool = False) -> None:
        self.check(path, overwrite)
        self.path = Path(path)
        self.finalized = False
        p = self.path
        if p.is_dir() and any(p.iterdir()):
            self._empty()
        try:
            p.mkdir(parents=True, exist_ok=True)
            probe = p / ".armservo-write-test"
            probe.write_bytes(b"x")
            probe.unlink()
        except OSError as err:
            raise OutputError(f"cannot write the run folder {p}: {_describe(err)}") from err

    @staticmethod
    def check(path: str | Path, overwrite: bool = False) -> None:
        """Everything :class:`RunFolder` checks, without creating or removing anything.

        Raises
        ------
        UnsafeOutputPathError, OutputError
            See :class:`RunFolder`.
        """
        why = "an empty path is the working directory" \
            if isinstance(path, str) and not path.strip() else _unsafe(Path(path))
        if why is not None:
            raise UnsafeOutputPathError(f"--out {str(path)!r} is refused: {why}; choose a "
                                        "new or empty folder for the run")
        p = Path(path)
        for parent in [p, *p.parents]:
            if parent.exists() and not parent.is_dir():
                raise OutputError(f"--out {p}: {parent} is a file, not a folder")
        if p.is_dir() and any(p.iterdir()):
            if not overwrite:
                raise OutputError(f"--out {p} is not empty: it holds another run; pass "
                                  "--overwrite to replace it, or choose another folder")
            if not _marked(p):
                raise UnsafeOutputPathError(
                    f"--out {p} is not empty and holds no armservo run (no summary.json "
                    "that marks one): --overwrite only replaces an earlier run; choose "
                    "another folder")
        base = next((q for q in [p, *p.parents] if q.exists()), Path("."))
        if not os.access(base, os.W_OK | os.X_OK):
            raise OutputError(f"cannot write the run folder {p}: permission denied "
                              f"(read-only or not writable: {base})")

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
        """Remove what an earlier armservo run wrote here (nothing else)."""
        try:
            for child in self.path.iterdir():
                if not _ours(child):
                    continue
                if child.is_dir():
                    shutil.rmtree(child)
                else:
                    child.unlink()
        except OSError as err:
            raise OutputError(f"cannot empty {self.path} for --overwrite: "
                              f"{_describe(err)}") from err

    def __truediv__(self, name: str) -> Path:
        return self.path / name

    def write_summary(self, summary: dict, provisional: bool = False) -> dict:
        """Write ``summary.json`` atomically; ``provisional``: padded to
        :data:`SUMMARY_RESERVE` bytes (or, when that much is not free, to one block of the
        file system). On a full disk the final summary overwrites the provisional one in
        place; if it is larger, its essential keys do.

        Non-finite numbers are written as null, their keys listed under ``nonfinite``;
        ``armservo_run: true`` marks the folder as armservo's.

        Returns
        -------
        dict
            The summary as written.

        Raises
        ------
        OutputError
            Neither way worked.
        """
        summary = finite_summary({"armservo_run": True, **summary})
        data = json.dumps(summary, indent=2, allow_nan=False).encode()
        path = self.path / "summary.json"
        pads = [SUMMARY_RESERVE, _block_size(self.path), 0] if provisional else [0]
        first = None
        for pad in pads:
            try:
                _atomic_write(path, data + b" " * max(0, pad - len(data)))
                self.finalized = self.finalized or not provisional
                return summary
            except OSError as err:
                first = first or err
        if not provisional and self._in_place(path, summary, data):
            self.finalized = True
            return summary
        raise OutputError(f"cannot write {path}: {_describe(first)}") from first

    @staticmethod
    def _in_place(path: Path, summary: dict, data: bytes) -> bool:
        """Overwrite the provisional summary within its blocks: the whole summary, or, if
        it does not fit, its essential keys (``truncated: true``)."""
        try:
            size = path.stat().st_size if path.exists() else 0
        except OSError:
            return False
        if len(data) > size:
            short = {k: summary[k] for k in _ESSENTIAL if k in summary}
            data = json.dumps({**short, "truncated": True}, indent=1).encode()
        if len(data) > size:
            return False
        try:
            with open(path, "r+b") as f:
                f.write(data + b" " * (size - len(data)))
                f.flush()
                os.fsync(f.fileno())
            return True
        except OSError:
            return False


_ESSENTIAL = ("armservo_run", "scenario", "robot", "controller", "status", "signal", "ticks",
              "duration_s", "started", "folder", "output_error", "lost", "nonfinite")


def _block_size(folder: Path) -> int:
    try:
        return int(os.statvfs(folder).f_bsize)
    except (OSError, AttributeError):
        return 4096


def finite_summary(summary: dict) -> dict:
    """``summary`` made JSON-safe: numpy scalars and arrays as numbers and lists,
    non-finite floats as None, and the dotted keys of those under ``nonfinite``."""
    bad: list[str] = []

    def clean(x, key: str):
        if isinstance(x, np.ndarray):
            x = x.tolist()
        elif isinstance(x, np.generic):
            x = x.item()
        if isinstance(x, float):
            if math.isfinite(x):
                return x
            bad.append(key)
            return None
        if isinstance(x, dict):
            return {str(k): clean(v, f"{key}.{k}" if key else str(k)) for k, v in x.items()}
        if isinstance(x, list | tuple):
            return [clean(v, f"{key}[{i}]") for i, v in enumerate(x)]
        if x is None or isinstance(x, str | int | bool):
            return x
        return str(x)

    out = clean({k: v for k, v in summary.items() if k != "nonfinite"}, "")
    earlier = summary.get("nonfinite") or []
    bad = list(dict.fromkeys([*earlier, *bad]))
    if bad:
        out["nonfinite"] = bad
    return out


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
