"""Arm scenarios: the Chapter 3 servo with the camera on the wrist of a real robot.

The desired image sequence is recorded first ("teaching"): the arm moves along a
smooth scripted joint path while the wrist camera films the planar target. The
run then starts from another configuration and tracks that sequence from pixels
alone; the QP resolver turns the camera twist into joint velocities.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from armservo.control.quaternion_tracking import TrackingGains
from armservo.errors import ConfigError
from armservo.geometry.camera import PinholeCamera
from armservo.robot import VelocityResolver, load_robot
from armservo.scenarios.base import BuiltScenario, Scenario, ScenarioOptions, register
from armservo.scenarios.common import build_tracker, ch3_lyapunov
from armservo.sim.arm import ArmPlant
from armservo.sim.scene import square_patch

__all__ = ["ARM", "ArmTeaching", "TeachingSchedule", "teaching_schedule",
           "build_arm_camera_in_hand", "ch3_controller", "pinhole_from_config",
           "scripted_joint_path", "place_target"]

ARM = {
    "target_distance": 0.45,  # m along the home camera's optical axis
    "target_tilt": math.radians(12.0),  # patch tilted about its x axis
    "half_side": 0.05,
    "frame_rate": 30.0,
    "move_time": 6.0,  # s of scripted motion; the path then rests
    "amplitude": 0.12,  # rad per joint of the scripted path
    "start_offset": 0.06,  # rad per joint between home and the tracking start
    "K_w": (2.0, 2.0, 2.0), "K_v": (4.0, 4.0, 4.0), "gamma": 2e-3,
    "z_star_hat_factor": 0.7,  # z*-hat(0) = 0.7 x the nominal target distance
    "default_duration": 10.0,
}


def scripted_joint_path(q_home: np.ndarray, t: float, amplitude: float, move_time: float,
                        nv: int) -> np.ndarray:
    """A smooth joint path from ``q_home`` that comes to rest at ``move_time``.

    Each joint follows ``a_j (1 - cos(pi s)) / 2 + a_j/2 sin(2 pi s)`` with
    ``s = min(t / move_time, 1)`` and alternating signs ``a_j``; its velocity is zero
    at both ends.
    """
    s = min(max(t / move_time, 0.0), 1.0)
    j = np.arange(nv)
    a = amplitude * np.where(j % 2 == 0, 1.0, -1.0) * (1.0 - 0.1 * j)
    dq = a * 0.5 * (1.0 - math.cos(math.pi * s)) + 0.5 * a[::-1] * math.sin(math.pi * s) ** 2
    q = q_home.copy()
    q[:nv] += dq  # revolute arms: nq == nv on the joints moved
    return q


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
    return PinholeCamera(spec.A, spec.resolution)


def place_target(T_wc: pin.SE3, distance: float, tilt: float) -> pin.SE3:
    """A patch pose facing the camera pose ``T_wc`` at ``distance`` along its axis."""
    R = pin.utils.rotate("x", math.pi + tilt)  # patch z axis roughly towards the camera
    return T_wc * pin.SE3(R, np.array([0.0, 0.0, distance]))


@dataclass
class TeachingSchedule:
    """When and where the teaching phase films, and where the tracking run starts.

    Attributes
    ----------
    qpath : callable
        ``t -> q`` on :func:`scripted_joint_path`.
    tick_times : numpy.ndarray
        Control instants of the run, ``k dt`` (ground truth of the desired pose).
    frame_times : numpy.ndarray
        Instants of the desired images, at ``ARM["frame_rate"]``, past the run's end.
    q0 : numpy.ndarray
        Start of the tracking run, ``start_offset`` away from home, within limits.
    """

    qpath: object
    tick_times: np.ndarray
    frame_times: np.ndarray
    q0: np.ndarray


def teaching_schedule(robot, duration: float, dt: float,
                      move_time: float | None = None) -> TeachingSchedule:
    """The scripted teaching path of an arm scenario and the tracking start."""
    c = ARM
    move_time = c["move_time"] if move_time is None else move_time
    q_home = robot.q_home.copy()
    nv = robot.nv if robot.nq == robot.nv else min(robot.nq, robot.nv)

    def qpath(t: float) -> np.ndarray:
        return scripted_joint_path(q_home, t, c["amplitude"], move_time, nv)

    n_ticks = int(round(duration / dt))
    step = max(1, int(round(1.0 / (c["frame_rate"] * dt))))
    frame_times = np.arange(0.0, max(duration, move_time) + 0.5, step * dt)
    j = np.arange(robot.nq)
    q0 = np.clip(q_home + c["start_offset"] * np.where(j % 3 == 0, -1.0, 1.0) * (j < nv),
                 robot.q_min, robot.q_max)
    return TeachingSchedule(qpath, np.arange(n_ticks + 1) * dt, frame_times, q0)


@dataclass
class ArmTeaching:
    """What the teaching phase recorded, handed to a controller factory.

    Attributes
    ----------
    robot : Robot
    camera
        The simulated camera (true intrinsics).
    points_world : numpy.ndarray, shape (N, 3)
    directions_world : numpy.ndarray, shape (M, 3) or None
        Vanishing-point directions, if the scenario uses them.
    p_star : numpy.ndarray, shape (N + M, 2)
        Reference image (taken at the home configuration).
    times, images : numpy.ndarray
        Desired image sequence, (K,) and (K, N + M, 2).
    p0 : numpy.ndarray, shape (N + M, 2)
        First current image.
    T_reference : pinocchio.SE3
        Reference camera pose (ground truth, for checks only).
    desired_pose : callable
        ``t -> T_world_camera`` of the desired trajectory (ground truth, checks only).
    dt : float
    """

    robot: object
    camera: object
    points_world: np.ndarray
    directions_world: np.ndarray | None
    p_star: np.ndarray
    times: np.ndarray
    images: np.ndarray
    p0: np.ndarray
    T_reference: pin.SE3
    desired_pose: object
    dt: float


def ch3_controller(teach: ArmTeaching):
    """The Section 3.3 tracker for an arm scenario, and its Lyapunov check (3-26)."""
    c = ARM
    gains = TrackingGains(np.array(c["K_w"]), np.array(c["K_v"]), c["gamma"])
    z_hat0 = c["z_star_hat_factor"] * c["target_distance"]
    ctrl = build_tracker(teach.camera.A, teach.p_star, teach.times, teach.images, teach.p0,
                         gains, z_hat0)
    truth, shapes = ch3_lyapunov(teach.points_world, teach.T_reference, teach.desired_pose,
                                 ctrl, c["gamma"])
    return ctrl, truth, shapes, {"z_star_hat0": z_hat0}


def build_arm_camera_in_hand(options: ScenarioOptions, make_controller, regulation: bool,
                             directions_world: np.ndarray | None = None,
                             camera=None, converge_px: float = 0.1) -> BuiltScenario:
    """An arm scenario with the camera on the wrist, for any camera-in-hand controller.

    Teaching: the reference image at the home configuration, then the desired images
    along :func:`scripted_joint_path` at the camera's frame rate (one image for
    regulation). The run starts from another configuration.

    Parameters
    ----------
    options : ScenarioOptions
    make_controller : callable
        ``make_controller(ArmTeaching) -> (controller, truth, truth_shapes, summary)``.
    regulation : bool
    directions_world : numpy.ndarray, shape (M, 3), optional
        Vanishing-point directions in the world (given in the target frame's axes).
    camera : optional
        The simulated camera; by default the robot config's pinhole camera.
    converge_px : float
    """
    c = ARM
    robot = load_robot(options.robot or "ur5")
    duration = options.duration if options.duration is not None else c["default_duration"]
    dt = options.dt
    if camera is None:
        camera = pinhole_from_config(robot)
    q_home = robot.q_home.copy()

    def cam_pose(q: np.ndarray) -> pin.SE3:
        robot.forward(q)
        return pin.SE3(robot.camera_pose())

    T_home = cam_pose(q_home)
    T_target = place_target(T_home, c["target_distance"], c["target_tilt"])
    patch = square_patch(c["half_side"])
    O = np.array([T_target.act(p) for p in patch.points])  # world points
    D = None if directions_world is None else directions_world @ T_target.rotation.T

    def image(T: pin.SE3) -> np.ndarray:
        p = camera.project(np.array([T.actInv(x) for x in O]))
        if D is None:
            return p
        return np.vstack((p, camera.project(D @ T.rotation)))

    p_star = image(T_home)  # reference image
    sched = teaching_schedule(robot, duration, dt)
    qpath, q0 = sched.qpath, sched.q0
    if regulation:
        frames = [cam_pose(qpath(c["move_time"]))]
        desired_poses = frames
        times = np.array([0.0])
    else:
        desired_poses = [cam_pose(qpath(t)) for t in sched.tick_times]
        times = sched.frame_times
        frames = [cam_pose(qpath(t)) for t in times]
    images = np.array([image(T) for T in frames])
    p0 = image(cam_pose(q0))

    def desired_pose(t: float) -> pin.SE3:
        return desired_poses[min(int(round(t / dt)), len(desired_poses) - 1)]

    teach = ArmTeaching(robot, camera, O, D, p_star, times, images, p0, T_home, desired_pose,
                        dt)
    ctrl, truth, shapes, summary = make_controller(teach)
    resolver = VelocityResolver(robot, robot.camera_frame_id, dt, solver=options.solver)
    plant = ArmPlant(robot, q0, resolver)
    dposes = np.array([pin.SE3ToXYZQUAT(T) for T in frames])
    nf = len(O)
    return BuiltScenario(
        plant=plant, camera=camera, controller=ctrl, points_world=O, duration=duration,
        truth=truth, truth_shapes=shapes, converge_px=converge_px,
        robot_name=robot.config.name,
        initial_pixels={"p": p0[:nf].tolist(), "p_star": p_star[:nf].tolist(),
                        "p_d": images[0][:nf].tolist()},
        scene={"target_pose": T_target, "desired_camera_poses": dposes, "desired_times": times,
               "reference_camera_pose": T_home, "robot": robot},
        extra_summary={"solver": options.solver, "z_star_true": float(T_home.actInv(O[0])[2]),
                       **summary},
        directions_world=D,
    )


register(Scenario(
    "arm-tracking",
    "Chapter 3 camera-in-hand tracking on a robot arm: a desired image sequence recorded "
    "along a scripted path is tracked from another start through the QP resolver.",
    "arm", ARM["default_duration"],
    lambda o: build_arm_camera_in_hand(o, ch3_controller, regulation=False)))
register(Scenario(
    "arm-regulation",
    "Chapter 3 regulation on a robot arm: one recorded desired image, reached from "
    "another start through the QP resolver.",
    "arm", ARM["default_duration"],
    lambda o: build_arm_camera_in_hand(o, ch3_controller, regulation=True)))
