"""One-line error messages from parsers that print or raise several lines.

urdfdom (Pinocchio's URDF parser) prints its parse errors on the process's stderr from
C++, and MuJoCo's messages hold newlines; :func:`capture_stderr` catches the former and
:func:`one_line` folds either into the one line of a :class:`~armservo.errors.ConfigError`.
MuJoCo writes its warnings to ``MUJOCO_LOG.TXT`` in the working folder unless a warning
handler is installed: :func:`quiet_mujoco` installs one that logs them instead.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import tempfile
from collections.abc import Iterator

__all__ = ["capture_stderr", "one_line", "quiet_mujoco"]

_LOG = logging.getLogger("armservo.mujoco")
_MUJOCO_QUIET = False


def one_line(text: object, limit: int = 400) -> str:
    """``text`` with every run of whitespace (newlines too) one space, at most ``limit``
    characters; control characters are dropped."""
    s = " ".join("".join(c if c.isprintable() else " " for c in str(text)).split())
    return s if len(s) <= limit else s[:limit - 3] + "..."


def first_error_line(captured: str) -> str:
    """The first useful line of what a parser printed (``Error: ...`` preferred)."""
    lines = [ln.strip() for ln in captured.splitlines() if ln.strip()]
    for ln in lines:
        if "error" in ln.lower() and not ln.lower().startswith("at line"):
            return one_line(ln, 200)
    return one_line(lines[0], 200) if lines else ""


@contextlib.contextmanager
def capture_stderr() -> Iterator[list[str]]:
    """Catch what C++ code prints on file descriptor 2 inside the block.

    Yields a list that holds the captured text (one string) after the block. Where fd 2
    cannot be redirected, nothing is captured and the list holds ``""``.
    """
    out: list[str] = []
    fd = 2  # C++ writes there, whatever sys.stderr is
    try:
        saved = os.dup(fd)
    except OSError:
        out.append("")
        yield out
        return
    with tempfile.TemporaryFile() as tmp:
        with contextlib.suppress(Exception):
            sys.stderr.flush()
        os.dup2(tmp.fileno(), fd)
        try:
            yield out
        finally:
            with contextlib.suppress(Exception):
                sys.stderr.flush()
            os.dup2(saved, fd)
            os.close(saved)
            tmp.seek(0)
            out.append(tmp.read().decode("utf-8", "replace"))


def _mujoco_warning(message: str) -> None:
    _LOG.warning("MuJoCo: %s", one_line(message))


def quiet_mujoco() -> None:
    """Install a MuJoCo warning handler (once per process) that logs its warnings on the
    ``armservo.mujoco`` logger instead of writing ``MUJOCO_LOG.TXT`` into the working
    folder. MuJoCo's errors are Python exceptions already."""
    global _MUJOCO_QUIET
    if _MUJOCO_QUIET:
        return
    import mujoco

    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(_mujoco_warning)
    _MUJOCO_QUIET = True
