"""The robot of a config as a MuJoCo model (for mink), built from the same URDF.

The URDF is patched so that MuJoCo reads it: ``package://example-robot-data/`` becomes
the share folder, and ``<mujoco><compiler fusestatic="false"/></mujoco>`` keeps the
fixed links (``tool0``, ``panda_hand``) as bodies. Locked joints are removed (their
bodies then hang rigidly at the joint's zero), and the camera frame becomes a site
on the body of its parent link. Visual meshes (``.dae``) are discarded.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pinocchio as pin

from armservo.errors import ConfigError
from armservo.robot.config import example_robot_data_share
from armservo.robot.model import CAMERA_FRAME_NAME, Robot

__all__ = ["urdf_path", "mujoco_model"]


def urdf_path(robot: Robot) -> Path:
    """The URDF file a robot was loaded from.

    Raises
    ------
    ConfigError
        If the example-robot-data loader names none.
    """
    cfg = robot.config
    if cfg.source == "urdf":
        return Path(cfg.urdf)
    import example_robot_data

    path = getattr(example_robot_data.ROBOTS[cfg.erd_name](), "df_path", None)
    if not path or not Path(path).is_file():
        raise ConfigError(f"{cfg.name}: example-robot-data names no URDF for {cfg.erd_name!r}")
    return Path(path).resolve()


def _link_of(model: pin.Model, frame_id: int) -> tuple[str, pin.SE3]:
    """The URDF link (BODY frame) carrying a frame, and the frame's placement in it."""
    placement = pin.SE3.Identity()
    f = model.frames[frame_id]
    while f.type != pin.FrameType.BODY:
        placement = f.placement * placement
        f = model.frames[f.parentFrame]
    return f.name, placement


def mujoco_model(robot: Robot):
    """``(mujoco.MjModel, site_name)``: the robot's URDF in MuJoCo, with its camera frame
    as the site ``site_name``.

    Raises
    ------
    ConfigError
        If MuJoCo cannot read the URDF.
    """
    import mujoco

    share = example_robot_data_share()
    text = urdf_path(robot).read_text()
    text = text.replace("package://example-robot-data/", f"{share / 'example-robot-data'}/")
    for d in robot.config.package_dirs:
        text = re.sub(r"package://([^/\"]+)/", lambda m, d=d: f"{Path(d) / m.group(1)}/", text)
    text = re.sub(r"(<robot[^>]*>)", r'\1<mujoco><compiler fusestatic="false" '
                  r'discardvisual="true" balanceinertia="true"/></mujoco>', text, count=1)
    try:
        spec = mujoco.MjSpec.from_string(text)
    except Exception as exc:  # mujoco raises ValueError with its own message
        raise ConfigError(f"{robot.config.name}: MuJoCo cannot read the URDF: {exc}") from exc
    locked = set(robot.config.locked_joints)
    for eq in list(spec.equalities):  # mimic joints of a locked gripper
        if eq.name1 in locked or eq.name2 in locked:
            spec.delete(eq)
    for name in locked:
        spec.delete(spec.joint(name))
    # the camera frame: a site on its parent link
    full = robot.model.frames[robot.camera_frame_id]
    link, placement = _link_of(robot.model, full.parentFrame)
    placement = placement * robot.config.camera_mount.placement
    body = spec.body(link)
    if body is None:
        raise ConfigError(f"{robot.config.name}: no MuJoCo body for the link {link!r}")
    q = pin.Quaternion(placement.rotation)
    body.add_site(name=CAMERA_FRAME_NAME, pos=placement.translation,
                  quat=np.array([q.w, q.x, q.y, q.z]))
    return spec.compile(), CAMERA_FRAME_NAME
