"""Chapter 4 scenarios: daisy-chaining tracking with a moving camera.

``ch4-daisy-chain`` (free-flying) is Section 4.7: the world frame is the fixed
reference camera I_R; the reference patch pi* is fixed; the moving camera I
translates with the printed velocity ``[0.1 sin 3t, 0.1 sin 2t, 0.1 sin t]`` m/s
(expressed in I, no rotation) along a scripted path the controller does not know;
the desired patch pi_d was moved by the printed body twist
``v_cd = 0.1 sin t [1, 1, 1]``, ``w_cd = [0.1 sin t, 0.1 sin t, 0.5]`` and filmed by
I_R at 30 frames/s (the desired video); the controlled patch pi is integrated
exactly on SE(3) by the commanded body twist.

Printed conventions (reading guide): ``Rx(180) Ry(0) Rz(theta)`` is
``rot_x(180) @ rot_z(theta)``, a point of a patch is ``x + R s_i``, and the printed
pixel lists follow s_1..s_4.

``arm-daisy-chain``: the arm carries pi (an OP frame added at the end effector), pi*
lies on the table, camera I hovers over the workspace like a drone (translating and
turning slowly on a scripted path), and the fixed camera I_R recorded the desired
video beforehand while the arm moved pi along a scripted joint path. The QP resolves
the body twist of the patch frame.

Measurement rows (what the controller receives, and the log's ``p``/``p_d``): the N
pixels of pi in camera I first, then the N pixels of pi* in camera I. The runner's
``final_pixel_error_px`` (over all 2N rows of ``points_world``) is then the largest
distance between pi's pixels and its desired pixels in camera I (see
:mod:`armservo.control.daisy_chain`); the rows of pi* contribute zero.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pinocchio as pin

from armservo.control.daisy_chain import DaisyChainTracker
from armservo.control.desired import DesiredImageTrajectory
from armservo.control.quaternion_tracking import TrackingGains
from armservo.errors import ConfigError
from armservo.geometry.camera import PinholeCamera
from armservo.geometry.daisy_chain import (
    DaisyChainReconstructor,
    depths_from_known_patch,
    desired_rotation_map_441,
    quaternion_441_from_rotation,
)
from armservo.geometry.rotations import error_quaternion, rot_x, rot_z
from armservo.robot import VelocityResolver, load_robot
from armservo.scenarios.arm import teaching_schedule
from armservo.scenarios.base import BuiltScenario, Scenario, ScenarioOptions, register
from armservo.scenarios.common import integrate_body_path
from armservo.sim.arm import ArmPlant

__all__ = [
    "CH4",
    "ARM4",
    "ch4_rotation",
    "ch4_points",
    "desired_twist_ch4",
    "camera_path_ch4",
    "DaisyChainPlant",
    "DaisyChainArmPlant",
    "build_daisy_chain_tracker",
    "daisy_chain_lyapunov",
    "add_patch_frame",
    "look_at",
]

PRINTED_KEYS = ("p", "p_star", "p_r_star", "p_rd")

# Section 4.7
CH4 = {
    "A1": np.array([[1545.1, 0.0, 640.0], [0.0, 1545.1, 512.0], [0.0, 0.0, 1.0]]),
    "A2": np.array([[1545.1, 0.0, 640.0], [0.0, 1545.1, 512.0], [0.0, 0.0, 1.0]]),
    # The printed pixels reach v = 1197 (p_3*(0)) and v = 1149 (p_r4*), beyond a
    # 1280 x 1024 sensor; our choice: a 1280 x 1536 image (the principal point is
    # printed, the size is not).
    "resolution": (1280, 1536),
    "s": np.array([[0.0, 0.15, 0.0], [0.15, 0.15, 0.0], [0.15, 0.0, 0.0], [-0.15, 0.0, 0.0]]),
    "theta_R": 40.0, "x_f": (-0.5, 0.5, 4.0),  # F to I at t = 0
    "theta_R_star": -20.0, "x_f_star": (1.0, 1.5, 3.5),  # F* to I at t = 0
    "theta_R_rd": 20.0, "x_frd": (0.5, 1.5, 6.0),  # F_d to I_R at t = 0
    "theta_R_r_star": 80.0, "x_fr_star": (-1.0, 1.5, 4.0),  # F* to I_R
    "K_w": (1.0, 1.0, 1.0), "K_v": (5.0, 5.0, 5.0), "gamma": 20.0,
    "feature": 0,  # s_1 is the feature of (4-46), (4-54)
    # Our choices (not printed): z_r1*-hat(0), the desired video's frame rate and the
    # default duration. z_star_hat0 = None: initialised from the reference image p_r*
    # with the known s_i (depths_from_known_patch); a number: that value, m (the true
    # z_r1* is 4.0 m). With K_w = 1 the rotation error obeys
    # tan(theta/4) = tan(theta0/4) exp(-t/2) (4-53); theta0 = 120 deg, so
    # ||q~_v|| <= 1e-5 needs t >= 23.3 s: 25 s leaves a factor 2.3.
    "z_star_hat0": None,
    "frame_rate": 30.0,
    "default_duration": 25.0,
    "printed": {
        "p": [[411.9, 662.6], [453.4, 623.3], [487.5, 665.7], [405.1, 745.7]],
        "p_star": [[1104.1, 1112.0], [1166.3, 1134.6], [1143.7, 1196.8], [1019.2, 1151.5]],
        "p_r_star": [[196.7, 1081.4], [206.7, 1024.3], [263.8, 1034.4], [243.7, 1148.5]],
        "p_rd": [[755.5, 862.0], [791.8, 848.8], [805.1, 885.1], [732.5, 911.5]],
    },
}


def ch4_rotation(theta_deg: float) -> np.ndarray:
    """The printed ``Rx(180) Ry(0) Rz(theta)`` of Section 4.7."""
    return rot_x(math.pi) @ rot_z(math.radians(theta_deg))


def ch4_points(R: np.ndarray, x, s: np.ndarray) -> np.ndarray:
    """Points ``x + R s_i`` of a patch in a camera frame, (4-2)-(4-4)."""
    return s @ np.asarray(R).T + np.asarray(x, dtype=float)


def desired_twist_ch4(t: float) -> np.ndarray:
    """Body twist of F_d in F_d, Section 4.7: ``v_cd = 0.1 sin t [1,1,1]``,
    ``w_cd = [0.1 sin t, 0.1 sin t, 0.5]``."""
    s = 0.1 * math.sin(t)
    return np.array([s, s, s, s, s, 0.5])


def camera_path_ch4(T0: pin.SE3) -> Callable[[float], pin.SE3]:
    """Pose of the moving camera I: linear velocity ``[0.1 sin 3t, 0.1 sin 2t, 0.1 sin t]``
    expressed in I and no rotation, integrated in closed form from ``T0``."""
    R0, x0 = T0.rotation.copy(), T0.translation.copy()

    def pose(t: float) -> pin.SE3:
        c = np.array(((1.0 - math.cos(3 * t)) / 30.0, (1.0 - math.cos(2 * t)) / 20.0,
                      (1.0 - math.cos(t)) / 10.0))
        return pin.SE3(R0, x0 + R0 @ c)

    return pose


class DaisyChainPlant:
    """Free-flying controlled patch pi and a camera I moving on a scripted path.

    The patch frame's body twist ``(v, w)`` is integrated exactly,
    ``T <- T exp6(xi dt)``. :meth:`sense` returns camera I's pose and the world points
    of pi (rows 0..N-1) stacked over those of pi* (rows N..2N-1).

    Parameters
    ----------
    camera_pose_fn : callable
        ``t -> T_world_camera`` of camera I.
    T_world_patch : pinocchio.SE3
        Initial pose of F.
    patch_points : numpy.ndarray, shape (N, 3)
        ``s_i`` in F.
    static_points : numpy.ndarray, shape (N, 3)
        World points of pi*.
    """

    def __init__(self, camera_pose_fn: Callable[[float], pin.SE3], T_world_patch: pin.SE3,
                 patch_points: np.ndarray, static_points: np.ndarray):
        self.camera_pose_fn = camera_pose_fn
        self.T = pin.SE3(T_world_patch)
        self.s = np.asarray(patch_points, dtype=float)
        n = self.s.shape[0]
        self._points = np.empty((n + len(static_points), 3))
        self._points[n:] = np.asarray(static_points, dtype=float)
        self._n = n
        self._T_wc = camera_pose_fn(0.0)

    def sense(self, t: float) -> tuple[pin.SE3, np.ndarray]:
        """Camera I's pose at ``t`` and the stacked world points of pi and pi*."""
        self._T_wc = self.camera_pose_fn(t)
        np.matmul(self.s, self.T.rotation.T, out=self._points[:self._n])
        self._points[:self._n] += self.T.translation
        return self._T_wc, self._points

    def camera_pose(self) -> pin.SE3:
        """Camera I's pose at the last :meth:`sense`."""
        return self._T_wc

    def patch_pose(self) -> pin.SE3:
        """Current pose of the controlled patch frame F."""
        return self.T

    def apply(self, twist: np.ndarray, dt: float) -> dict[str, np.ndarray | float]:
        """Integrate the body twist of F exactly over ``dt`` (zero-order hold)."""
        self.T = self.T * pin.exp6(pin.Motion(np.asarray(twist, dtype=float) * dt))
        return {"patch_pose": pin.SE3ToXYZQUAT(self.T)}

    def stop(self) -> None:
        """Nothing to stop: no velocity state."""

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """The patch pose is logged."""
        return {"patch_pose": (7,)}


class DaisyChainArmPlant:
    """An :class:`~armservo.sim.arm.ArmPlant` carrying pi, plus the fixed pi* on the table.

    :meth:`sense` stacks the world points of pi (carried by the arm) over those of pi*,
    like :class:`DaisyChainPlant`. The last plant signals are kept so that checks can
    tell whether a joint bound was active.
    """

    def __init__(self, arm: ArmPlant, static_points: np.ndarray):
        self.arm = arm
        n = arm.patch_points.shape[0]
        self._n = n
        self._points = np.empty((n + len(static_points), 3))
        self._points[n:] = np.asarray(static_points, dtype=float)
        self.last_active_bounds = 0.0

    @property
    def q(self) -> np.ndarray:
        """Joint configuration (for the viewer)."""
        return self.arm.q

    @property
    def robot(self):
        """The robot."""
        return self.arm.robot

    def sense(self, t: float) -> tuple[pin.SE3, np.ndarray]:
        """Forward kinematics; camera I's pose and the stacked points of pi and pi*."""
        T_wc, pts = self.arm.sense(t)
        self._points[:self._n] = pts
        return T_wc, self._points

    def camera_pose(self) -> pin.SE3:
        """Camera I's pose at the last :meth:`sense`."""
        return self.arm.camera_pose()

    def patch_pose(self) -> pin.SE3:
        """Pose of the patch frame at the last :meth:`sense`."""
        return self.arm.patch_pose()

    def apply(self, twist: np.ndarray, dt: float) -> dict[str, np.ndarray | float]:
        """Resolve the patch frame's body twist with the QP and integrate one step.

        Adds ``patch_pose``: the pose of the patch frame sensed this tick (before the step).
        """
        T = self.arm.patch_pose()
        sig = self.arm.apply(twist, dt)
        self.last_active_bounds = float(sig["active_bounds"])
        sig["patch_pose"] = pin.SE3ToXYZQUAT(T)
        return sig

    def stop(self) -> None:
        """Zero the joint velocity."""
        self.arm.stop()

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """Joint signals of the arm and the patch pose."""
        return {**self.arm.log_shapes(), "patch_pose": (7,)}


def build_daisy_chain_tracker(A1: np.ndarray, A2: np.ndarray, p_r_star: np.ndarray,
                              R_r_star: np.ndarray, times: np.ndarray, images: np.ndarray,
                              s: np.ndarray, gains: TrackingGains, z_star_hat0: float,
                              feature: int = 0) -> DaisyChainTracker:
    """The Chapter 4 controller from measurable signals, the known ``R_r*`` and ``s_i``.

    Parameters
    ----------
    A1, A2 : numpy.ndarray
        Intrinsics of cameras I and I_R.
    p_r_star : numpy.ndarray, shape (N, 2)
        Pixels of pi* in I_R.
    R_r_star : numpy.ndarray, shape (3, 3)
        Rotation from F* to I_R (known a priori).
    times, images : numpy.ndarray
        The desired video of I_R, (K,) and (K, N, 2).
    s : numpy.ndarray, shape (N, 3)
        Feature points in F.
    gains : TrackingGains
    z_star_hat0 : float
    feature : int
    """
    chain = DaisyChainReconstructor(A1, A2, p_r_star, R_r_star)
    desired = DesiredImageTrajectory(times, images, chain.desired_reconstructor(), feature,
                                     rotation_map=desired_rotation_map_441(R_r_star))
    return DaisyChainTracker(chain, desired, s[feature], gains, z_star_hat0)


def daisy_chain_lyapunov(s: np.ndarray, T_w_ref: pin.SE3, T_w_star: pin.SE3,
                         desired_pose_fn: Callable[[float], pin.SE3],
                         controller: DaisyChainTracker, gamma: float,
                         camera_A1: np.ndarray, feature: int = 0, on_step=None):
    """Ground truth of (4-59) for checks: ``truth(t, plant) -> {"V", "p_d_true_error"}``.

    ``V = q~_v.q~_v + (1 - q~_0)^2 + z_ri*/2 e.e + (z_ri* - z_hat)^2 / (2 gamma)`` with
    ``q~`` of ``R'^T R_rd``, ``e`` of (4-46) from the true points of pi and pi_d in I_R,
    and the estimate the controller used at this tick. ``p_d_true_error`` is the
    largest distance between the controller's ``p_d`` (pi at the desired pose, in I,
    from measured signals) and its ground truth. ``on_step(t, V, plant)`` is called
    after each evaluation (joint-limit bookkeeping of the arm scenario).
    """
    i = feature
    T_ref_w = T_w_ref.inverse()
    z_star = float((T_ref_w * T_w_star).act(s[i])[2])  # z_ri*
    A1 = np.asarray(camera_A1, dtype=float)
    n = s.shape[0]
    s_i = np.array(s[i], dtype=float)

    def truth(t: float, plant) -> dict:
        T_rp = T_ref_w * plant.patch_pose()  # F in I_R: (R', x_fr')
        T_wd = desired_pose_fn(t)
        T_rd = T_ref_w * T_wd  # F_d in I_R
        qt = error_quaternion(quaternion_441_from_rotation(T_rp.rotation),
                              quaternion_441_from_rotation(T_rd.rotation))  # (4-44)
        q0, q1, q2, q3 = qt.tolist()
        if q0 < 0.0:
            q0 = -q0
        mx, my, mz = T_rp.act(s_i).tolist()
        dx, dy, dz = T_rd.act(s_i).tolist()
        e0, e1, e2 = mx / mz - dx / dz, my / mz - dy / dz, math.log(mz / dz)  # (4-46)
        zt = z_star - controller.z_hat_used
        V = (q1 * q1 + q2 * q2 + q3 * q3 + (1.0 - q0) ** 2
             + 0.5 * z_star * (e0 * e0 + e1 * e1 + e2 * e2) + zt * zt / (2.0 * gamma))  # (4-59)
        err = 0.0
        if controller.last_p_d is not None:
            T_cd = plant.camera_pose().actInv(T_wd)
            X = s @ T_cd.rotation.T + T_cd.translation
            d = (X[:, :2] / X[:, 2:3]) @ A1[:2, :2].T + A1[:2, 2] - controller.last_p_d[:n]
            err = math.sqrt(float((d * d).sum(axis=1).max()))
        if on_step is not None:
            on_step(t, V, plant)
        return {"V": V, "p_d_true_error": err}

    return truth, {"V": (), "p_d_true_error": ()}


# --- Section 4.7 preset -------------------------------------------------------------
def _build_preset(options: ScenarioOptions) -> BuiltScenario:
    c = CH4
    duration = options.duration if options.duration is not None else c["default_duration"]
    dt = options.dt
    s = c["s"]
    cam1 = PinholeCamera(c["A1"], c["resolution"])
    cam2 = PinholeCamera(c["A2"], c["resolution"])
    T_w_ref = pin.SE3.Identity()  # the world is the reference camera I_R
    T_w_star = pin.SE3(ch4_rotation(c["theta_R_r_star"]), np.array(c["x_fr_star"]))  # F*
    T_I_star = pin.SE3(ch4_rotation(c["theta_R_star"]), np.array(c["x_f_star"]))
    T_w_I0 = T_w_star * T_I_star.inverse()  # camera I at t = 0
    T_w_F0 = T_w_I0 * pin.SE3(ch4_rotation(c["theta_R"]), np.array(c["x_f"]))  # F(0)
    T_w_Fd0 = pin.SE3(ch4_rotation(c["theta_R_rd"]), np.array(c["x_frd"]))  # F_d(0)
    cam_path = camera_path_ch4(T_w_I0)
    # the desired patch's motion, integrated exactly at the control period, filmed by
    # I_R at the frame rate: the desired video
    poses = integrate_body_path(T_w_Fd0, desired_twist_ch4, duration + 0.5, dt)
    step = max(1, int(round(1.0 / (c["frame_rate"] * dt))))
    idx = np.arange(0, len(poses), step)
    times = idx * dt

    def image(camera, T_cam_patch: pin.SE3) -> np.ndarray:
        return camera.project(ch4_points(T_cam_patch.rotation, T_cam_patch.translation, s))

    images = np.array([image(cam2, T_w_ref.inverse() * poses[k]) for k in idx])
    p_r_star = image(cam2, T_w_ref.inverse() * T_w_star)
    p0 = image(cam1, T_w_I0.inverse() * T_w_F0)
    p_star0 = image(cam1, T_I_star)
    gains = TrackingGains(np.array(c["K_w"]), np.array(c["K_v"]), c["gamma"])
    z_hat0 = c["z_star_hat0"]
    if z_hat0 is None:  # from the reference image and the known feature geometry
        z_hat0 = float(depths_from_known_patch(c["A2"], p_r_star, s)[c["feature"]])
    ctrl = build_daisy_chain_tracker(c["A1"], c["A2"], p_r_star, T_w_star.rotation, times,
                                     images, s, gains, z_hat0, c["feature"])

    def desired_pose(t: float) -> pin.SE3:
        return poses[min(int(round(t / dt)), len(poses) - 1)]

    truth, shapes = daisy_chain_lyapunov(s, T_w_ref, T_w_star, desired_pose, ctrl, c["gamma"],
                                         c["A1"], c["feature"])
    star_world = ch4_points(T_w_star.rotation, T_w_star.translation, s)
    plant = DaisyChainPlant(cam_path, T_w_F0, s, star_world)
    points0 = np.vstack((ch4_points(T_w_F0.rotation, T_w_F0.translation, s), star_world))
    printed = c["printed"]
    initial = {"p": p0.tolist(), "p_star": p_star0.tolist(), "p_r_star": p_r_star.tolist(),
               "p_rd": images[0].tolist()}
    residual = {k: float(np.max(np.linalg.norm(np.array(initial[k]) - np.array(printed[k]),
                                               axis=1))) for k in PRINTED_KEYS}
    return BuiltScenario(
        plant=plant, camera=cam1, controller=ctrl, points_world=points0, duration=duration,
        truth=truth, truth_shapes=shapes, initial_pixels=initial, converge_px=0.2,
        pixel_groups={"pi": (0, 4), "pi_star": (4, 8)},
        scene={"target_pose": T_w_F0, "moving_target": True,
               "patch_points": s, "static_points": star_world,
               "desired_target_poses": np.array([pin.SE3ToXYZQUAT(poses[k]) for k in idx]),
               "desired_times": times, "reference_target_pose": T_w_star,
               "reference_camera_pose": T_w_ref, "reference_camera": cam2,
               "fixed_camera_pose": T_w_I0},
        extra_summary={"z_star_hat0": z_hat0,
                       "z_star_true": float(T_w_star.act(s[c["feature"]])[2]),
                       "printed_pixels": printed, "printed_pixel_residual_px": residual,
                       "measurement_rows": "pi in camera I (rows 0-3), then pi* in camera I "
                                           "(rows 4-7)"},
    )


register(Scenario(
    "ch4-daisy-chain",
    "Section 4.7: daisy-chaining tracking. A moving camera (unknown scripted path) films the "
    "controlled patch and a fixed reference patch; the desired trajectory is a video recorded "
    "beforehand by a fixed reference camera (free-flying patch, printed poses and gains).",
    "free-flying", CH4["default_duration"], _build_preset))


# --- arm scenario -----------------------------------------------------------------------
ARM4 = {
    "half_side": 0.05,  # s_i = half_side x the shape of Section 4.7 (0.15 m there)
    "patch_offset": 0.08,  # m from the end-effector frame, against its z axis
    "star_offset": (0.26, 0.0, 0.0),  # pi* on the table: home patch (x, y) + this, z = 0
    # camera I ("drone"): above the workspace, looking down, scripted path
    "A1": np.array([[700.0, 0.0, 320.0], [0.0, 700.0, 240.0], [0.0, 0.0, 1.0]]),
    "resolution1": (640, 480),
    "drone_height": 1.45,  # m above the table
    "drone_speed": 0.04,  # m/s scale of [sin 3t, sin 2t, sin t]
    "drone_yaw": 0.15,  # rad amplitude of a slow yaw, sin(0.5 t)
    "drone_roll": 0.05,  # rad amplitude of a slow roll, sin(0.7 t)
    # fixed reference camera I_R: on a pole beside the table, looking at the workspace
    "A2": np.array([[900.0, 0.0, 400.0], [0.0, 900.0, 300.0], [0.0, 0.0, 1.0]]),
    "resolution2": (800, 600),
    "ref_eye": (0.0, -1.0, 1.0),  # m, relative to the home patch (x, y) and the table
    "ref_target_weight": 0.7,  # I_R aims at this blend of the home patch and pi*
    "move_time": 4.0,  # s of scripted teaching motion (amplitude, frame rate: ARM's)
    "K_w": (2.0, 2.0, 2.0), "K_v": (3.0, 3.0, 3.0), "gamma": 2.0,
    "z_star_hat0": 1.0,  # m, rough guess of z_r1* (1.44 m on the UR5, 1.41 m on the Panda)
    "default_duration": 8.0,
}


def look_at(eye, target) -> pin.SE3:
    """``T_world_camera`` of a camera at ``eye`` whose optical axis (z) points at ``target``,
    image x to the right and y down (world z up)."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:
        raise ConfigError("look_at: the optical axis is vertical; give another up direction")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return pin.SE3(np.column_stack((x, y, z)), eye)


def add_patch_frame(robot, offset: float, name: str = "armservo_patch") -> int:
    """Add an OP frame at the end effector for a patch facing away from the flange.

    The frame is ``offset`` metres back from the end-effector frame along its z axis
    and turned by Rx(180): its normal (z) points against the flange's axis (up when the
    tool points down).
    """
    placement = pin.SE3(rot_x(math.pi), np.array([0.0, 0.0, -offset]))
    return robot.add_frame(name, robot.ee_frame_id, placement)


def _drone_path(T0: pin.SE3, speed: float, yaw: float, roll: float):
    R0, x0 = T0.rotation.copy(), T0.translation.copy()

    def pose(t: float) -> pin.SE3:
        c = speed * np.array(((1.0 - math.cos(3 * t)) / 3.0, (1.0 - math.cos(2 * t)) / 2.0,
                              1.0 - math.cos(t)))
        R = R0 @ rot_z(yaw * math.sin(0.5 * t)) @ rot_x(roll * math.sin(0.7 * t))
        return pin.SE3(R, x0 + R0 @ c)

    return pose


def _build_arm(options: ScenarioOptions) -> BuiltScenario:
    c = ARM4
    robot = load_robot(options.robot or "ur5")
    patch_id = add_patch_frame(robot, c["patch_offset"])
    duration = options.duration if options.duration is not None else c["default_duration"]
    dt = options.dt
    h = c["half_side"]
    s = CH4["s"] * (h / 0.15)
    cam1 = PinholeCamera(c["A1"], c["resolution1"])
    cam2 = PinholeCamera(c["A2"], c["resolution2"])
    q_home = robot.q_home.copy()

    def patch_pose(q: np.ndarray) -> pin.SE3:
        robot.forward(q)
        return pin.SE3(robot.frame_pose(patch_id))

    T_home = patch_pose(q_home)
    xh = T_home.translation
    # pi* lies flat on the table (z up), beside the patch's home position
    T_w_star = pin.SE3(np.eye(3), np.array([xh[0], xh[1], 0.0]) + np.array(c["star_offset"]))
    star_world = ch4_points(T_w_star.rotation, T_w_star.translation, s)
    mid = 0.5 * (xh + T_w_star.translation)
    # camera I: above the middle of the workspace, looking straight down
    T_w_I0 = pin.SE3(rot_x(math.pi), np.array([mid[0], mid[1], c["drone_height"]]))
    drone = _drone_path(T_w_I0, c["drone_speed"], c["drone_yaw"], c["drone_roll"])
    wgt = c["ref_target_weight"]
    T_w_ref = look_at(np.array([xh[0], xh[1], 0.0]) + np.array(c["ref_eye"]),
                      wgt * xh + (1.0 - wgt) * T_w_star.translation)
    T_ref_w = T_w_ref.inverse()

    def image(camera, T_cam_patch: pin.SE3) -> np.ndarray:
        return camera.project(ch4_points(T_cam_patch.rotation, T_cam_patch.translation, s))

    sched = teaching_schedule(robot, duration, dt, move_time=c["move_time"])
    q0 = sched.q0
    desired_poses = [patch_pose(sched.qpath(t)) for t in sched.tick_times]
    times = sched.frame_times
    frames = [patch_pose(sched.qpath(t)) for t in times]
    images = np.array([image(cam2, T_ref_w * T) for T in frames])  # desired video of I_R
    p_r_star = image(cam2, T_ref_w * T_w_star)
    T_F0 = patch_pose(q0)
    p0 = image(cam1, drone(0.0).inverse() * T_F0)
    p_star0 = image(cam1, drone(0.0).inverse() * T_w_star)
    R_r_star = (T_ref_w * T_w_star).rotation  # known a priori
    gains = TrackingGains(np.array(c["K_w"]), np.array(c["K_v"]), c["gamma"])
    ctrl = build_daisy_chain_tracker(c["A1"], c["A2"], p_r_star, R_r_star, times, images, s,
                                     gains, c["z_star_hat0"])

    def desired_pose(t: float) -> pin.SE3:
        return desired_poses[min(int(round(t / dt)), len(desired_poses) - 1)]

    limits = {"ticks_limit_active": 0, "ticks_V_increase": 0,
              "ticks_V_increase_with_limit_active": 0,
              "max_V_increase_with_limit_active": 0.0, "V0": None, "V_prev": None}
    summary: dict = {}

    def on_step(t: float, V: float, plant) -> None:
        # plant.last_active_bounds: the bounds active in the step that led to this V
        active = plant.last_active_bounds > 0 and t > 0.0
        if limits["V0"] is None:
            limits["V0"] = V
        if active:
            limits["ticks_limit_active"] += 1
        Vp = limits["V_prev"]
        if Vp is not None and V - Vp > 1e-9 * limits["V0"]:  # the runner's threshold
            limits["ticks_V_increase"] += 1
            if active:
                limits["ticks_V_increase_with_limit_active"] += 1
                limits["max_V_increase_with_limit_active"] = max(
                    limits["max_V_increase_with_limit_active"], (V - Vp) / limits["V0"])
        limits["V_prev"] = V
        summary["joint_limit_active_ticks"] = limits["ticks_limit_active"]
        summary["lyapunov_increase_with_joint_limit_active"] = \
            limits["ticks_V_increase_with_limit_active"] > 0
        summary["lyapunov_increase_ticks_with_joint_limit_active"] = \
            limits["ticks_V_increase_with_limit_active"]
        summary["lyapunov_max_increase_with_joint_limit_active"] = \
            limits["max_V_increase_with_limit_active"]

    truth, shapes = daisy_chain_lyapunov(s, T_w_ref, T_w_star, desired_pose, ctrl, c["gamma"],
                                         c["A1"], on_step=on_step)
    resolver = VelocityResolver(robot, patch_id, dt, solver=options.solver)
    arm = ArmPlant(robot, q0, resolver, patch_frame_id=patch_id, patch_points=s,
                   external_camera=drone)
    plant = DaisyChainArmPlant(arm, star_world)
    points0 = np.vstack((ch4_points(T_F0.rotation, T_F0.translation, s), star_world))
    summary.update({
        "solver": options.solver, "z_star_hat0": c["z_star_hat0"],
        "z_star_true": float((T_ref_w * T_w_star).act(s[0])[2]),
        "patch_frame": "armservo_patch", "joint_limit_active_ticks": 0,
        "lyapunov_increase_with_joint_limit_active": False,
        "measurement_rows": "pi in camera I (rows 0-3), then pi* in camera I (rows 4-7)"})
    return BuiltScenario(
        plant=plant, camera=cam1, controller=ctrl, points_world=points0, duration=duration,
        truth=truth, truth_shapes=shapes, converge_px=0.1, robot_name=robot.config.name,
        pixel_groups={"pi": (0, 4), "pi_star": (4, 8)},
        initial_pixels={"p": p0.tolist(), "p_star": p_star0.tolist(),
                        "p_r_star": p_r_star.tolist(), "p_rd": images[0].tolist()},
        scene={"target_pose": T_F0, "moving_target": True, "robot": robot,
               "patch_points": s, "static_points": star_world,
               "desired_target_poses": np.array([pin.SE3ToXYZQUAT(T) for T in frames]),
               "desired_times": times, "reference_target_pose": T_w_star,
               "reference_camera_pose": T_w_ref, "reference_camera": cam2,
               "fixed_camera_pose": drone(0.0)},
        extra_summary=summary,
    )


register(Scenario(
    "arm-daisy-chain",
    "Chapter 4 on a robot arm: the arm carries the controlled patch, a drone camera on a "
    "scripted path films it and a patch on the table; a fixed camera recorded the desired "
    "video beforehand; the QP resolves the patch frame's body twist.",
    "arm", ARM4["default_duration"], _build_arm))
