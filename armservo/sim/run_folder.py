"""The run folder: one run, one folder, and nothing but armservo's files removed.

A non-empty folder is refused unless ``overwrite``, which only ever empties a folder
whose summary marks an armservo run, and removes only what armservo writes; an empty
path, ``.``, ``..``, the home folder or a file system root is refused. Without a path
every run gets ``runs/NAME/YYYYMMDD-HHMMSS`` and ``runs/NAME/latest`` points at it.
:meth:`RunFolder.check` checks all of it before anything is created or removed.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import time
from pathlib import Path

from armservo.errors import OutputError, UnsafeOutputPathError
from armservo.sim.files import describe
from armservo.sim.summary_file import write_summary

__all__ = ["RunFolder", "ARTIFACTS"]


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
            raise OutputError(f"cannot write the run folder {p}: {describe(err)}") from err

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
                              f"{describe(err)}") from err

    def __truediv__(self, name: str) -> Path:
        return self.path / name

    def write_summary(self, summary: dict, provisional: bool = False) -> dict:
        """Write ``summary.json`` (:func:`armservo.sim.summary_file.write_summary`);
        a final one sets :attr:`finalized`.

        Raises
        ------
        OutputError
            It cannot be written, in place either.
        """
        summary = write_summary(self.path, summary, provisional)
        self.finalized = self.finalized or not provisional
        return summary
