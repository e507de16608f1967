"""The link pairs a robot's SRDF disables (``<disable_collisions>``)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from armservo.errors import ConfigError
from armservo.robot.model import Robot

__all__ = ["find_srdf", "srdf_disabled_pairs"]


def find_srdf(robot: Robot) -> Path | None:
    """The SRDF of a robot, if one is shipped.

    example-robot-data robots: the loader's ``srdf_filename`` in its description folder
    (``panda_description/srdf/panda.srdf``, ``ur_description/srdf/ur5.srdf``). URDF
    robots: ``<urdf stem>.srdf`` next to the URDF or in ``../srdf/``.

    Parameters
    ----------
    robot : Robot

    Returns
    -------
    pathlib.Path or None
        None when there is none.
    """
    cfg = robot.config
    cands: list[Path] = []
    if cfg.source == "example-robot-data":
        try:
            import example_robot_data

            from armservo.robot.config_paths import example_robot_data_share

            loader = example_robot_data.ROBOTS.get(cfg.erd_name)
            name = getattr(loader, "srdf_filename", "") if loader is not None else ""
            if name:
                cands.append(example_robot_data_share() / "example-robot-data" / "robots"
                             / loader.path / loader.srdf_subpath / name)
        except (ImportError, ConfigError, AttributeError, TypeError):
            pass
    elif cfg.urdf is not None:
        urdf = Path(cfg.urdf)
        cands += [urdf.with_suffix(".srdf"), urdf.parent.parent / "srdf" / f"{urdf.stem}.srdf"]
    return next((p for p in cands if p.is_file()), None)


def srdf_disabled_pairs(path: str | Path) -> set[frozenset[str]]:
    """The link pairs an SRDF's ``<disable_collisions link1 link2>`` disables.

    Parameters
    ----------
    path : str or pathlib.Path

    Returns
    -------
    set of frozenset of str

    Raises
    ------
    ConfigError
        The file cannot be read or is not XML.
    """
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as err:
        raise ConfigError(f"cannot read the SRDF {path}: {err}") from err
    return {frozenset((e.get("link1", ""), e.get("link2", "")))
            for e in root.iter("disable_collisions")}
