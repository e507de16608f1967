"""The sweep folder (``--out``): checked before anything is created or runs."""

from __future__ import annotations

import os
from pathlib import Path

from armservo.errors import OutputError, UnsafeOutputPathError

__all__ = ["SWEEP_FILES", "check_out", "is_sweep_folder"]

SWEEP_FILES = (".lock", "rows.jsonl", "spec.toml", "results.parquet")
"""Files that mark a folder as a sweep's (``.lock`` is written first)."""


def is_sweep_folder(folder: Path) -> bool:
    """Whether ``folder`` holds a sweep's files (a sweep may resume in it)."""
    return any((folder / f).is_file() for f in SWEEP_FILES)


def check_out(folder: str | Path) -> Path:
    """``folder`` if a sweep may write it: a new folder that can be created, an empty one,
    or one of a sweep (resumed).

    Parameters
    ----------
    folder : path
        The sweep folder.

    Returns
    -------
    Path

    Raises
    ------
    OutputError
        A file in the way (the folder or one of its parents), a parent that is not
        writable.
    UnsafeOutputPathError
        An empty path, or a non-empty folder that holds no sweep (armservo writes and
        cleans files in it).
    """
    if str(folder).strip() == "":
        raise UnsafeOutputPathError("--out: an empty path")
    p = Path(folder).expanduser()
    if p.exists():
        if not p.is_dir():
            raise OutputError(f"cannot use {p} as the sweep folder: it is a file, not a "
                              "folder (nothing was written)")
        if not os.access(p, os.W_OK | os.X_OK):
            raise OutputError(f"cannot write the sweep folder {p}: permission denied "
                              "(nothing was written)")
        if any(p.iterdir()) and not is_sweep_folder(p):
            raise UnsafeOutputPathError(
                f"{p} is not empty and holds no armservo sweep (no "
                f"{', '.join(SWEEP_FILES)}); give a new or empty folder, or the folder of "
                "the sweep to resume")
        return p
    parent = p.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(f"cannot create the sweep folder {p}: {parent} is a file, not a "
                          "folder (nothing was written)")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"cannot create the sweep folder {p}: {parent} is not writable "
                          "(nothing was written)")
    return p
