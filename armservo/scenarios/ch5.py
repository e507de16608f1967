"""Chapter 5 scenarios: tracking with a central catadioptric camera.

Chapter 5 prints no simulation; ``ch5-catadioptric`` is our design. It shows what
the mirror buys: at the start the four features lie 73-91 deg off the optical axis
(one of them behind the image plane, ``z < 0``), where a 60 deg pinhole camera sees
none of them. The camera-in-hand tracker (5-35), (5-37), (5-38) turns the camera
onto a desired image sequence and tracks it. The desired camera sways and turns
about its optical axis (0.4 rad/s) for 4 s, then slows down smoothly and rests from
``move_time`` = 7 s. It is a *tracking* preset: converged means ``||q~_v|| <= 1e-5``
and a pixel error <= 0.2 px at its default duration (10 s).

Why the rest: with a moving desired pose the closed loop (5-39),
``z* e_dot = -K_v e + W z~*``, leaves an error ``~ W z~*/K_v`` until the depth
estimate has converged, and far off the axis the regressor ``W`` (5-34) is so large
(``1 + m_e1^2 ~ 11``) that the adaptation gain must stay small (0.02) to keep the
first turn from throwing ``z*-hat`` away. With the motion never stopping, about
1.3 px remained at 10 s (q~_v still reached 4e-6).

``arm-catadioptric`` puts the same controller and camera model on the wrist of a
robot arm (:func:`armservo.scenarios.arm.build_arm_camera_in_hand`).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from armservo.control.catadioptric import CatadioptricTracker, build_catadioptric_tracker
from armservo.control.quaternion_tracking import TrackingGains
from armservo.geometry.camera import PinholeCamera
from armservo.geometry.catadioptric import CatadioptricCamera
from armservo.geometry.rotations import error_quaternion, quaternion_from_rotation, rot_x
from armservo.robot import load_robot_config
from armservo.scenarios.arm import ARM, ArmTeaching, build_arm_camera_in_hand
from armservo.scenarios.base import BuiltScenario, Scenario, ScenarioOptions, register
from armservo.scenarios.common import integrate_body_path, record_images
from armservo.sim.loop import FreeFlyingCamera
from armservo.sim.scene import points_in_frame, square_patch

__all__ = ["CH5", "ARM_XI", "look_at", "pinhole_60deg", "ch5_lyapunov", "arm_camera",
           "desired_twist_ch5", "pinhole_features_seen"]

# Our design (Chapter 5 prints none). World frame = patch frame, patch normal +z.
CH5 = {
    "A": np.array([[280.0, 0.0, 640.0], [0.0, 280.0, 512.0], [0.0, 0.0, 1.0]]),
    "xi": 0.8,
    "resolution": (1280, 1024),
    "rim_angle_deg": 105.0,  # the rim circle (r = 1.785, 500 px) fits in the sensor
    "half_side": 0.15,
    # eyes, look-at targets and extra rotations of the camera frames (world = patch)
    "reference_eye": (0.05, -0.05, 1.2), "reference_target": (0.0, 0.0, 0.0),
    "desired_eye": (-0.2, 0.15, 1.0), "desired_target": (0.05, 0.0, 0.0),
    "desired_roll_deg": 20.0,
    "initial_eye": (0.3, -0.25, 0.9), "initial_target": (0.0, 0.0, 0.0),
    "initial_pitch_deg": 82.0,  # optical axis turned this far away from the patch
    "K_w": (4.0, 4.0, 4.0), "K_v": (4.0, 4.0, 4.0), "gamma": 0.02,
    "z_star_hat0": 0.8,  # our rough guess of z_i* (true value in the summary)
    "frame_rate": 30.0,
    "move_time": 7.0,  # s: the desired camera comes to rest here
    "default_duration": 10.0,
    "pinhole_fov_deg": 60.0,
}

ARM_XI = 0.8  # mirror parameter used when the robot config's camera is a pinhole


def look_at(eye, target, roll: float = 0.0, up=(0.0, 1.0, 0.0)) -> pin.SE3:
    """``T_world_camera`` of a camera at ``eye`` whose optical axis (z) points at ``target``.

    The image x axis is horizontal w.r.t. ``up``; ``roll`` (rad) turns the camera about
    its optical axis.
    """
    eye, target, up = (np.asarray(a, dtype=float) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(up, z)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross((1.0, 0.0, 0.0), z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.column_stack((x, y, z))
    c, s = math.cos(roll), math.sin(roll)
    R = R @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return pin.SE3(R, eye)


def pinhole_60deg(resolution=CH5["resolution"], fov_deg: float = CH5["pinhole_fov_deg"]
                  ) -> PinholeCamera:
    """A pinhole camera of ``fov_deg`` horizontal field of view (for comparison)."""
    w, h = resolution
    f = 0.5 * w / math.tan(math.radians(0.5 * fov_deg))
    return PinholeCamera(np.array([[f, 0.0, 0.5 * w], [0.0, f, 0.5 * h], [0.0, 0.0, 1.0]]),
                         resolution)


def pinhole_features_seen(camera: PinholeCamera, points_cam: np.ndarray) -> int:
    """How many points (camera frame) a pinhole camera images: in front and in the image."""
    front = points_cam[:, 2] > camera.min_depth
    if not np.any(front):
        return 0
    return int(np.count_nonzero(camera.in_image(camera.project(points_cam[front],
                                                               check_bounds=False))))


def desired_twist_ch5(t: float) -> np.ndarray:
    """Body twist of the desired camera: a sway and a turn about the optical axis.

    The motion is full until ``move_time - 3`` s, then fades smoothly (cos^2) to rest
    at ``move_time``.
    """
    T = CH5["move_time"]
    if t <= T - 3.0:
        fade = 1.0
    else:
        fade = 0.0 if t >= T else math.cos(math.pi * (t - T + 3.0) / 6.0) ** 2
    s, c = math.sin(0.5 * t), math.cos(0.5 * t)
    return fade * np.array([0.06 * s, 0.05 * c, 0.03 * s, 0.05 * math.sin(0.7 * t), -0.04 * s, 0.4])


def ch5_lyapunov(points_world: np.ndarray, T_wc_star: pin.SE3, desired_pose_fn,
                 controller: CatadioptricTracker, gamma: float):
    """Ground truth of the loop and V of (5-42), for checks only.

    ``V = q~_v^T q~_v + (1 - q~_0)^2 + (z_i*/2) e^T e + z~_i*^2 / (2 gamma)`` with the
    true error (5-24) of the controller's feature and the true ``z_i*``.
    """
    i = controller.i
    O = points_world
    z_star = float(T_wc_star.actInv(O[i])[2])

    def truth(t: float, plant) -> dict:
        T_wc = plant.camera_pose()
        T_wd = desired_pose_fn(t)
        R = (T_wc.inverse() * T_wc_star).rotation  # F* relative to F
        R_d = (T_wd.inverse() * T_wc_star).rotation
        qt = error_quaternion(quaternion_from_rotation(R), quaternion_from_rotation(R_d))
        if qt[0] < 0:
            qt = -qt
        m = T_wc.actInv(O[i])
        md = T_wd.actInv(O[i])
        e = np.array([m[0] / m[2] - md[0] / md[2], m[1] / m[2] - md[1] / md[2],
                      math.log(m[2] / md[2])])  # (5-24)
        zt = z_star - controller.z_hat  # (5-40)
        qv = qt[1:]
        V = qv @ qv + (1.0 - qt[0]) ** 2 + 0.5 * z_star * e @ e + zt * zt / (2.0 * gamma)
        return {"V": V, "e_true": e}  # (5-42)

    return truth, {"V": (), "e_true": (3,)}


def _build_ch5(options: ScenarioOptions) -> BuiltScenario:
    c = CH5
    duration = options.duration if options.duration is not None else c["default_duration"]
    dt = options.dt
    camera = CatadioptricCamera(c["A"], c["xi"], c["resolution"],
                                rim_angle=math.radians(c["rim_angle_deg"]))
    O = square_patch(c["half_side"]).points
    Ts = look_at(c["reference_eye"], c["reference_target"])
    Td0 = look_at(c["desired_eye"], c["desired_target"], math.radians(c["desired_roll_deg"]))
    Ti = look_at(c["initial_eye"], c["initial_target"])
    T0 = Ti * pin.SE3(rot_x(math.radians(c["initial_pitch_deg"])), np.zeros(3))
    span = duration + 0.5
    poses = integrate_body_path(Td0, desired_twist_ch5, span, dt)
    step = max(1, int(round(1.0 / (c["frame_rate"] * dt))))
    idx = np.arange(0, len(poses), step)
    times = idx * dt
    frames = [poses[k] for k in idx]
    images = record_images(camera, O, frames)
    p_star = camera.project(points_in_frame(Ts.inverse(), O))
    m0 = points_in_frame(T0.inverse(), O)
    p0 = camera.project(m0)
    gains = TrackingGains(np.array(c["K_w"]), np.array(c["K_v"]), c["gamma"])
    ctrl = build_catadioptric_tracker(camera, p_star, times, images, p0, gains,
                                      c["z_star_hat0"])

    def desired_pose(t: float) -> pin.SE3:
        return poses[min(int(round(t / dt)), len(poses) - 1)]

    truth, shapes = ch5_lyapunov(O, Ts, desired_pose, ctrl, c["gamma"])
    off0 = np.degrees(camera.angle_off_axis(m0))
    pin60_visible = pinhole_features_seen(pinhole_60deg(), m0)
    dposes = np.array([pin.SE3ToXYZQUAT(T) for T in frames])
    return BuiltScenario(
        plant=FreeFlyingCamera(T0), camera=camera, controller=ctrl, points_world=O,
        duration=duration, truth=truth, truth_shapes=shapes,
        initial_pixels={"p": p0.tolist(), "p_star": p_star.tolist(), "p_d": images[0].tolist()},
        converge_px=0.2,
        scene={"target_pose": pin.SE3.Identity(), "desired_camera_poses": dposes,
               "desired_times": times, "reference_camera_pose": Ts,
               "camera_model": "catadioptric", "xi": c["xi"],
               "rim_angle_deg": c["rim_angle_deg"]},
        extra_summary={"camera_model": "catadioptric", "xi": c["xi"],
                       "feature": ctrl.i + 1, "z_star_hat0": c["z_star_hat0"],
                       "z_star_true": float(Ts.actInv(O[ctrl.i])[2]),
                       "initial_off_axis_deg": off0.tolist(),
                       "move_time_s": c["move_time"],
                       "pinhole_60deg_features_seen": pin60_visible},
    )


def arm_camera(robot: str | None) -> CatadioptricCamera:
    """The catadioptric camera of an arm scenario.

    The robot config's camera if it is catadioptric (``[camera] model =
    "catadioptric"`` with its ``xi``); otherwise the config's ``A`` and resolution
    with ``xi = ARM_XI`` (0.8), read as the intrinsics of camera and mirror (5-17).
    """
    spec = load_robot_config(robot or "ur5").camera
    xi = spec.xi if spec.model == "catadioptric" else ARM_XI
    return CatadioptricCamera(spec.A, xi, spec.resolution)


def _arm_controller(teach: ArmTeaching):
    c = ARM
    gains = TrackingGains(np.array(c["K_w"]), np.array(c["K_v"]), c["gamma"])
    z_hat0 = c["z_star_hat_factor"] * c["target_distance"]
    ctrl = build_catadioptric_tracker(teach.camera, teach.p_star, teach.times, teach.images,
                                      teach.p0, gains, z_hat0)
    truth, shapes = ch5_lyapunov(teach.points_world, teach.T_reference, teach.desired_pose,
                                 ctrl, c["gamma"])
    return ctrl, truth, shapes, {"z_star_hat0": z_hat0, "feature": ctrl.i + 1}


def _build_arm(options: ScenarioOptions) -> BuiltScenario:
    camera = arm_camera(options.robot)
    built = build_arm_camera_in_hand(options, _arm_controller, regulation=False, camera=camera)
    built.scene.update({"camera_model": "catadioptric", "xi": camera.xi})
    built.extra_summary.update({"camera_model": "catadioptric", "xi": camera.xi})
    return built


register(Scenario(
    "ch5-catadioptric",
    "Chapter 5: adaptive tracking with a central catadioptric camera (xi = 0.8). The "
    "features start 70+ deg off the optical axis, where a 60 deg pinhole camera sees "
    "none; the camera turns onto a desired image sequence and tracks it (free-flying).",
    "free-flying", CH5["default_duration"], _build_ch5))
register(Scenario(
    "arm-catadioptric",
    "Chapter 5 on a robot arm: the catadioptric tracker with the camera on the wrist "
    "tracks a desired image sequence recorded along a scripted path (QP resolver).",
    "arm", ARM["default_duration"], _build_arm))
