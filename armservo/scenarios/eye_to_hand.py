"""Camera-to-hand scenarios (Section 3.4): a fixed camera, the patch on the object.

``ch3-eye-to-hand`` is the dissertation's unconstrained setting: the patch frame's
body twist is realised exactly. Section 3.4 prints no simulation; the preset reuses
the poses of Section 3.5 as poses of the patch relative to the fixed camera (so the
images are those printed in 3.5) and moves the desired patch with the twist of 3.5.
``arm-eye-to-hand`` puts the patch on the end effector and resolves its body twist
with the QP.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from armservo.control.camera_to_hand import CameraToHandTracker, desired_rotation_map
from armservo.control.desired import DesiredImageTrajectory
from armservo.control.quaternion_tracking import TrackingGains
from armservo.geometry.camera import PinholeCamera
from armservo.geometry.homography import EuclideanReconstructor, estimate_reference_normal
from armservo.geometry.rotations import error_quaternion, quaternion_from_rotation
from armservo.robot import VelocityResolver, load_robot
from armservo.scenarios.arm import ARM, pinhole_from_config, teaching_schedule
from armservo.scenarios.base import BuiltScenario, Scenario, ScenarioOptions, register
from armservo.scenarios.common import integrate_body_path
from armservo.scenarios.dissertation import CH3, PRINTED_ORDER, desired_twist_ch3, printed_rotation
from armservo.sim.arm import ArmPlant
from armservo.sim.loop import FreeFlyingPatch
from armservo.sim.scene import square_patch

__all__ = ["EYE_TO_HAND", "build_camera_to_hand", "eye_to_hand_lyapunov", "add_patch_frame"]

EYE_TO_HAND = {
    # free-flying preset: gains of Section 3.5 and our choice of Gamma and initial estimates
    "K_w": (3.0, 3.0, 3.0), "K_v": (15.0, 15.0, 15.0), "gamma": 2e-4,
    "Gamma": (3e-4, 3e-4, 3e-4),
    "z_star_hat0": 4.0,  # true z1* = 4.637 m
    "s_hat0": (0.12, 0.12, 0.0),  # true s1 = (0.15, 0.15, 0)
    # arm scenario
    "arm_K_w": (2.0, 2.0, 2.0), "arm_K_v": (4.0, 4.0, 4.0), "arm_gamma": 2e-3,
    "arm_Gamma": (4e-4, 4e-4, 4e-4),
    "camera_distance": 1.0,  # m from the patch at home, along its normal
    "patch_offset": 0.06,  # m from the end-effector frame along its z axis
}


def build_camera_to_hand(A: np.ndarray, p_star: np.ndarray, times: np.ndarray,
                         images: np.ndarray, p_initial: np.ndarray, R_star: np.ndarray,
                         gains: TrackingGains, Gamma, z_star_hat0: float, s_hat0,
                         feature: int = 0) -> CameraToHandTracker:
    """The Section 3.4 controller from measurable signals and the a-priori ``R*``."""
    views = [images[k] for k in np.linspace(0, len(images) - 1, min(len(images), 12)).astype(int)]
    normal = estimate_reference_normal(A, p_star, [p_initial, *views])
    desired = DesiredImageTrajectory(times, images, EuclideanReconstructor(A, p_star, normal),
                                     feature, rotation_map=desired_rotation_map(R_star))
    return CameraToHandTracker(EuclideanReconstructor(A, p_star, normal), desired, R_star,
                               gains, Gamma, z_star_hat0, s_hat0)


def eye_to_hand_lyapunov(s_points: np.ndarray, T_wc: pin.SE3, T_w_star: pin.SE3,
                         desired_pose_fn, controller: CameraToHandTracker, gamma: float,
                         Gamma, feature: int = 0):
    """Ground truth V of (3-45) for a fixed camera ``T_wc`` and the patch pose of the plant."""
    i = feature
    A = controller.A
    T_cw = T_wc.inverse()
    T_cs = T_cw * T_w_star
    R_star = T_cs.rotation
    z_star = float(T_cs.act(s_points[i])[2])
    Ginv = 1.0 / np.asarray(Gamma, dtype=float)

    def truth(t: float, plant) -> dict:
        T_cp = T_cw * plant.patch_pose()
        T_cd = T_cw * desired_pose_fn(t)
        q = quaternion_from_rotation(T_cp.rotation.T @ R_star)
        qd = quaternion_from_rotation(T_cd.rotation.T @ R_star)
        qt = error_quaternion(q, qd)
        if qt[0] < 0:
            qt = -qt
        mi, mdi = T_cp.act(s_points[i]), T_cd.act(s_points[i])
        pi, pdi = A @ (mi / mi[2]), A @ (mdi / mdi[2])
        e = np.array([pi[0] - pdi[0], pi[1] - pdi[1], math.log(mi[2] / mdi[2])])
        zt = z_star - controller.z_hat
        st = s_points[i] - controller.s_hat
        V = (qt[1:] @ qt[1:] + (1 - qt[0]) ** 2 + 0.5 * z_star * e @ e
             + zt * zt / (2 * gamma) + 0.5 * st @ (Ginv * st))  # (3-45)
        return {"V": V}

    return truth, {"V": ()}


def _build_preset(options: ScenarioOptions) -> BuiltScenario:
    c, e = CH3, EYE_TO_HAND
    duration = options.duration if options.duration is not None else 10.0
    dt = options.dt
    camera = PinholeCamera(c["A"], c["resolution"])
    patch = square_patch(c["half_side"])
    s = patch.points
    T_wc = pin.SE3.Identity()  # the world is the fixed camera's frame I
    T_p0 = pin.SE3(printed_rotation(*c["R1"]), np.array(c["x_f1"]))  # F
    T_ps = pin.SE3(printed_rotation(*c["R2"]), np.array(c["x_f2"]))  # F*
    T_pd0 = pin.SE3(printed_rotation(*c["R3"]), np.array(c["x_f3"]))  # F_d(0)
    poses = integrate_body_path(T_pd0, desired_twist_ch3, duration + 0.5, dt)
    step = max(1, int(round(1.0 / (c["frame_rate"] * dt))))
    idx = np.arange(0, len(poses), step)
    times = idx * dt

    def image(T: pin.SE3) -> np.ndarray:
        return camera.project(s @ T.rotation.T + T.translation)

    images = np.array([image(poses[k]) for k in idx])
    p_star, p0 = image(T_ps), image(T_p0)
    gains = TrackingGains(np.array(e["K_w"]), np.array(e["K_v"]), e["gamma"])
    ctrl = build_camera_to_hand(c["A"], p_star, times, images, p0, T_ps.rotation, gains,
                                e["Gamma"], e["z_star_hat0"], e["s_hat0"])

    def desired_pose(t: float) -> pin.SE3:
        return poses[min(int(round(t / dt)), len(poses) - 1)]

    truth, shapes = eye_to_hand_lyapunov(s, T_wc, T_ps, desired_pose, ctrl, e["gamma"],
                                         e["Gamma"])
    o = PRINTED_ORDER
    return BuiltScenario(
        plant=FreeFlyingPatch(T_wc, T_p0, s), camera=camera, controller=ctrl,
        points_world=s, duration=duration, truth=truth, truth_shapes=shapes,
        initial_pixels={"p": p0[o].tolist(), "p_star": p_star[o].tolist(),
                        "p_d": images[0][o].tolist()},
        converge_px=0.2,
        scene={"target_pose": T_p0, "moving_target": True,
               "desired_target_poses": np.array([pin.SE3ToXYZQUAT(poses[k]) for k in idx]),
               "desired_times": times, "reference_target_pose": T_ps},
        extra_summary={"z_star_hat0": e["z_star_hat0"], "s_hat0": list(e["s_hat0"]),
                       "z_star_true": float(T_ps.act(s[0])[2]), "s_true": s[0].tolist()},
    )


def add_patch_frame(robot, offset: float, name: str = "armservo_patch") -> int:
    """Add a frame for a patch on the end effector: its normal (z) along the end
    effector's x axis, ``offset`` metres out along the end effector's z axis."""
    mount = pin.SE3(pin.utils.rotate("y", math.pi / 2), np.array([0.0, 0.0, offset]))
    return robot.add_frame(name, robot.ee_frame_id, mount)


def _build_arm(options: ScenarioOptions) -> BuiltScenario:
    a, e = ARM, EYE_TO_HAND
    robot = load_robot(options.robot or "ur5")
    patch_id = add_patch_frame(robot, e["patch_offset"])
    duration = options.duration if options.duration is not None else a["default_duration"]
    dt = options.dt
    camera = pinhole_from_config(robot)  # the fixed camera has the config's intrinsics
    patch = square_patch(a["half_side"])
    s = patch.points
    q_home = robot.q_home.copy()

    def patch_pose(q: np.ndarray) -> pin.SE3:
        robot.forward(q)
        return pin.SE3(robot.frame_pose(patch_id))

    T_ps = patch_pose(q_home)  # F*: the patch at home is the reference
    # the fixed camera faces the patch at home, tilted, from camera_distance away
    T_wc = T_ps * pin.SE3(pin.utils.rotate("x", math.pi + a["target_tilt"]),
                          np.array([0.0, 0.0, e["camera_distance"]]))
    T_cw = T_wc.inverse()

    def image(T_wp: pin.SE3) -> np.ndarray:
        T = T_cw * T_wp
        return camera.project(s @ T.rotation.T + T.translation)

    sched = teaching_schedule(robot, duration, dt)
    q0 = sched.q0
    desired_poses = [patch_pose(sched.qpath(t)) for t in sched.tick_times]
    times = sched.frame_times
    frames = [patch_pose(sched.qpath(t)) for t in times]
    images = np.array([image(T) for T in frames])
    p_star, p0 = image(T_ps), image(patch_pose(q0))
    R_star = (T_cw * T_ps).rotation  # known a priori (Section 3.4.1)
    gains = TrackingGains(np.array(e["arm_K_w"]), np.array(e["arm_K_v"]), e["arm_gamma"])
    z_hat0 = 0.7 * e["camera_distance"]
    s_hat0 = 0.5 * s[0]
    ctrl = build_camera_to_hand(camera.A, p_star, times, images, p0, R_star, gains,
                                e["arm_Gamma"], z_hat0, s_hat0)

    def desired_pose(t: float) -> pin.SE3:
        return desired_poses[min(int(round(t / dt)), len(desired_poses) - 1)]

    truth, shapes = eye_to_hand_lyapunov(s, T_wc, T_ps, desired_pose, ctrl, e["arm_gamma"],
                                         e["arm_Gamma"])
    resolver = VelocityResolver(robot, patch_id, dt, solver=options.solver)
    plant = ArmPlant(robot, q0, resolver, patch_frame_id=patch_id, patch_points=s,
                     external_camera=lambda t: T_wc)
    return BuiltScenario(
        plant=plant, camera=camera, controller=ctrl, points_world=s, duration=duration,
        truth=truth, truth_shapes=shapes, converge_px=0.1, robot_name=robot.config.name,
        initial_pixels={"p": p0.tolist(), "p_star": p_star.tolist(), "p_d": images[0].tolist()},
        scene={"target_pose": T_ps, "moving_target": True, "robot": robot,
               "desired_target_poses": np.array([pin.SE3ToXYZQUAT(T) for T in frames]),
               "desired_times": times, "reference_target_pose": T_ps, "fixed_camera_pose": T_wc},
        extra_summary={"z_star_hat0": z_hat0, "s_hat0": s_hat0.tolist(),
                       "z_star_true": float((T_cw * T_ps).act(s[0])[2]),
                       "solver": options.solver},
    )


register(Scenario(
    "ch3-eye-to-hand",
    "Section 3.4 camera-to-hand tracking: a fixed camera watches the patch on a free-flying "
    "object, which tracks a desired image sequence (adaptive z* and s_i estimates).",
    "free-flying", 10.0, _build_preset))
register(Scenario(
    "arm-eye-to-hand",
    "Section 3.4 on a robot arm: the patch rides on the end effector, a fixed camera films "
    "it, and the QP resolves the patch frame's body twist.",
    "arm", ARM["default_duration"], _build_arm))
