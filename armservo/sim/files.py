"""Files written so that a fault loses as little as possible: an atomic write (a
temporary file, fsync, then a rename), and an ``OSError`` said in words. Inside
:func:`scratch` the writes skip fsync (a folder removed after use: a sweep's run), and
the signal chunks stay in memory (:class:`~armservo.sim.signals.ChunkWriter`)."""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
from pathlib import Path

__all__ = ["atomic_write", "describe", "durable", "in_scratch", "scratch"]

_DURABLE = [True]  # fsync before rename (False inside scratch())


def describe(err: OSError, path: Path | None = None) -> str:
    """What went wrong, in words: a full disk (``path``: where to look for one when
    numpy wrote short), a permission, or the system's message."""
    full = err.errno == errno.ENOSPC or (err.errno is None and "written" in str(err))
    if not full and err.errno is None and path is not None:  # numpy's short write
        with contextlib.suppress(OSError):
            full = shutil.disk_usage(path).free < 1 << 16
    if full:
        return "the disk is full"
    if err.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return "permission denied (read-only or not writable)"
    return err.strerror or str(err)


@contextlib.contextmanager
def scratch():
    """Writes in this block are atomic but not fsynced: for a folder that is removed
    when the block's work is done (a sweep's temporary run folder), where surviving a
    power cut is of no use."""
    old = _DURABLE[0]
    _DURABLE[0] = False
    try:
        yield
    finally:
        _DURABLE[0] = old


def in_scratch() -> bool:
    """Whether the writes are for a folder removed after use (inside :func:`scratch`)."""
    return not _DURABLE[0]


def durable(f) -> None:
    """fsync the open file ``f`` (nothing inside :func:`scratch`)."""
    f.flush()
    if _DURABLE[0]:
        os.fsync(f.fileno())


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``.<name>.tmp``, fsync it and rename it to ``path``; on an
    error no temporary file is left and ``path`` is untouched."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            durable(f)
        os.replace(tmp, path)
    except OSError:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
