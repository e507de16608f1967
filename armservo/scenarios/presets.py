"""The dissertation's simulations as free-flying rigs, from the printed numbers.

Conventions found by reproducing the printed pixels (see the reading guide):
``Rx(a) Ry(b) Rz(c)`` of Sections 3.5, 6.7 and 7.5 is computed as ``Rx @ Rz @ Ry``; a
patch point is ``R O_i + x_f`` in the camera frame; the printed lists follow the points
in the order O1, O2, O4, O3; vanishing points are directions in F* (``p_v* = A m_v``,
``p_v(0) = A R m_v``). Chapter 4 writes ``Rx(180) Rz(theta)`` and ``x + R s_i``.
Chapter 5 prints no simulation: its rig is our design.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from armservo.geometry.camera import PinholeCamera
from armservo.geometry.catadioptric import CatadioptricCamera
from armservo.geometry.rotations import rot_x, rot_y, rot_z
from armservo.scenarios.arms import daisy_initial_pixels
from armservo.scenarios.model import Motion, Rig, View
from armservo.sim.plants import CameraMount
from armservo.sim.scene import look_at, square_patch

__all__ = ["PRINTED_ORDER", "Setup", "SECTION_3_5", "SECTION_4_7", "CHAPTER_5", "SECTION_6_7",
           "SECTION_7_5", "printed_rotation", "camera_pose_from_printed", "rig_3_5",
           "rig_3_4", "rig_4_7", "rig_5", "rig_6_7", "rig_7_5", "fit_printed_poses",
           "twist_3_5", "twist_4_7", "twist_5"]

PRINTED_ORDER = [0, 1, 3, 2]  # printed lists follow O1, O2, O4, O3


@dataclass(frozen=True)
class Setup:
    """One printed simulation: intrinsics, poses, gains and the printed pixels.

    ``poses`` maps ``"F"``, ``"F*"``, ``"F_d"`` (and more in Chapter 4) to the printed
    rotation (angles, deg) and translation; ``gains`` and ``other`` hold the rest.
    """

    A: np.ndarray
    resolution: tuple
    half_side: float
    poses: dict
    gains: dict
    printed: dict
    other: dict


def printed_rotation(a: float, b: float, c: float) -> np.ndarray:
    """The matrix printed as ``Rx(a) Ry(b) Rz(c)`` (degrees), computed as Rx Rz Ry."""
    return rot_x(math.radians(a)) @ rot_z(math.radians(c)) @ rot_y(math.radians(b))


def camera_pose_from_printed(R: np.ndarray, x_f) -> pin.SE3:
    """``T_world_camera`` of a camera that sees the patch frame at ``R O + x_f`` (2-2)."""
    return pin.SE3(np.asarray(R, float), np.asarray(x_f, float)).inverse()


def ch4_rotation(theta_deg: float) -> np.ndarray:
    """The printed ``Rx(180) Ry(0) Rz(theta)`` of Section 4.7."""
    return rot_x(math.pi) @ rot_z(math.radians(theta_deg))


_A_1545 = np.array([[1545.1, 0.0, 640.0], [0.0, 1545.1, 512.0], [0.0, 0.0, 1.0]])
_A_122 = np.array([[122.5, -3.77, 100.0], [0.0, 122.56, 100.0], [0.0, 0.0, 1.0]])

# Section 3.5, (3-47)-(3-52); A from Section 3.6.
SECTION_3_5 = Setup(
    A=_A_1545, resolution=(1280, 1024), half_side=0.15,
    poses={"F": ((120.0, -20.0, -80.0), (0.5, 0.5, 4.0)),
           "F*": ((160.0, 30.0, 30.0), (1.0, 1.0, 4.5)),
           "F_d": ((240.0, -90.0, -30.0), (0.5, 1.0, 5.0))},
    gains={"K_w": (3.0, 3.0, 3.0), "K_v": (15.0, 15.0, 15.0), "gamma": 0.0002,
           # Section 3.4 prints none: ours, with the printed K_w, K_v, gamma
           "Gamma": (3e-4, 3e-4, 3e-4)},
    printed={"p": [[907.91, 716.04], [791.93, 728.95], [762.84, 694.88], [871.02, 683.25]],
             "p_star": [[985.70, 792.70], [1043.4, 881.20], [980.90, 921.90], [922.00, 829.00]],
             "p_d": [[824.61, 853.91], [770.36, 878.49], [766.59, 790.50], [819.03, 762.69]]},
    # our choices: rough guesses of z1* (true 4.637 m) and s_1 (true (0.15, 0.15, 0))
    other={"z_star_hat0": 4.0, "s_hat0": (0.12, 0.12, 0.0), "frame_rate": 30.0})

# Section 4.7. The printed pixels reach v = 1197, beyond a 1280 x 1024 sensor: our
# choice of a 1280 x 1536 image. z_star_hat0 None: from p_r* and the known s_i.
SECTION_4_7 = Setup(
    A=_A_1545, resolution=(1280, 1536), half_side=0.15,
    poses={"F": (40.0, (-0.5, 0.5, 4.0)), "F*": (-20.0, (1.0, 1.5, 3.5)),
           "F_rd": (20.0, (0.5, 1.5, 6.0)), "F_r*": (80.0, (-1.0, 1.5, 4.0))},
    gains={"K_w": (1.0, 1.0, 1.0), "K_v": (5.0, 5.0, 5.0), "gamma": 20.0},
    printed={"p": [[411.9, 662.6], [453.4, 623.3], [487.5, 665.7], [405.1, 745.7]],
             "p_star": [[1104.1, 1112.0], [1166.3, 1134.6], [1143.7, 1196.8],
                        [1019.2, 1151.5]],
             "p_r_star": [[196.7, 1081.4], [206.7, 1024.3], [263.8, 1034.4],
                          [243.7, 1148.5]],
             "p_rd": [[755.5, 862.0], [791.8, 848.8], [805.1, 885.1], [732.5, 911.5]]},
    other={"s": np.array([[0.0, 0.15, 0.0], [0.15, 0.15, 0.0], [0.15, 0.0, 0.0],
                          [-0.15, 0.0, 0.0]]),
           "z_star_hat0": None, "frame_rate": 30.0})

# Chapter 5: our design (world = patch frame, normal +z). The features start 73-91 deg
# off the optical axis, where a 60 deg pinhole camera sees none.
CHAPTER_5 = Setup(
    A=np.array([[280.0, 0.0, 640.0], [0.0, 280.0, 512.0], [0.0, 0.0, 1.0]]),
    resolution=(1280, 1024), half_side=0.15,
    poses={"F*": ((0.05, -0.05, 1.2), (0.0, 0.0, 0.0), 0.0),  # eye, target, roll (deg)
           "F_d": ((-0.2, 0.15, 1.0), (0.05, 0.0, 0.0), 20.0),
           "F": ((0.3, -0.25, 0.9), (0.0, 0.0, 0.0), 0.0)},
    gains={"K_w": (4.0, 4.0, 4.0), "K_v": (4.0, 4.0, 4.0), "gamma": 0.02},
    printed={},
    other={"xi": 0.8, "rim_angle_deg": 105.0, "initial_pitch_deg": 82.0, "move_time": 7.0,
           "z_star_hat0": 0.8, "frame_rate": 30.0, "pinhole_fov_deg": 60.0})

# Section 6.7. The principal point (100, 100) suggests a 200 x 200 image.
SECTION_6_7 = Setup(
    A=_A_122, resolution=(200, 200), half_side=0.05,
    poses={"F": ((160.0, 30.0, -30.0), (0.5, 0.5, 2.5)),
           "F*": ((120.0, -20.0, 80.0), (1.0, 1.0, 3.5))},
    gains={"K_w": 5.0, "K_v": 5.0},
    printed={"p": [[126.50, 123.64], [124.24, 127.91], [120.92, 125.40], [123.25, 121.11]],
             "p_star": [[132.17, 133.17], [135.72, 133.61], [135.71, 136.91], [132.10, 136.44]],
             "p_v": [[124.02, 139.34], [129.02, 141.61], [131.02, 136.54], [126.03, 134.35]],
             "p_v_star": [[102.37, 102.45], [102.53, 97.55], [97.63, 97.55], [97.47, 102.45]]},
    other={"A_hat": np.array([[100.0, -4.0, 80.0], [0.0, 100.0, 110.0], [0.0, 0.0, 1.0]]),
           "m_v": np.array([[0.02, 0.02, 1.0], [0.02, -0.02, 1.0], [-0.02, 0.02, 1.0],
                            [-0.02, -0.02, 1.0]]), "feature": 0})

# Section 7.5: pixels but no poses. Translations of Section 6.7; rotations fitted to the
# printed pixels by fit_printed_poses().
SECTION_7_5 = Setup(
    A=_A_122, resolution=(200, 200), half_side=0.1,
    poses={"F": ((0.05475861, -0.02100460, 0.01007861), (0.5, 0.5, 2.5)),
           "F*": ((10.49248488, 5.00192234, 4.98454034), (1.0, 1.0, 3.5))},
    gains={"K_w": (4.0, 2.0, 85.0), "K_v": (5.0, 5.0, 5.0),
           # the printed Gamma follow 0.03 x 100^-d (Gamma1, Gamma2), 5 x 100^-d (Gamma3)
           "Gamma_scale": (0.03, 0.03, 5.0)},
    printed={"p": [[128.49, 129.41], [128.80, 119.61], [119.00, 119.61], [118.70, 129.41]],
             "p_star": [[136.86, 138.68], [138.07, 132.17], [130.97, 131.33], [129.84, 137.82]],
             "p_v": [[91.84, 123.68], [91.70, 121.16], [89.20, 121.41], [89.34, 123.94]],
             "p_v_star": [[101.19, 101.23], [101.26, 98.77], [98.81, 98.77], [98.74, 101.23]]},
    # not printed: bounds (7-2), (7-3) known to the designer (the true A inside them)
    other={"m_v": np.array([[0.01, 0.01, 1.0], [0.01, -0.01, 1.0], [-0.01, 0.01, 1.0],
                            [-0.01, -0.01, 1.0]]),
           "bounds": {"a11": (100.0, 150.0), "a22": (100.0, 150.0), "a12_max": 5.0,
                      "a13_max": 120.0, "a23_max": 120.0}, "feature": 0})


def twist_3_5(t: float) -> np.ndarray:
    """Section 3.5's desired body twist: ``v_cd = 0.1 sin t [1, 1, 0]``, ``w_cd = [0, 0, 1.5]``."""
    s = 0.1 * math.sin(t)
    return np.array([s, s, 0.0, 0.0, 0.0, 1.5])


def twist_4_7(t: float) -> np.ndarray:
    """Section 4.7's body twist of F_d: ``v = 0.1 sin t [1, 1, 1]``, ``w = [0.1 sin t,
    0.1 sin t, 0.5]``."""
    s = 0.1 * math.sin(t)
    return np.array([s, s, s, s, s, 0.5])


def twist_5(t: float, move_time: float = CHAPTER_5.other["move_time"]) -> np.ndarray:
    """Chapter 5's desired camera twist: a sway and a turn about the optical axis
    (0.4 rad/s), fading smoothly (cos^2) over the last 3 s before ``move_time``."""
    fade = 1.0 if t <= move_time - 3.0 else (
        0.0 if t >= move_time else math.cos(math.pi * (t - move_time + 3.0) / 6.0) ** 2)
    s, c = math.sin(0.5 * t), math.cos(0.5 * t)
    return fade * np.array([0.06 * s, 0.05 * c, 0.03 * s, 0.05 * math.sin(0.7 * t), -0.04 * s,
                            0.4])


def _printed_poses(S: Setup) -> dict[str, pin.SE3]:
    return {k: camera_pose_from_printed(printed_rotation(*a), x) for k, (a, x) in
            S.poses.items()}


def rig_3_5(regulation: bool) -> tuple:
    """Section 3.5: the camera tracks (or regulates to) the desired images of the plane."""
    S = SECTION_3_5
    T = _printed_poses(S)
    motion = Motion(twist=twist_3_5, span=0.0 if regulation else float("inf"))
    rig = Rig(reference=T["F*"], desired_start=T["F_d"], start=T["F"], motion=motion,
              view=View(PinholeCamera(S.A, S.resolution), CameraMount(on_body=pin.SE3.Identity())),
              world_points=square_patch(S.half_side).points, frame_rate=S.other["frame_rate"],
              regulation=regulation, converge_px=1e-3 if regulation else 0.2)
    return rig, {"printed_order": PRINTED_ORDER, "target_pose": pin.SE3.Identity(),
                 "summary": {"printed_pixels": S.printed}}


def rig_3_4() -> tuple:
    """Section 3.4 without a robot: the poses of 3.5 as patch poses in a fixed camera."""
    S = SECTION_3_5
    T = {k: pin.SE3(printed_rotation(*a), np.array(x)) for k, (a, x) in S.poses.items()}
    rig = Rig(reference=T["F*"], desired_start=T["F_d"], start=T["F"],
              motion=Motion(twist=twist_3_5), body_points=square_patch(S.half_side).points,
              view=View(PinholeCamera(S.A, S.resolution), CameraMount.fixed(pin.SE3.Identity())),
              frame_rate=S.other["frame_rate"], converge_px=0.2)
    return rig, {"printed_order": PRINTED_ORDER, "target_pose": T["F"],
                 "summary": {"printed_pixels": S.printed}}


def rig_4_7() -> tuple:
    """Section 4.7: a moving camera I, the reference patch pi*, the world is I_R."""
    S = SECTION_4_7
    P = {k: pin.SE3(ch4_rotation(a), np.array(x)) for k, (a, x) in S.poses.items()}
    T_star = P["F_r*"]  # pi* in I_R
    T_I0 = T_star * P["F*"].inverse()  # camera I at t = 0
    R0, x0 = T_I0.rotation.copy(), T_I0.translation.copy()

    def camera_path(t: float) -> pin.SE3:  # [0.1 sin 3t, 0.1 sin 2t, 0.1 sin t] in I
        c = np.array(((1.0 - math.cos(3 * t)) / 30.0, (1.0 - math.cos(2 * t)) / 20.0,
                      (1.0 - math.cos(t)) / 10.0))
        return pin.SE3(R0, x0 + R0 @ c)

    s = S.other["s"]
    cam = PinholeCamera(S.A, S.resolution)
    rig = Rig(reference=T_star, desired_start=P["F_rd"], start=T_I0 * P["F"],
              motion=Motion(twist=twist_4_7), view=View(cam, CameraMount(path=camera_path)),
              world_points=s @ T_star.rotation.T + T_star.translation, body_points=s,
              teaching_view=View(cam, CameraMount.fixed(pin.SE3.Identity())),
              frame_rate=S.other["frame_rate"], converge_px=0.2)
    return rig, {"target_pose": T_I0 * P["F"], "static_pose": T_star,
                 "pixel_groups": {"pi": (0, 4), "pi_star": (4, 8)},
                 "initial_pixels": daisy_initial_pixels,
                 "summary": {"printed_pixels": S.printed}}


def rig_5() -> tuple:
    """Chapter 5 (our design): the catadioptric camera turns from 73-91 deg off axis."""
    S = CHAPTER_5
    o = S.other
    T = {k: look_at(e, t, up=(0.0, -1.0, 0.0), roll=math.radians(r))
         for k, (e, t, r) in S.poses.items()}
    T0 = T["F"] * pin.SE3(rot_x(math.radians(o["initial_pitch_deg"])), np.zeros(3))
    cam = CatadioptricCamera(S.A, o["xi"], S.resolution, rim_angle=math.radians(o["rim_angle_deg"]))
    rig = Rig(reference=T["F*"], desired_start=T["F_d"], start=T0,
              motion=Motion(twist=twist_5), world_points=square_patch(S.half_side).points,
              view=View(cam, CameraMount(on_body=pin.SE3.Identity())),
              frame_rate=o["frame_rate"], converge_px=0.2)
    w, h = S.resolution
    f = 0.5 * w / math.tan(math.radians(0.5 * o["pinhole_fov_deg"]))
    pinhole = PinholeCamera([[f, 0.0, 0.5 * w], [0.0, f, 0.5 * h], [0.0, 0.0, 1.0]], S.resolution)
    m0 = (rig.world_points - T0.translation) @ T0.rotation
    seen = int(np.count_nonzero(pinhole.in_image(pinhole.project(m0[m0[:, 2] > 1e-6],
                                                                 check_bounds=False))))
    return rig, {"target_pose": pin.SE3.Identity(),
                 "summary": {"move_time_s": o["move_time"], "pinhole_60deg_features_seen": seen}}


def _regulation_rig(S: Setup) -> tuple:
    T = _printed_poses(S)
    info = {"printed_order": PRINTED_ORDER, "target_pose": pin.SE3.Identity(),
            "summary": {"printed_pixels": S.printed}}
    D = S.other["m_v"] @ T["F*"].rotation.T  # directions of F* in the world
    rig = Rig(reference=T["F*"], desired_start=T["F*"], start=T["F"], motion=Motion(span=0.0),
              view=View(PinholeCamera(S.A, S.resolution), CameraMount(on_body=pin.SE3.Identity())),
              world_points=square_patch(S.half_side).points, directions=D, regulation=True)
    return rig, info


def rig_6_7() -> tuple:
    """Section 6.7: regulation with a best-guess A_hat and four vanishing points."""
    rig, info = _regulation_rig(SECTION_6_7)
    return replace(rig, converge_px=1e-3), info


def rig_7_5() -> tuple:
    """Section 7.5: regulation with an uncalibrated camera and four vanishing points."""
    rig, info = _regulation_rig(SECTION_7_5)
    return replace(rig, converge_px=1e-2), info


def _pixels_7_5(R1: np.ndarray, R2: np.ndarray) -> dict:
    S = SECTION_7_5
    A, O = S.A, square_patch(S.half_side).points
    (_, x1), (_, x2) = S.poses["F"], S.poses["F*"]

    def proj(P):
        q = P @ A.T
        return q[:, :2] / q[:, 2:]

    o, m_v = PRINTED_ORDER, S.other["m_v"]
    return {"p": proj(O @ R1.T + np.asarray(x1))[o], "p_star": proj(O @ R2.T + np.asarray(x2))[o],
            "p_v": proj(m_v @ (R1 @ R2.T).T)[o], "p_v_star": proj(m_v)[o]}


def fit_printed_poses() -> dict:
    """Fit Section 7.5's ``R1``, ``R2`` (deg, Rx Rz Ry) to the printed pixels.

    The six angles minimize the squared residuals of ``p_i(0)``, ``p_i*`` and
    ``p_vi(0)`` together, translations fixed to Section 6.7's.

    Returns
    -------
    dict
        ``R1``, ``R2``, ``residual_px`` (largest per list), and ``features_only``: the
        same for a fit to the feature pixels alone.
    """
    from scipy.optimize import least_squares

    printed = {k: np.array(v) for k, v in SECTION_7_5.printed.items()}

    def px(x):
        return _pixels_7_5(printed_rotation(*x[:3]), printed_rotation(*x[3:]))

    def residuals(x, keys):
        p = px(x)
        return np.concatenate([(p[k] - printed[k]).ravel() for k in keys])

    def worst(x):
        return {k: float(np.abs(v - printed[k]).max()) for k, v in px(x).items()}

    x0 = np.array([0.0, 0.0, 0.0, 10.0, 5.0, 5.0])
    feat = least_squares(residuals, x0, args=(("p", "p_star"),), xtol=1e-14, ftol=1e-14)
    joint = least_squares(residuals, feat.x, args=(("p", "p_star", "p_v"),), xtol=1e-14,
                          ftol=1e-14)
    return {"R1": joint.x[:3].tolist(), "R2": joint.x[3:].tolist(),
            "residual_px": worst(joint.x),
            "features_only": {"R1": feat.x[:3].tolist(), "R2": feat.x[3:].tolist(),
                              "residual_px": worst(feat.x)}}
