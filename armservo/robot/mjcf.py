"""The robot of a config as a MuJoCo model (for mink), built from the same URDF.

The URDF is patched so that MuJoCo reads it: ``package://example-robot-data/`` becomes
the share folder, and ``<mujoco><compiler fusestatic="false"/></mujoco>`` keeps the
fixed links (``tool0``, ``panda_hand``) as bodies. Visual meshes are discarded. The
URDF's ``<collision>`` elements are replaced by the robot's Pinocchio collision model
(:attr:`Robot.collision_model`, loaded from those same elements): one geom per geometry
object, named like it (``panda_link3_0``), on the body of its link. Meshes become
MuJoCo meshes of their vertices (MuJoCo collides their convex hulls), so formats
MuJoCo cannot read (the Kinova's ``.dae``) work too, and both backends see one geometry.

Alternatively the robot config names an MJCF file (``model.mjcf``): it is read as is
(its geoms kept; unnamed ones get ``<body>_<k>``); its body names must be the URDF's
link names and its joint names the URDF's joint names.

Either way:

- joints that the reduced Pinocchio model does not have (the locked ones) are removed,
  their bodies fixed where Pinocchio locked them (its reference configuration);
- the joint ranges are set to the robot's position limits;
- the camera frame (and optionally another frame) becomes a site on the body of its
  parent link;
- the obstacles of a :class:`~armservo.robot.obstacles.Scene` become geoms of the
  worldbody, named by obstacle name.

:class:`~armservo.robot.joint_map.JointMap` converts Pinocchio configurations and
velocities to MuJoCo's and back, by joint name (a continuous joint: Pinocchio's
``(cos, sin)`` pair, MuJoCo's angle).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from armservo.errors import ConfigError
from armservo.robot.config import example_robot_data_share
from armservo.robot.joint_map import JointMap
from armservo.robot.messages import one_line, quiet_mujoco
from armservo.robot.model import CAMERA_FRAME_NAME, Robot
from armservo.robot.obstacles import Obstacle, Scene

__all__ = ["JointMap", "MujocoScene", "build_mujoco", "mujoco_model", "urdf_path"]

_PLANE_SIZE = 0.0  # a plane geom's half-size; 0: infinite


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
    """The URDF link (BODY frame) carrying a frame, and the frame's placement in it.

    Up the frame tree to the first BODY frame (a JOINT frame: its child link's), then
    ``B^-1 F``: both placements are relative to the same joint.
    """
    f = model.frames[frame_id]
    b, bid = f, frame_id
    while b.type != pin.FrameType.BODY:
        if bid == 0:  # the universe: MuJoCo's world
            return "world", f.placement
        if b.type == pin.FrameType.JOINT:
            jid = model.getFrameId(b.name, pin.FrameType.JOINT)
            kids = [c for c in model.frames
                    if c.type == pin.FrameType.BODY and c.parentFrame == jid]
            if kids:
                b = kids[0]
                break
        bid = b.parentFrame
        b = model.frames[bid]
    return b.name, b.placement.inverse() * f.placement


def _wxyz(R: np.ndarray) -> np.ndarray:
    q = pin.Quaternion(np.asarray(R, dtype=float))
    q.normalize()
    return np.array([q.w, q.x, q.y, q.z])


@dataclass(frozen=True)
class MujocoScene:
    """A MuJoCo model of a robot and its obstacles.

    Attributes
    ----------
    model : mujoco.MjModel
    site : str
        The site of the controlled frame.
    robot_geoms : tuple of str
        The robot's collision geoms (on its moving and fixed links).
    obstacle_geoms : tuple of str
        The obstacles' geoms, in scene order (the obstacles' names).
    joint_map : JointMap
        Pinocchio q, v to MuJoCo qpos, qvel and back.
    """

    model: Any
    site: str
    robot_geoms: tuple[str, ...]
    obstacle_geoms: tuple[str, ...]
    joint_map: JointMap


def _urdf_spec(robot: Robot):
    """The patched URDF as an MjSpec, without collision geoms."""
    import mujoco

    share = example_robot_data_share()
    text = urdf_path(robot).read_text()
    text = text.replace("package://example-robot-data/", f"{share / 'example-robot-data'}/")
    for d in robot.config.package_dirs:
        text = re.sub(r"package://([^/\"]+)/", lambda m, d=d: f"{Path(d) / m.group(1)}/", text)
    # the collision geoms come from Pinocchio's collision model instead
    text = re.sub(r"<collision\b[^>]*/>|<collision\b.*?</collision>", "", text, flags=re.S)
    text = re.sub(r"(<robot[^>]*>)", r'\1<mujoco><compiler fusestatic="false" '
                  r'discardvisual="true" balanceinertia="true" boundmass="1e-6" '
                  r'boundinertia="1e-9"/></mujoco>', text, count=1)
    try:
        return mujoco.MjSpec.from_string(text)
    except Exception as exc:  # mujoco raises ValueError with its own message
        raise ConfigError(one_line(f"{robot.config.name}: MuJoCo cannot read the URDF"
                                   f" {urdf_path(robot)}: {exc}")) from None


def primitive_geom(g) -> dict[str, Any] | None:
    """MuJoCo's ``type`` and ``size`` of a Coal box, sphere, cylinder or capsule; None
    for any other shape."""
    import coal
    import mujoco

    T = mujoco.mjtGeom
    if isinstance(g, coal.Box):
        return {"type": T.mjGEOM_BOX, "size": np.asarray(g.halfSide, dtype=float)}
    if isinstance(g, coal.Sphere):
        return {"type": T.mjGEOM_SPHERE, "size": [g.radius, 0.0, 0.0]}
    if isinstance(g, coal.Cylinder):
        return {"type": T.mjGEOM_CYLINDER, "size": [g.radius, g.halfLength, 0.0]}
    if isinstance(g, coal.Capsule):
        return {"type": T.mjGEOM_CAPSULE, "size": [g.radius, g.halfLength, 0.0]}
    return None


def _add_collision_geoms(spec, robot: Robot) -> list[str]:
    """One geom per object of the robot's Pinocchio collision model; their names."""
    import mujoco

    T = mujoco.mjtGeom
    model, names = robot.model, []
    for go in robot.collision_model.geometryObjects:
        link, _ = _link_of(model, go.parentFrame)
        body = spec.body(link)
        if body is None:
            raise ConfigError(f"{robot.config.name}: no MuJoCo body for the link {link!r} "
                              f"(collision geometry {go.name!r})")
        # the geometry's placement and the link's BODY frame: both in the joint frame
        link_frame = model.frames[model.getFrameId(link, pin.FrameType.BODY)]
        M = link_frame.placement.inverse() * go.placement
        g = go.geometry
        kw: dict[str, Any] | None = primitive_geom(g)
        if kw is not None:
            pass
        elif hasattr(g, "vertices") or hasattr(g, "points"):
            verts = np.asarray(g.vertices() if hasattr(g, "vertices") else g.points(),
                               dtype=float)
            if verts.ndim != 2 or verts.shape[0] < 4:
                raise ConfigError(f"{robot.config.name}: collision mesh {go.name!r} has "
                                  f"{len(verts)} vertices")
            mesh = spec.add_mesh(name=f"{go.name}_mesh")
            mesh.uservert = verts.reshape(-1).tolist()
            kw = {"type": T.mjGEOM_MESH, "meshname": mesh.name}
        else:
            raise ConfigError(f"{robot.config.name}: collision geometry {go.name!r}: "
                              f"unsupported shape {type(g).__name__}")
        body.add_geom(name=go.name, pos=M.translation, quat=_wxyz(M.rotation),
                      rgba=[0.7, 0.7, 0.7, 1.0], **kw)
        names.append(go.name)
    return names


def _fix_body(robot: Robot, body) -> None:
    """Place ``body`` (whose joint is removed) where the reduced Pinocchio model has its
    link relative to its parent link (BODY frames); left alone if either is unknown."""
    model, BODY = robot.model, pin.FrameType.BODY
    parent = body.parent
    if not model.existFrame(body.name, BODY):
        return
    top = parent is None or parent.name == "world"
    if not top and not model.existFrame(parent.name, BODY):
        return
    data = model.createData()
    pin.framesForwardKinematics(model, data, robot.q_home)
    M = data.oMf[model.getFrameId(body.name, BODY)]
    if not top:
        M = data.oMf[model.getFrameId(parent.name, BODY)].inverse() * M
    body.pos, body.quat = M.translation, _wxyz(M.rotation)


def _body_of(spec, joint):
    """The body a joint (MjsJoint) moves."""
    for b in spec.bodies:
        if any(j.name == joint.name for j in b.joints):
            return b
    return None


def _prune_joints(spec, robot: Robot) -> None:
    """Remove the joints the reduced model does not have (fixing their bodies where
    Pinocchio locked them), with their equalities and actuators; set the ranges of the
    others to the robot's limits."""
    import mujoco

    missing = [n for n in robot.joint_names if spec.joint(n) is None]
    if missing:
        raise ConfigError(f"{robot.config.name}: the MuJoCo model has no joints {missing}")
    keep = set(robot.joint_names)
    drop = [j for j in spec.joints if j.name not in keep]
    dropped = {j.name for j in drop}
    for eq in list(spec.equalities):  # mimic joints of a locked gripper
        if eq.name1 in dropped or eq.name2 in dropped:
            spec.delete(eq)
    for act in list(spec.actuators):
        if act.target in dropped:
            spec.delete(act)
    for j in drop:
        body = _body_of(spec, j)
        spec.delete(j)
        if body is not None and not list(body.joints):
            _fix_body(robot, body)
    model = robot.model
    for jid in range(1, model.njoints):
        jm, name = model.joints[jid], model.names[jid]
        mj = spec.joint(name)
        if jm.nq == 1 and jm.nv == 1 and jm.idx_q in robot.bounded_q_idx:
            mj.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            mj.range = [robot.q_min[jm.idx_q], robot.q_max[jm.idx_q]]
        elif jm.nv == 1 and jm.nq in (1, 2):  # unbounded or continuous
            mj.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        else:
            raise ConfigError(f"{robot.config.name}: joint {name!r} ({jm.shortname()}) has "
                              "no MuJoCo counterpart here (one-dof joints only)")


def _name_unnamed_geoms(spec) -> None:
    for b in spec.bodies:
        for k, g in enumerate(b.geoms):
            if not g.name:
                g.name = f"{b.name or 'world'}_{k}"


def _add_site(spec, robot: Robot, frame_id: int, name: str) -> str:
    """A site of the frame ``frame_id`` on the body of its link; its name."""
    link, placement = _link_of(robot.model, frame_id)
    body = spec.body(link)
    if body is None:
        raise ConfigError(f"{robot.config.name}: no MuJoCo body for the link {link!r}")
    while spec.site(name) is not None:
        name += "_"
    body.add_site(name=name, pos=placement.translation, quat=_wxyz(placement.rotation))
    return name


def _add_obstacle(spec, o: Obstacle) -> str:
    import mujoco

    T = mujoco.mjtGeom
    if spec.geom(o.name) is not None:
        raise ConfigError(f"obstacle {o.name!r}: the robot model already has a geom of "
                          "that name")
    if o.shape == "box":
        kw = {"type": T.mjGEOM_BOX, "size": [0.5 * d for d in o.dims]}
    elif o.shape == "cylinder":
        kw = {"type": T.mjGEOM_CYLINDER, "size": [o.dims[0], 0.5 * o.dims[1], 0.0]}
    elif o.shape == "sphere":
        kw = {"type": T.mjGEOM_SPHERE, "size": [o.dims[0], 0.0, 0.0]}
    else:  # MuJoCo's plane is a half-space below it, like ours
        kw = {"type": T.mjGEOM_PLANE, "size": [_PLANE_SIZE, _PLANE_SIZE, 0.05]}
    spec.worldbody.add_geom(name=o.name, pos=o.pose.translation, quat=_wxyz(o.pose.rotation),
                            rgba=list(o.color), **kw)
    return o.name


def build_mujoco(robot: Robot, scene: Scene | None = None,
                 frame_id: int | None = None) -> MujocoScene:
    """The robot (and the scene's obstacles) as a MuJoCo model.

    Parameters
    ----------
    robot : Robot
    scene : Scene, optional
        Its obstacles become worldbody geoms named by obstacle name.
    frame_id : int, optional
        The Pinocchio frame to expose as ``site`` (default the camera frame, site
        ``"armservo_camera"``; another frame's site is named like the frame).

    Returns
    -------
    MujocoScene

    Raises
    ------
    ConfigError
        If MuJoCo cannot read the URDF or MJCF, a link or joint has no MuJoCo
        counterpart, or an obstacle's name is taken.
    """
    import mujoco

    quiet_mujoco()  # warnings logged, no MUJOCO_LOG.TXT in the working folder
    mjcf = getattr(robot.config, "mjcf", None)
    if mjcf is not None:
        try:
            spec = mujoco.MjSpec.from_file(str(mjcf))
        except Exception as exc:
            raise ConfigError(one_line(f"{robot.config.name}: MuJoCo cannot read {mjcf}:"
                                       f" {exc}")) from None
        _name_unnamed_geoms(spec)
        robot_geoms = None
    else:
        spec = _urdf_spec(robot)
        robot_geoms = _add_collision_geoms(spec, robot)
    _prune_joints(spec, robot)
    fid = robot.camera_frame_id if frame_id is None else int(frame_id)
    name = CAMERA_FRAME_NAME if fid == robot.camera_frame_id else robot.model.frames[fid].name
    site = _add_site(spec, robot, fid, name)
    obstacles = tuple(_add_obstacle(spec, o) for o in (scene.obstacles if scene else ()))
    try:
        model = spec.compile()
    except Exception as exc:
        raise ConfigError(one_line(f"{robot.config.name}: MuJoCo cannot compile the model"
                                   f" ({mjcf or urdf_path(robot)}): {exc}")) from None
    if robot_geoms is None:  # an MJCF file: every colliding geom off the worldbody
        robot_geoms = [model.geom(g).name for g in range(model.ngeom)
                       if model.geom_bodyid[g] != 0
                       and (model.geom_contype[g] or model.geom_conaffinity[g])]
    return MujocoScene(model, site, tuple(robot_geoms), obstacles, JointMap(robot, model))


def mujoco_model(robot: Robot, scene: Scene | None = None, frame_id: int | None = None):
    """``(mujoco.MjModel, site_name)``: :func:`build_mujoco`'s model and site.

    Raises
    ------
    ConfigError
        See :func:`build_mujoco`.
    """
    s = build_mujoco(robot, scene, frame_id)
    return s.model, s.site
