"""Checks of the input files a run reads (a scene, a desired video), made before anything
runs: by ``armservo compare`` once for all its controllers and by ``armservo sweep``
once per distinct file."""

from __future__ import annotations

from pathlib import Path

from armservo.errors import ConfigError

__all__ = ["check_scene_file", "check_desired_video"]


def check_scene_file(path: str | Path, error: type[ConfigError] = ConfigError) -> None:
    """Read the scene file ``path`` as a run would.

    Parameters
    ----------
    path : path
        A scene TOML file (:func:`armservo.robot.obstacles.load_scene`).
    error : type
        The ConfigError subclass raised.

    Raises
    ------
    ConfigError
        (``error``) The file is missing, not TOML or not a valid scene.
    """
    from armservo.robot.obstacles import load_scene

    if not Path(path).is_file():
        raise error(f"scene: no such file: {path}")
    try:
        load_scene(path)
    except ConfigError as err:
        raise error(f"scene: {err}") from err


def check_desired_video(path: str | Path, error: type[ConfigError] = ConfigError) -> None:
    """Check that the desired video ``path`` (a video file or a folder of frames) exists.

    Raises
    ------
    ConfigError
        (``error``) Neither a file nor a folder.
    """
    p = Path(path)
    if not (p.is_file() or p.is_dir()):
        raise error(f"desired_video: no such video file or folder of frames: {p}")
