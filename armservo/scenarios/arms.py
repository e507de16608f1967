"""Arm rigs: the dissertation's settings on a robot, defined in task space.

Everything is placed relative to the controlled frame at the robot's home
configuration, and scaled with the camera's field of view, so any arm whose home sees
its workspace runs the same scenario:

- the target faces the home camera ``target_distance`` away along its optical axis,
  tilted, and spans ``patch_fraction`` of the half view there;
- the teaching motion and the start offset are displacements of the controlled frame in
  SE(3) (in the camera's axes), in units of the half view width at the target distance
  and of the half field of view, times ``--motion-scale``;
- the arm follows the motion, and reaches the start, through the QP resolver.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pinocchio as pin

from armservo.errors import ConfigError
from armservo.geometry.camera import PinholeCamera
from armservo.geometry.catadioptric import CatadioptricCamera
from armservo.geometry.rotations import rot_x
from armservo.robot.obstacles import CollisionSettings, Obstacle, Scene
from armservo.scenarios.cache import cached_robot
from armservo.scenarios.model import ArmSpec, Rig, ScenarioOptions, View
from armservo.sim.motion import Motion, drone_path, smooth_displacement
from armservo.sim.plants import CameraMount
from armservo.sim.scene import look_at, square_patch
from armservo.sim.sensor import SensorOptions

__all__ = ["Workspace", "IN_HAND", "EYE_TO_HAND", "DAISY", "pinhole_from_config",
           "catadioptric_from_config", "daisy_initial_pixels", "camera_in_hand_rig",
           "eye_to_hand_rig", "turned_start_rig", "turn_outcome", "daisy_chain_rig",
           "add_patch_frame", "obstacle_rig", "elbow_pole", "occluded_rig", "OCCLUDED_VIEW"]


@dataclass(frozen=True)
class Workspace:
    """Constants of an arm rig (task space).

    Attributes
    ----------
    distance : float
        Camera to target (in hand) or camera to patch (eye-to-hand), m.
    tilt : float
        Target tilt about its x axis, rad.
    patch_fraction : float
        Patch half side over the half view width at ``distance``.
    move_time : float
        Seconds of teaching motion; the desired frame then rests.
    end, mid : tuple of 6
        The teaching displacement at the end and its excursion half-way, and ``start``
        the start offset: ``(x, y, z, rx, ry, rz)`` in the camera's axes. ``x, y`` in half
        view widths, ``z`` in distances, ``rx, ry`` in half fields of view (in hand) or
        rad (on the patch), ``rz`` in rad.
    """

    distance: float = 0.45
    tilt: float = math.radians(12.0)
    patch_fraction: float = 0.35
    move_time: float = 6.0
    end: tuple = (0.10, -0.08, 0.10, 0.08, 0.06, 0.35)
    mid: tuple = (0.08, 0.10, -0.06, -0.06, 0.08, -0.15)
    start: tuple = (-0.12, 0.10, -0.10, -0.08, 0.10, -0.25)
    frame_rate: float = 30.0
    units: str = "view"  # "view": FOV-scaled in-hand units; "patch": patch rotations in rad
    extra: dict = field(default_factory=dict)


IN_HAND = Workspace()
EYE_TO_HAND = Workspace(distance=1.0, patch_fraction=0.25, units="patch",
                        end=(0.10, -0.08, 0.08, 0.20, -0.15, 0.35),
                        mid=(0.08, 0.10, -0.06, -0.15, 0.20, -0.15),
                        start=(-0.12, 0.10, -0.10, 0.15, 0.20, -0.25))
# a reach of 0.6 half view widths along the camera's y, turning back onto the target: the
# elbow sweeps ~0.1 m (arm-obstacle)
OBSTACLE = Workspace(end=(0.0, 0.6, 0.0, 0.55, 0.0, 0.0), mid=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                     start=(-0.06, 0.05, -0.05, -0.04, 0.05, -0.12))
DAISY = Workspace(distance=1.0, patch_fraction=0.05, units="metric", move_time=4.0,
                  end=(0.04, -0.03, 0.02, 0.10, -0.08, 0.25),
                  mid=(0.03, 0.04, -0.02, -0.08, 0.10, -0.15),
                  start=(-0.04, 0.03, 0.02, 0.08, 0.06, -0.20))


def pinhole_from_config(robot) -> PinholeCamera:
    """The robot config's camera, which must be a pinhole for the Chapter 3, 4, 6, 7 laws.

    Raises
    ------
    ConfigError
        If the config declares another camera model (use ``arm-catadioptric``).
    """
    spec = robot.config.camera
    if spec.model != "pinhole":
        raise ConfigError(
            f"{robot.config.name}: this scenario needs a pinhole camera, the config has "
            f"model = {spec.model!r} (the catadioptric camera runs in arm-catadioptric)")
    return PinholeCamera(spec.A, spec.resolution, lens=spec.lens)


def catadioptric_from_config(robot, xi_default: float = 0.8) -> CatadioptricCamera:
    """The config's camera if catadioptric; else its ``A`` with ``xi = xi_default``."""
    spec = robot.config.camera
    return CatadioptricCamera(spec.A, spec.xi if spec.model == "catadioptric" else xi_default,
                              spec.resolution)


def _arm(options: ScenarioOptions, frame: str = "camera", offset: float = 0.0,
         patch: str = "side"):
    robot = cached_robot(options.robot or "ur5")  # this run's own copy
    robot.require_full_twist()
    if frame == "camera":
        fid = robot.camera_frame_id
    else:
        fid = add_patch_frame(robot, offset, patch)
    robot.forward(robot.q_home)
    return robot, fid, robot.frame_pose(fid)


def add_patch_frame(robot, offset: float, facing: str = "side",
                    name: str = "armservo_patch") -> int:
    """A frame for a patch on the end effector. ``"side"``: its normal (z) along the end
    effector's x axis, ``offset`` out along its z axis (Section 3.4's arm); ``"back"``:
    turned by Rx(180), ``offset`` back along its z axis, facing against the flange
    (Chapter 4's arm)."""
    if facing == "side":
        mount = pin.SE3(pin.utils.rotate("y", math.pi / 2), np.array([0.0, 0.0, offset]))
    else:
        mount = pin.SE3(rot_x(math.pi), np.array([0.0, 0.0, -offset]))
    return robot.add_frame(name, robot.ee_frame_id, mount)


def _scaled(w: Workspace, v: tuple, ut: float, beta: float, scale: float) -> np.ndarray:
    x = np.array(v, dtype=float)
    if w.units == "metric":
        return scale * x
    k = np.array([ut, ut, w.distance, beta, beta, 1.0]) if w.units == "view" else \
        np.array([ut, ut, w.distance, 1.0, 1.0, 1.0])
    return scale * x * k


def _motion(w: Workspace, ut: float, beta: float, options: ScenarioOptions, axes: np.ndarray):
    """The teaching motion (``motion_scale``) and the start offset (``motion_scale`` times
    ``start_scale``)."""
    scale = options.motion_scale
    d_end = _scaled(w, w.end, ut, beta, scale)
    d_mid = _scaled(w, w.mid, ut, beta, scale)
    motion = Motion(displacement=smooth_displacement(d_end, d_mid, w.move_time),
                    span=w.move_time, axes=axes)
    X = pin.SE3(axes, np.zeros(3))
    d_start = _scaled(w, w.start, ut, beta, scale * options.start_scale)
    offset = X * pin.exp6(pin.Motion(d_start)) * X.inverse()
    return motion, offset


def camera_in_hand_rig(options: ScenarioOptions, camera_fn=pinhole_from_config,
                       w: Workspace = IN_HAND, directions_home: np.ndarray | None = None,
                       regulation: bool = False, converge_px: float = 0.1) -> tuple:
    """The camera on the wrist, a target in front of it (Chapters 3, 5, 6, 7).

    ``directions_home``: vanishing directions in the home camera's frame, in units of
    ``tan`` of the half field of view (rows ``(x, y, 1)``).
    """
    robot, fid, T_home = _arm(options)
    camera = camera_fn(robot)
    beta = min(camera.view_half_angle(), math.radians(35.0))
    ut = w.distance * math.tan(beta)
    T_target = T_home * pin.SE3(rot_x(math.pi + w.tilt), np.array([0.0, 0.0, w.distance]))
    O = square_patch(w.patch_fraction * ut).points @ T_target.rotation.T + T_target.translation
    D = None
    if directions_home is not None:
        d = np.array(directions_home, float) * [math.tan(beta), math.tan(beta), 1.0]
        D = d @ T_home.rotation.T
    motion, offset = _motion(w, ut, beta, options, np.eye(3))
    rig = Rig(reference=T_home, desired_start=T_home, start=T_home * offset, motion=motion,
              view=View(camera, CameraMount(on_body=pin.SE3.Identity())), world_points=O,
              directions=D, arm=ArmSpec(robot, fid, robot.q_home), frame_rate=w.frame_rate,
              regulation=regulation, converge_px=converge_px)
    return rig, {"target_pose": T_target, "summary": {"target_distance_m": w.distance,
                                                      "view_half_angle_deg": math.degrees(beta)}}


# a short taught translation: the goal differs from the reference (the normal n* is seen)
TURN = Workspace(patch_fraction=0.2, end=(0.2, -0.2, 0.1, 0.0, 0.0, 0.0),
                 mid=(0.06, 0.1, -0.05, 0.08, -0.06, 0.1), start=(0.0,) * 6, move_time=2.0)


def turned_start_rig(options: ScenarioOptions, axis, angle: float, pivot: float = 0.0,
                     w: Workspace = TURN) -> tuple:
    """Regulation to a goal from the goal camera turned by ``angle`` (rad, times
    ``start_scale``) about ``axis`` (in the goal camera's axes) through the point
    ``pivot`` (m) along its optical axis: the classical failure cases of IBVS and PBVS.
    """
    rig, info = camera_in_hand_rig(options, w=w, regulation=True)
    T_goal = rig.desired_start * pin.exp6(pin.Motion(rig.motion.displacement(w.move_time)))
    c = np.array([0.0, 0.0, pivot])
    u = np.asarray(axis, float) / np.linalg.norm(axis)
    R = pin.exp3(u * angle * options.start_scale * options.motion_scale)
    turn = pin.SE3(R, c - R @ c)  # about the line through c
    info["summary"].update(turn_axis=u.tolist(), turn_angle_deg=math.degrees(angle),
                           turn_pivot_m=pivot)
    info["outcome"] = turn_outcome
    return replace(rig, start=T_goal * turn), info


def turn_outcome(summary: dict) -> str:
    """What a controller did from a turned start, in words: the camera-to-target
    distance (peak and final over the start) and the features' smallest image margin."""
    growth = summary.get("camera_target_distance_growth")
    final = summary.get("final_camera_target_distance_ratio")
    margin = summary.get("min_image_margin_px")
    status = summary.get("status", "")
    h = min(summary.get("image_size") or [0])
    if growth is None or final is None or margin is None:
        return f"{status}; no camera-to-target distance was recorded"
    low = summary.get("camera_target_distance_min_ratio", final)
    dev = max(growth - 1.0, 1.0 - low)
    if growth > 1.5:
        words = [f"backed the camera away from the target to {growth:.2f}x its start "
                 "distance"]
    else:
        words = [f"kept the camera within {dev:.2%} of its start distance to the target"
                 if dev < 0.01 else
                 f"kept the camera within {dev:.0%} of its start distance to the target"]
    if "OutOfView" in status:
        words.append("lost a feature out of the image")
    elif margin < 0.05 * h:
        words.append(f"let a feature come within {margin:.1f} px of the border")
    else:
        words.append(f"kept the features {margin:.0f} px inside the image")
    return f"{summary.get('controller', '?')}: {status.split(':')[0]}; " + ", ".join(words)


def eye_to_hand_rig(options: ScenarioOptions, w: Workspace = EYE_TO_HAND,
                    offset: float = 0.06) -> tuple:
    """The patch on the end effector (``offset`` m off the flange's axis), a fixed camera
    facing it at home (Section 3.4)."""
    robot, fid, T_ps = _arm(options, "patch", offset, "side")
    camera = pinhole_from_config(robot)
    # the patch faces the camera w.distance along its optical axis, tilted (as in hand)
    T_wc = T_ps * pin.SE3(rot_x(math.pi + w.tilt), np.array([0.0, 0.0, w.distance])).inverse()
    beta = min(camera.view_half_angle(), math.radians(35.0))
    ut = w.distance * math.tan(beta)
    axes = T_ps.rotation.T @ T_wc.rotation  # the camera's axes, seen from the patch
    motion, offset = _motion(w, ut, beta, options, axes)
    rig = Rig(reference=T_ps, desired_start=T_ps, start=T_ps * offset, motion=motion,
              view=View(camera, CameraMount.fixed(T_wc)),
              body_points=square_patch(w.patch_fraction * ut).points,
              arm=ArmSpec(robot, fid, robot.q_home), frame_rate=w.frame_rate)
    return rig, {"target_pose": T_ps, "summary": {"camera_distance_m": w.distance}}


OCCLUDED_VIEW = (math.radians(20.0), math.radians(45.0), 1.0)
"""arm-occluded's fixed camera: the patch's normal at home turned by these angles about
its x and y axes (rad), the camera this far along it (m), looking at the patch. On the
UR5 the forearm crosses its line of sight ~5 s into the taught motion."""


OCCLUDED_PATCH_OFFSET = 0.11
"""arm-occluded's patch: this far off the flange's axis (m), clear of the wrist."""


def occluded_rig(options: ScenarioOptions) -> tuple:
    """:func:`eye_to_hand_rig` with the camera moved where the arm's own links come
    between it and the patch mid-run (rendered in 3-D: ``--camera-model mujoco``)."""
    rig, info = eye_to_hand_rig(options, offset=OCCLUDED_PATCH_OFFSET)
    T_ps = rig.desired_start
    a, b, distance = OCCLUDED_VIEW
    normal = pin.exp3(T_ps.rotation @ np.array([a, b, 0.0])) @ T_ps.rotation[:, 2]
    T_wc = look_at(T_ps.translation + distance * normal, T_ps.translation)
    info["summary"].update(camera_distance_m=distance,
                           camera_turn_deg=[math.degrees(a), math.degrees(b)])
    # its own camera unless the options ask for another one: 3-D frames at 30 fps
    info["sensor"] = SensorOptions("detect", 30.0, camera_model="mujoco")
    return replace(rig, view=View(rig.view.camera, CameraMount.fixed(T_wc))), info


@dataclass(frozen=True)
class DaisyCameras:
    """Chapter 4's arm cameras: a drone camera I over the workspace and a fixed I_R."""

    A1: np.ndarray = field(default_factory=lambda: np.array(
        [[700.0, 0.0, 320.0], [0.0, 700.0, 240.0], [0.0, 0.0, 1.0]]))
    resolution1: tuple = (640, 480)
    A2: np.ndarray = field(default_factory=lambda: np.array(
        [[900.0, 0.0, 400.0], [0.0, 900.0, 300.0], [0.0, 0.0, 1.0]]))
    resolution2: tuple = (800, 600)
    star_offset: tuple = (0.26, 0.0, -0.30)  # pi* from the home patch, in its frame
    drone_height: float = 1.3  # m above the middle of pi and pi*
    drone_speed: float = 0.04  # m/s scale of [sin 3t, sin 2t, sin t]
    drone_yaw: float = 0.15  # rad amplitude, sin(0.5 t)
    drone_roll: float = 0.05  # rad amplitude, sin(0.7 t)
    ref_eye: tuple = (0.0, -1.0, 0.7)  # I_R from the home patch, in its frame
    ref_target_weight: float = 0.7  # I_R aims at this blend of the home patch and pi*
    half_side: float = 0.05  # the patch is Section 4.7's shape scaled to this


def daisy_initial_pixels(teaching) -> dict:
    """Chapter 4's lists: pi and pi* in camera I, pi* in I_R, the first desired image."""
    n = len(teaching.rig.body_points)
    return {"p": teaching.p0[:n].tolist(), "p_star": teaching.p0[n:2 * n].tolist(),
            "p_r_star": teaching.p_star.tolist(), "p_rd": teaching.images[0].tolist()}


def daisy_chain_rig(options: ScenarioOptions, shape: np.ndarray, w: Workspace = DAISY,
                    c: DaisyCameras = DaisyCameras()) -> tuple:
    """The arm carries pi, a drone camera films it and pi*, and a fixed camera I_R filmed
    the desired video (Chapter 4). ``shape``: Section 4.7's s_i (half side 0.15 m)."""
    robot, fid, T_home = _arm(options, "patch", 0.08, "back")
    s = np.asarray(shape, float) * (c.half_side / 0.15)
    T_star = T_home * pin.SE3(np.eye(3), np.array(c.star_offset))
    star = s @ T_star.rotation.T + T_star.translation
    up = T_home.rotation[:, 2]
    mid = 0.5 * (T_home.translation + T_star.translation)
    T_I0 = pin.SE3(T_home.rotation @ rot_x(math.pi), mid + c.drone_height * up)
    drone = drone_path(T_I0, c.drone_speed, c.drone_yaw, c.drone_roll)
    eye = T_home.act(np.array(c.ref_eye))
    aim = c.ref_target_weight * T_home.translation + (1 - c.ref_target_weight) * T_star.translation
    T_ref = look_at(eye, aim, up=up)
    motion, offset = _motion(w, 1.0, 1.0, options, np.eye(3))
    cam1 = PinholeCamera(c.A1, c.resolution1)
    cam2 = PinholeCamera(c.A2, c.resolution2)
    # the reference F* is pi*: p* is pi* in I_R (pi and pi* share their points)
    rig = Rig(reference=T_star, desired_start=T_home, start=T_home * offset, motion=motion,
              view=View(cam1, CameraMount(path=drone)), world_points=star, body_points=s,
              teaching_view=View(cam2, CameraMount.fixed(T_ref)),
              arm=ArmSpec(robot, fid, robot.q_home), frame_rate=w.frame_rate)
    return rig, {"target_pose": T_star, "pixel_groups": {"pi": (0, 4), "pi_star": (4, 8)},
                 "initial_pixels": daisy_initial_pixels,
                 "static_pose": T_star, "reference_camera_pose": T_ref}


def elbow_joint(robot) -> int:
    """The elbow: joint ``ceil(nv / 2)`` of the chain (the Panda's joint 4, a UR's
    ``elbow_joint``)."""
    return max(1, math.ceil(robot.nv / 2))


def elbow_pole(robot, q_start: np.ndarray, q_end: np.ndarray, radius: float = 0.025,
               settings: CollisionSettings | None = None) -> Scene:
    """A pole where the elbow sweeps from ``q_start`` to ``q_end``: a vertical cylinder
    0.5 m tall (standing on the floor when the elbow is lower than that) through the
    elbow's end position, moved along the sweep and down by the least that leaves every
    robot geometry 2 d_min from it at ``q_start`` while the elbow still goes in at
    ``q_end`` (the candidate of the largest margin, Coal distances).

    Raises
    ------
    FeasibilityError
        If no candidate is clear at the start and hit at the end.
    """
    import pinocchio as pin

    from armservo.errors import FeasibilityError
    from armservo.robot.collision import CollisionModel

    settings = settings or CollisionSettings()
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q_start)
    a = data.oMi[elbow_joint(robot)].translation.copy()
    pin.forwardKinematics(robot.model, data, q_end)
    e = data.oMi[elbow_joint(robot)].translation.copy()
    sweep = np.r_[e[:2] - a[:2], 0.0]
    sweep /= max(np.linalg.norm(sweep), 1e-9)
    best, best_margin = None, -math.inf
    for ahead in (0.0, 0.02, 0.04, 0.06):
        for drop in (0.0, 0.02, 0.04, 0.06):
            top = e[2] - drop
            length = min(0.5, top)
            c = e + ahead * sweep
            pole = Obstacle("pole", "cylinder", (radius, float(length)),
                            pin.SE3(np.eye(3), np.array([c[0], c[1], top - 0.5 * length])),
                            (0.8, 0.5, 0.2, 0.9))
            model = CollisionModel(robot, Scene((pole,), settings))
            d0, d1 = float(model.distances(q_start).min()), float(model.distances(q_end).min())
            margin = min(d0 - 2 * settings.d_min, -d1)
            if margin > best_margin:
                best, best_margin = pole, margin
    if best_margin <= 0:
        raise FeasibilityError("target placement", 0.0, "no pole placement is clear of the "
                               "arm at the start and in the elbow's way at the end",
                               "try another --motion-scale or robot")
    return Scene((best,), settings)


def obstacle_rig(options: ScenarioOptions, w: Workspace = OBSTACLE) -> tuple:
    """Chapter 3 camera-in-hand tracking of a reach that sweeps the elbow ~0.1 m, and a
    pole standing where the elbow ends up along the taught path (``arm-obstacle``). An arm
    with a null space (the Panda) can go round it and still track; a 6-joint arm must give
    up some of the twist."""
    from dataclasses import replace

    rig, info = camera_in_hand_rig(options, w=w)
    robot = rig.arm.robot
    rig = replace(rig, scene=lambda teaching: elbow_pole(robot, teaching.q0,
                                                         teaching.info["q_teach_end"]))
    info["summary"]["elbow_joint"] = robot.model.names[elbow_joint(robot)]
    return rig, info
