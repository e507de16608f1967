"""Where robot configs and the example-robot-data models are found."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from armservo.errors import ConfigError

__all__ = ["example_robot_data_share", "robot_config_dirs", "shipped_robot_configs"]


def example_robot_data_share() -> Path:
    """Return the share folder holding ``example-robot-data/`` (for ``package://`` URIs).

    Returns
    -------
    pathlib.Path
        Usually ``<site-packages>/cmeel.prefix/share``.

    Raises
    ------
    ConfigError
        If example-robot-data is not installed.
    """
    try:
        import example_robot_data

        # getModelPath returns <share>/example-robot-data/robots
        robots = Path(example_robot_data.getModelPath("ur_description")).resolve()
        if (robots / "ur_description").is_dir():
            return robots.parents[1]
    except (ImportError, OSError):
        pass
    for entry in sys.path:  # fall back on the cmeel layout of the wheel
        cand = Path(entry) / "cmeel.prefix" / "share"
        if (cand / "example-robot-data" / "robots").is_dir():
            return cand.resolve()
    raise ConfigError("cannot find the example-robot-data share folder; is it installed?")


def robot_config_dirs() -> list[Path]:
    """Return the folders searched for shipped robot configs, in priority order.

    Returns
    -------
    list of pathlib.Path
        ``$ARMSERVO_ROBOTS_DIR`` (``os.pathsep``-separated) if set, the source
        checkout's ``robots/`` and ``<sys.prefix>/share/armservo/robots``; only
        existing folders.
    """
    dirs: list[Path] = []
    env = os.environ.get("ARMSERVO_ROBOTS_DIR")
    if env:
        dirs += [Path(p) for p in env.split(os.pathsep) if p]
    dirs.append(Path(__file__).resolve().parents[2] / "robots")
    dirs.append(Path(sys.prefix) / "share" / "armservo" / "robots")
    return [d for d in dirs if d.is_dir()]


def shipped_robot_configs() -> dict[str, Path]:
    """Return the shipped robot configs by name (the TOML file's stem).

    Returns
    -------
    dict of str to pathlib.Path
        A name found in several folders maps to the first in :func:`robot_config_dirs`.
    """
    dirs = robot_config_dirs()
    try:  # the folders' names and entries: the same, the same configs
        key = tuple((str(d), d.stat().st_mtime_ns, tuple(sorted(os.listdir(d))))
                    for d in dirs)
    except OSError:
        key = None
    if key is not None and key == _LISTED[0]:
        return dict(_LISTED[1])
    found: dict[str, Path] = {}
    for d in dirs:
        for p in sorted(d.glob("*.toml")):
            found.setdefault(p.stem, p.resolve())
    _LISTED[:] = [key, dict(found)]
    return found


_LISTED: list = [None, {}]  # the folders' (path, mtime, entries) and the configs found
