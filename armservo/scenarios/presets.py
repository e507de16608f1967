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
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pinocchio as pin

from armservo.geometry.camera import PinholeCamera
from armservo.geometry.catadioptric import CatadioptricCamera
from armservo.geometry.rotations import rot_x, rot_y, rot_z
from armservo.scenarios.arms import daisy_initial_pixels
from armservo.scenarios.model import Rig, View
from armservo.sim.motion import Motion
from armservo.sim.plants import CameraMount
from armservo.sim.scene import look_at, square_patch

__all__ = ["PRINTED_ORDER", "Setup", "SECTION_3_5", "SECTION_4_7", "CHAPTER_5", "SECTION_6_7",
           "SECTION_7_5", "printed_rotation", "camera_pose_from_printed", "rig_3_5",
           "rig_3_4", "rig_4_7", "rig_5", "rig_6_7", "rig_7_5",
           "twist_3_5", "twist_4_7", "twist_5"]

PRINTED_ORDER = [0, 1, 3, 2]  # printed lists follow O1, O2, O4, O3


@dataclass(frozen=True)
class Setup:
    """One printed simulation: intrinsics, poses, gains and the printed pixels.

    Read from ``printed.toml``. ``poses`` maps ``"F"``, ``"F*"``, ``"F_d"`` (and more in
    Chapter 4) to the printed rotation (angles, deg) and translation; ``gains`` and
    ``other`` hold the rest.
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


def _load(section: str) -> Setup:
    with (Path(__file__).with_name("printed.toml")).open("rb") as fh:
        d = tomllib.load(fh)[section]

    def arr(x):
        return np.array(x, dtype=float) if isinstance(x, list) and isinstance(x[0], list) else x

    other = {k: arr(v) for k, v in d.get("other", {}).items()}
    return Setup(np.array(d["A"], float), tuple(d["resolution"]), float(d["half_side"]),
                 d["poses"], d["gains"], d.get("printed", {}), other)


SECTION_3_5 = _load("section_3_5")
SECTION_4_7 = _load("section_4_7")
CHAPTER_5 = _load("chapter_5")
SECTION_6_7 = _load("section_6_7")
SECTION_7_5 = _load("section_7_5")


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
    return {k: camera_pose_from_printed(printed_rotation(*v["angles"]), v["x"]) for k, v in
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
    T = {k: pin.SE3(printed_rotation(*v["angles"]), np.array(v["x"])) for k, v in S.poses.items()}
    rig = Rig(reference=T["F*"], desired_start=T["F_d"], start=T["F"],
              motion=Motion(twist=twist_3_5), body_points=square_patch(S.half_side).points,
              view=View(PinholeCamera(S.A, S.resolution), CameraMount.fixed(pin.SE3.Identity())),
              frame_rate=S.other["frame_rate"], converge_px=0.2)
    return rig, {"printed_order": PRINTED_ORDER, "target_pose": T["F"],
                 "summary": {"printed_pixels": S.printed}}


def rig_4_7() -> tuple:
    """Section 4.7: a moving camera I, the reference patch pi*, the world is I_R."""
    S = SECTION_4_7
    P = {k: pin.SE3(ch4_rotation(v["theta"]), np.array(v["x"])) for k, v in S.poses.items()}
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
    T = {k: look_at(v["eye"], v["target"], up=(0.0, -1.0, 0.0), roll=math.radians(v["roll"]))
         for k, v in S.poses.items()}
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
