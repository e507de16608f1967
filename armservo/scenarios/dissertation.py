"""Free-flying presets that reproduce the dissertation's simulations (Section 3.5).

Conventions found by reproducing the printed pixels (see the reading guide):
``Rx(a) Ry(b) Rz(c)`` of Section 3.5 is computed as ``Rx(a) @ Rz(c) @ Ry(b)``, a
patch point is ``R O_i + x_f`` in the camera frame, and the printed pixel lists
follow the points in the order O1, O2, O4, O3.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from armservo.control.quaternion_tracking import TrackingGains
from armservo.geometry.camera import PinholeCamera
from armservo.geometry.rotations import rot_x, rot_y, rot_z
from armservo.scenarios.base import BuiltScenario, Scenario, ScenarioOptions, register
from armservo.scenarios.common import (
    build_tracker,
    camera_pose_from_printed,
    ch3_lyapunov,
    integrate_body_path,
    record_images,
)
from armservo.sim.loop import FreeFlyingCamera
from armservo.sim.scene import square_patch

__all__ = ["CH3", "printed_rotation", "PRINTED_ORDER"]

PRINTED_ORDER = [0, 1, 3, 2]  # printed lists follow O1, O2, O4, O3


def printed_rotation(a: float, b: float, c: float) -> np.ndarray:
    """The matrix printed as ``Rx(a) Ry(b) Rz(c)`` (degrees), computed as Rx Rz Ry."""
    return rot_x(math.radians(a)) @ rot_z(math.radians(c)) @ rot_y(math.radians(b))


# Section 3.5, (3-47)-(3-52); A from Section 3.6.
CH3 = {
    "A": np.array([[1545.1, 0.0, 640.0], [0.0, 1545.1, 512.0], [0.0, 0.0, 1.0]]),
    "resolution": (1280, 1024),
    "half_side": 0.15,
    "R1": (120.0, -20.0, -80.0), "x_f1": (0.5, 0.5, 4.0),  # F (initial camera)
    "R2": (160.0, 30.0, 30.0), "x_f2": (1.0, 1.0, 4.5),  # F* (reference)
    "R3": (240.0, -90.0, -30.0), "x_f3": (0.5, 1.0, 5.0),  # F_d(0)
    "K_w": (3.0, 3.0, 3.0), "K_v": (15.0, 15.0, 15.0), "gamma": 0.0002,
    "printed": {
        "p": [[907.91, 716.04], [791.93, 728.95], [762.84, 694.88], [871.02, 683.25]],
        "p_star": [[985.70, 792.70], [1043.4, 881.20], [980.90, 921.90], [922.00, 829.00]],
        "p_d": [[824.61, 853.91], [770.36, 878.49], [766.59, 790.50], [819.03, 762.69]],
    },
    # Our choice: a rough guess of z1* (the true value is 4.637 m).
    "z_star_hat0": 4.0,
    "frame_rate": 30.0,
}


def desired_twist_ch3(t: float) -> np.ndarray:
    """Desired camera body twist of Section 3.5: v_cd = 0.1 sin t [1, 1, 0], w_cd = [0, 0, 1.5]."""
    s = 0.1 * math.sin(t)
    return np.array([s, s, 0.0, 0.0, 0.0, 1.5])


def _build_ch3(options: ScenarioOptions, regulation: bool) -> BuiltScenario:
    c = CH3
    duration = options.duration if options.duration is not None else 10.0
    dt = options.dt
    camera = PinholeCamera(c["A"], c["resolution"])
    patch = square_patch(c["half_side"])
    T0 = camera_pose_from_printed(printed_rotation(*c["R1"]), c["x_f1"])
    Ts = camera_pose_from_printed(printed_rotation(*c["R2"]), c["x_f2"])
    Td0 = camera_pose_from_printed(printed_rotation(*c["R3"]), c["x_f3"])
    O = patch.points
    if regulation:
        poses = [Td0]
        times = np.array([0.0])
    else:
        # the desired camera's motion, integrated exactly at the control period, then
        # sampled at the camera's frame rate into the desired image sequence
        span = duration + 0.5
        poses = integrate_body_path(Td0, desired_twist_ch3, span, dt)
        step = max(1, int(round(1.0 / (c["frame_rate"] * dt))))
        idx = np.arange(0, len(poses), step)
        times = idx * dt
    frames = [poses[k] for k in (idx if not regulation else [0])]
    images = record_images(camera, O, frames)
    p_star = camera.project((Ts.inverse().rotation @ O.T).T + Ts.inverse().translation)
    p0 = camera.project((T0.inverse().rotation @ O.T).T + T0.inverse().translation)
    gains = TrackingGains(np.array(c["K_w"]), np.array(c["K_v"]), c["gamma"])
    ctrl = build_tracker(c["A"], p_star, times, images, p0, gains, c["z_star_hat0"])

    def desired_pose(t: float) -> pin.SE3:
        if regulation:
            return Td0
        return poses[min(int(round(t / dt)), len(poses) - 1)]

    truth, shapes = ch3_lyapunov(O, Ts, desired_pose, ctrl, c["gamma"])
    order = PRINTED_ORDER
    initial = {"p": p0[order].tolist(), "p_star": p_star[order].tolist(),
               "p_d": images[0][order].tolist()}
    dposes = np.array([pin.SE3ToXYZQUAT(T) for T in frames])
    return BuiltScenario(
        plant=FreeFlyingCamera(T0), camera=camera, controller=ctrl, points_world=O,
        duration=duration, truth=truth, truth_shapes=shapes, initial_pixels=initial,
        converge_px=1e-3 if regulation else 0.2,
        scene={"target_pose": pin.SE3.Identity(), "desired_camera_poses": dposes,
               "desired_times": times, "reference_camera_pose": Ts},
        extra_summary={"z_star_hat0": c["z_star_hat0"],
                       "z_star_true": float(Ts.inverse().act(O[0])[2]),
                       "printed_pixels": c["printed"]},
    )


register(Scenario(
    "ch3-tracking",
    "Section 3.5: camera-in-hand quaternion tracking of a desired image sequence that "
    "turns the plane more than 360 deg (free-flying camera, printed poses and gains).",
    "free-flying", 10.0, lambda o: _build_ch3(o, regulation=False)))
register(Scenario(
    "ch3-regulation",
    "Section 3.5 poses with a constant desired image (p_d(0)): regulation as the special "
    "case of tracking (free-flying camera).",
    "free-flying", 10.0, lambda o: _build_ch3(o, regulation=True)))
