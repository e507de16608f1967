"""The registry of scenarios: each one a rig and a law (:mod:`armservo.scenarios.model`),
registered under the name, kind and default duration of :data:`armservo.scenarios.catalog.
CATALOG`.

Free-flying presets reproduce the dissertation's simulations from the printed numbers
(:mod:`~armservo.scenarios.presets`); arm scenarios put the same laws on a robot, in
task space (:mod:`~armservo.scenarios.arms`). Heavy to import (the models, the kernels,
the test bed): :mod:`armservo.scenarios` imports it on first use of ``REGISTRY``.
"""

from __future__ import annotations

import math

import numpy as np

from armservo import servo_laws as _servo_laws
from armservo.control.base import TrackingGains
from armservo.control.calibration_error import CalibrationErrorGains
from armservo.control.uncalibrated_gains import CalibrationBounds
from armservo.scenarios import laws
from armservo.scenarios import presets as P
from armservo.scenarios.arms import (
    EYE_TO_HAND,
    IN_HAND,
    camera_in_hand_rig,
    catadioptric_from_config,
    daisy_chain_rig,
    eye_to_hand_rig,
    obstacle_rig,
    occluded_rig,
    turned_start_rig,
)
from armservo.scenarios.model import BuiltScenario, ScenarioOptions
from armservo.scenarios.scenario import Scenario

__all__ = ["REGISTRY", "Scenario", "ScenarioOptions", "BuiltScenario", "wrong_intrinsics",
           "with_law", "CH6_GAINS", "ARM_CH6_GAINS"]

REGISTRY: dict[str, Scenario] = {}


def _register(name: str, kind: str, duration: float, rig, law, description: str,
              baselines: bool = False) -> None:
    REGISTRY[name] = Scenario(name, " ".join(description.split()), kind, duration, rig, law,
                              baselines)


def wrong_intrinsics(A: np.ndarray, focal_factors=(1.15, 0.87), principal_shift=(18.0, -14.0),
                     skew: float = 2.0) -> np.ndarray:
    """A deliberately wrong ``A_hat``: scaled focal lengths, shifted principal point, skew."""
    A_hat = np.array(A, dtype=float)
    A_hat[0, 0] *= focal_factors[0]
    A_hat[1, 1] *= focal_factors[1]
    A_hat[0, 1] += skew
    A_hat[0, 2] += principal_shift[0]
    A_hat[1, 2] += principal_shift[1]
    return A_hat


# --- Chapter 3 -----------------------------------------------------------------------------
g35 = P.SECTION_3_5.gains
_ch3 = laws.camera_in_hand(TrackingGains(g35["K_w"], g35["K_v"], g35["gamma"]),
                           P.SECTION_3_5.other["z_star_hat0"])
_register("ch3-tracking", "free-flying", 10.0, lambda o: P.rig_3_5(False), _ch3, """
    Section 3.5: camera-in-hand quaternion tracking of a desired image sequence that turns
    the plane more than 360 deg (free-flying camera, printed poses and gains).""", baselines=True)
_register("ch3-regulation", "free-flying", 10.0, lambda o: P.rig_3_5(True), _ch3, """
    Section 3.5 poses with a constant desired image (p_d(0)): regulation as the special
    case of tracking (free-flying camera).""", baselines=True)
_register("ch3-eye-to-hand", "free-flying", 10.0, lambda o: P.rig_3_4(),
          laws.camera_to_hand(TrackingGains(g35["K_w"], g35["K_v"], g35["gamma"]),
                              g35["Gamma"], P.SECTION_3_5.other["z_star_hat0"],
                              np.array(P.SECTION_3_5.other["s_hat0"])), """
    Section 3.4 camera-to-hand tracking: a fixed camera watches the patch on a free-flying
    object, which tracks a desired image sequence (adaptive z* and s_i estimates).""")

# 70 deg about (0, cos 30, sin 30) in the goal camera, through the target (0.45 m)
_OFFAXIS, _OFFAXIS_ANGLE, _OFFAXIS_PIVOT = (0.0, 0.866, 0.5), math.radians(70.0), 0.45
_arm3 = laws.camera_in_hand(TrackingGains(2.0, 4.0, 2e-3), 0.7 * IN_HAND.distance)
_register("arm-tracking", "arm", 10.0, lambda o: camera_in_hand_rig(o), _arm3, """
    Chapter 3 camera-in-hand tracking on a robot arm: a desired image sequence recorded
    along a taught task-space motion is tracked from another start through the QP
    resolver.""", baselines=True)
_register("arm-obstacle", "arm", 10.0, lambda o: obstacle_rig(o), _arm3, """
    Chapter 3 camera-in-hand tracking of a reach that sweeps the elbow, with a pole
    standing where the elbow would end up: the resolver keeps the robot d_min (2 cm) from
    it (--no-collision: it does not), through the null space on a redundant arm.""", baselines=True)
_register("arm-regulation", "arm", 10.0, lambda o: camera_in_hand_rig(o, regulation=True),
          _arm3, """
    Chapter 3 regulation on a robot arm: one recorded desired image, reached from another
    start through the QP resolver.""", baselines=True)
_register("arm-eye-to-hand", "arm", 10.0, lambda o: eye_to_hand_rig(o),
          laws.camera_to_hand(TrackingGains(2.0, 4.0, 2e-3), 4e-4, 0.7 * EYE_TO_HAND.distance,
                              lambda s: 0.5 * s), """
    Section 3.4 on a robot arm: the patch rides on the end effector, a fixed camera films
    it, and the QP resolves the patch frame's body twist.""")

_register("arm-occluded", "arm", 10.0, lambda o: occluded_rig(o),
          laws.camera_to_hand(TrackingGains(2.0, 4.0, 2e-3), 4e-4, 0.7 * EYE_TO_HAND.distance,
                              lambda s: 0.5 * s), """
    arm-eye-to-hand with the fixed camera turned off the patch's normal, rendered in 3-D
    (--camera-model mujoco, detected features at 30 fps): on the UR5 the forearm crosses
    the line of sight mid-run, the detector loses the patch, and the run stops with
    FeatureLostError naming what hid it.""")

# --- the classical failure cases (Chaumette 1998), for comparisons ----------------------
# gamma 2e-4: from a 70 deg start, the arm scenarios' 2e-3 swings z_hat below 0 for 0.3 s
_turn = laws.camera_in_hand(TrackingGains(2.0, 4.0, 2e-4), 0.7 * IN_HAND.distance)
_register("rotation-180", "arm", 10.0,
          lambda o: turned_start_rig(o, (0.0, 0.0, 1.0), math.pi), _turn, """
    Regulation from the goal turned by 180 deg about the optical axis (Chaumette 1998):
    IBVS on points retreats the camera along its axis (the points converge to the image
    centre), while Hu's quaternion law and PBVS turn in place; --controller picks the
    law.""", baselines=True)
_register("large-rotation-offaxis", "arm", 10.0,
          lambda o: turned_start_rig(o, _OFFAXIS, _OFFAXIS_ANGLE, _OFFAXIS_PIVOT), _turn, """
    Regulation from the goal turned by a large angle about an axis off the optical axis:
    PBVS moves the camera on a straight line and lets the features drift to the image
    border, while IBVS moves them on straight lines in the image.""", baselines=True)

# --- Chapter 4 -------------------------------------------------------------------------------
g47 = P.SECTION_4_7.gains
_register("ch4-daisy-chain", "free-flying", 25.0, lambda o: P.rig_4_7(),
          laws.daisy_chain(TrackingGains(g47["K_w"], g47["K_v"], g47["gamma"]), None), """
    Section 4.7: daisy-chaining tracking. A moving camera (unknown scripted path) films
    the controlled patch and a fixed reference patch; the desired trajectory is a video
    recorded beforehand by a fixed reference camera (free-flying patch, printed poses and
    gains).""")
_register("arm-daisy-chain", "arm", 8.0,
          lambda o: daisy_chain_rig(o, P.SECTION_4_7.other["s"]),
          laws.daisy_chain(TrackingGains(*_servo_laws.ARM_CH4_GAINS), 1.0), """
    Chapter 4 on a robot arm: the arm carries the controlled patch, a drone camera on a
    scripted path films it and a patch on the table; a fixed camera recorded the desired
    video beforehand; the QP resolves the patch frame's body twist.""")

# --- Chapter 5 ------------------------------------------------------------------------------
g5 = P.CHAPTER_5.gains
_register("ch5-catadioptric", "free-flying", 10.0, lambda o: P.rig_5(),
          laws.catadioptric(TrackingGains(g5["K_w"], g5["K_v"], g5["gamma"]),
                            P.CHAPTER_5.other["z_star_hat0"]), """
    Chapter 5: adaptive tracking with a central catadioptric camera (xi = 0.8). The
    features start 70+ deg off the optical axis, where a 60 deg pinhole camera sees none;
    the camera turns onto a desired image sequence and tracks it (free-flying).""")
_register("arm-catadioptric", "arm", 10.0,
          lambda o: camera_in_hand_rig(o, camera_fn=catadioptric_from_config),
          laws.catadioptric(TrackingGains(2.0, 4.0, 2e-3), 0.7 * IN_HAND.distance), """
    Chapter 5 on a robot arm: the catadioptric tracker with the camera on the wrist
    tracks a desired image sequence recorded along a taught motion (QP resolver).""")

def with_law(name: str, law) -> Scenario:
    """The scenario ``name`` with another law (e.g. other gains or intrinsics)."""
    from dataclasses import replace

    return replace(REGISTRY[name], law=law)


# --- Chapter 6 ------------------------------------------------------------------------------
S6 = P.SECTION_6_7
CH6_GAINS = CalibrationErrorGains(S6.gains["K_w"], S6.gains["K_v"])
ARM_CH6_GAINS = CalibrationErrorGains(**_servo_laws.ARM_CH6_GAINS)
_register("ch6-calibration-error", "free-flying", 10.0, lambda o: P.rig_6_7(),
          laws.calibration_error(CH6_GAINS, S6.other["A_hat"]), """
    Section 6.7: regulation with a best-guess A_hat (true A in the camera), the rotation
    from four vanishing points and the quaternion estimate (6-22), (6-23); either sign of
    the estimate (--quaternion-sign) converges (free-flying camera).""")
_DIRECTIONS = np.array([[1.0, 1.0, 1.0], [1.0, -1.0, 1.0], [-1.0, 1.0, 1.0], [-1.0, -1.0, 1.0]])
_register("arm-calibration-error", "arm", 8.0,
          lambda o: camera_in_hand_rig(o, directions_home=_DIRECTIONS * [0.5, 0.5, 1.0],
                                       regulation=True),
          laws.calibration_error(ARM_CH6_GAINS, wrong_intrinsics), """
    Chapter 6 regulation on a robot arm: the wrist camera projects with the true A, the
    controller knows a wrong A_hat (focal lengths +15 %/-13 %, principal point shifted,
    skew) and uses four vanishing points. Use quaternion sign +1: with -1 the camera
    turns the long way round and the target leaves the image.""")

# --- Chapter 7 ------------------------------------------------------------------------------
S7 = P.SECTION_7_5
_register("ch7-uncalibrated", "free-flying", 15.0, lambda o: P.rig_7_5(),
          laws.uncalibrated(S7.gains["K_w"], S7.gains["K_v"], S7.gains["Gamma_scale"], 100.0,
                            CalibrationBounds(**S7.other["bounds"]), check_gains=False), """
    Section 7.5: regulation with an uncalibrated camera (the controller knows no A):
    rotation from four vanishing points, robust rotation law (7-25), adaptive translation
    law (7-35), (7-36), printed gains, phi_hat(0) = phi/2 (free-flying).""")
_register("arm-uncalibrated", "arm", 12.0,
          lambda o: camera_in_hand_rig(o, directions_home=_DIRECTIONS * [0.4, 0.4, 1.0],
                                       regulation=True),
          # (7-26) with the bounds needs k_w3 > ~1100-1400 on the shipped arms
          laws.uncalibrated(*(_servo_laws.ARM_CH7_GAINS[k] for k in
                              ("K_w", "K_v", "Gamma_scale", "Gamma_base", "focal_margin")),
                            check_gains=True), """
    Chapter 7 regulation on a robot arm: the wrist camera projects with the robot
    config's A, the controller is given none (only bounds on its elements) and uses four
    vanishing points; gains satisfy (7-26).""")

# --- Section 3.6: the experiment on a model of the test bed (scenarios/experiment.py) -------
from armservo.scenarios import experiment as _x  # noqa: E402  (needs laws, model above)

_register("ch3-experiment", "free-flying", _x.DURATION_TRACKING, lambda o: _x.rig_3_6(False),
          _x.LAW_TRACKING, """
    Section 3.6.2: camera-in-hand tracking on a model of the virtual-reality test bed. A
    camera films the screen that shows the virtual camera's view (G_cs of 3.6.1), KLT
    tracks the features at 20 frames/s with 50 ms latency and noisy 8-bit frames; the
    desired trajectory is a recorded FFV1 video tracked the same way (printed A, G_cs and
    gains; free-flying virtual camera).""")
_register("ch3-experiment-regulation", "free-flying", _x.DURATION_REGULATION,
          lambda o: _x.rig_3_6(True), _x.LAW_REGULATION, """
    Section 3.6.3: regulation on the same test bed to one desired set image, which is also
    the reference (printed regulation gains).""")
