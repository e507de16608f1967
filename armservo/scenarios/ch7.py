"""Chapter 7 presets: combined robust and adaptive regulation, uncalibrated camera.

``ch7-uncalibrated`` reproduces Section 7.5 with a free-flying camera: the printed
``A`` (used by the simulated camera only), the square of (7-40), four vanishing points,
the printed gains and ``phi_hat(0) = phi / 2``.

Section 7.5 prints pixels but no poses. The translations are taken from Section 6.7
([0.5, 0.5, 2.5] and [1.0, 1.0, 3.5]); the rotations ``R1`` (F) and ``R2`` (F*),
written ``Rx(a) Ry(b) Rz(c)`` and computed as ``Rx @ Rz @ Ry`` (reading guide), are
fitted by least squares to all the printed pixels: ``p_i(0)``, ``p_i*`` and
``p_vi(0)`` (``p_vi*`` does not depend on the poses). Printed lists follow O1, O2, O4,
O3, vanishing points included. See :func:`fit_printed_poses`.

``arm-uncalibrated`` runs the same controller on a robot arm: the wrist camera
projects with the robot config's ``A``; the controller is given no ``A``, only
bounds on its elements (7-2), (7-3).

``phi`` (the true parameters of :mod:`armservo.control.uncalibrated`) is computed
from the true ``A`` and depth ``z_1*``: ground truth, used only for the initialization
``phi_hat(0) = phi / 2`` that Section 7.5 prescribes, and for the Lyapunov check.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from armservo.control.uncalibrated import (
    N_PARAMETERS,
    CalibrationBounds,
    TranslationGains,
    UncalibratedServo,
    check_rotation_gains,
    gamma_from_pixel_degrees,
    true_parameters,
)
from armservo.errors import GainConditionError
from armservo.geometry.camera import PinholeCamera
from armservo.geometry.rotations import quaternion_from_rotation
from armservo.geometry.uncalibrated import project_directions
from armservo.scenarios.arm import ARM, build_arm_camera_in_hand
from armservo.scenarios.base import BuiltScenario, Scenario, ScenarioOptions, register
from armservo.scenarios.common import camera_pose_from_printed
from armservo.scenarios.dissertation import PRINTED_ORDER, printed_rotation
from armservo.sim.loop import FreeFlyingCamera
from armservo.sim.scene import square_patch

__all__ = ["CH7", "ARM_CH7", "fit_printed_poses", "ch7_lyapunov", "build_ch7",
           "build_arm_ch7", "arm_bounds", "arm_directions"]

# Section 7.5
CH7 = {
    "A": np.array([[122.5, -3.77, 100.0], [0.0, 122.56, 100.0], [0.0, 0.0, 1.0]]),
    # Not printed: the principal point (100, 100) suggests a 200 x 200 image.
    "resolution": (200, 200),
    "half_side": 0.1,  # (7-40)
    "m_v": np.array([[0.01, 0.01, 1.0], [0.01, -0.01, 1.0], [-0.01, 0.01, 1.0],
                     [-0.01, -0.01, 1.0]]),  # vanishing directions in F*
    "x_f1": (0.5, 0.5, 2.5), "x_f2": (1.0, 1.0, 3.5),  # Section 6.7's translations
    # Fitted by fit_printed_poses() (degrees, Rx Ry Rz computed as Rx @ Rz @ Ry).
    "R1": (0.05475861, -0.02100460, 0.01007861),  # F (initial camera): about identity
    "R2": (10.49248488, 5.00192234, 4.98454034),  # F* (desired)
    "K_w": (4.0, 2.0, 85.0), "K_v": (5.0, 5.0, 5.0),
    # Gamma: the printed values follow 0.03 x 100^-d (Gamma1, Gamma2) and 5 x 100^-d
    # (Gamma3), d = pixel degree of the regressor entry; applied to our regressors.
    "Gamma_scale": (0.03, 0.03, 5.0),
    # Not printed: bounds (7-2), (7-3) known to the designer (true A inside them).
    "bounds": {"a11": (100.0, 150.0), "a22": (100.0, 150.0), "a12_max": 5.0,
               "a13_max": 120.0, "a23_max": 120.0},
    "feature": 0,  # e of (7-22) on p_1
    "default_duration": 15.0,
    "printed": {
        "p": [[128.49, 129.41], [128.80, 119.61], [119.00, 119.61], [118.70, 129.41]],
        "p_star": [[136.86, 138.68], [138.07, 132.17], [130.97, 131.33], [129.84, 137.82]],
        "p_v": [[91.84, 123.68], [91.70, 121.16], [89.20, 121.41], [89.34, 123.94]],
        "p_v_star": [[101.19, 101.23], [101.26, 98.77], [98.81, 98.77], [98.74, 101.23]],
    },
}

# Arm: our choices (the dissertation has no arm experiment for Chapter 7).
ARM_CH7 = {
    # vanishing directions as seen from the home camera (lines receding about 10 deg
    # around the optical axis), given to the arm builder in the target frame
    "directions_home": np.array([[0.12, 0.12, 1.0], [0.12, -0.12, 1.0], [-0.12, 0.12, 1.0],
                                 [-0.12, -0.12, 1.0]]),
    # bounds (7-2), (7-3) a designer would know: focal lengths within +-25 % of the
    # nominal ones, principal point inside the image, skew below 1 % of the focal length
    "focal_margin": 0.25,
    # (7-26) with these bounds needs k_w3 > 1060 (ur5) and > 1381 (panda)
    "K_w": (2.2, 1.5, 1600.0),
    # pixel errors drive metres per second here: K_v1, K_v2 are per pixel; the rates
    # K_v1 a11 / z* are ~2 /s at the 0.45 m target distance
    "K_v": (0.001, 0.001, 0.5),
    # Gamma_k = c_k base^-d with base = 1e5 ~ (316 px)^2: Gamma_j y_j^2 alike for every
    # degree d (the printed 100^-d rule adapts much too fast at 300 px and a11/z* ~ 1800)
    "Gamma_scale": (1e-3, 1e-3, 1e-3),
    "Gamma_base": 1e5,
    "default_duration": 10.0,
}


def _printed_pixels(R1: np.ndarray, R2: np.ndarray) -> dict:
    c = CH7
    A = c["A"]
    O = square_patch(c["half_side"]).points

    def proj(P):
        q = P @ A.T
        return q[:, :2] / q[:, 2:]

    o = PRINTED_ORDER
    return {"p": proj(O @ R1.T + np.asarray(c["x_f1"]))[o],
            "p_star": proj(O @ R2.T + np.asarray(c["x_f2"]))[o],
            "p_v": project_directions(A, R1 @ R2.T, c["m_v"])[o],  # p_v(0) = A R m_v
            "p_v_star": project_directions(A, np.eye(3), c["m_v"])[o]}  # p_v* = A m_v


def fit_printed_poses() -> dict:
    """Fit ``R1``, ``R2`` to the printed pixels of Section 7.5 by least squares.

    The six angles (``Rx Ry Rz`` of each, computed as ``Rx @ Rz @ Ry``) minimize the
    squared pixel residuals of ``p_i(0)``, ``p_i*`` and ``p_vi(0)`` together, with the
    translations fixed to Section 6.7's. Uses scipy.

    Returns
    -------
    dict
        ``R1``, ``R2`` (degrees) and ``residual_px``: the largest residual per list,
        for the joint fit, and ``features_only``: the same for a fit to the feature
        pixels alone (which leaves the vanishing points off by a fraction of a pixel,
        since the small patch constrains the rotation weakly).
    """
    from scipy.optimize import least_squares

    c = CH7
    printed = {k: np.array(v) for k, v in c["printed"].items()}

    def residuals(x, keys):
        px = _printed_pixels(printed_rotation(*x[:3]), printed_rotation(*x[3:]))
        return np.concatenate([(px[k] - printed[k]).ravel() for k in keys])

    def worst(x):
        px = _printed_pixels(printed_rotation(*x[:3]), printed_rotation(*x[3:]))
        return {k: float(np.abs(px[k] - printed[k]).max()) for k in px}

    x0 = np.array([0.0, 0.0, 0.0, 10.0, 5.0, 5.0])
    feat = least_squares(residuals, x0, args=(("p", "p_star"),), xtol=1e-14, ftol=1e-14)
    joint = least_squares(residuals, feat.x, args=(("p", "p_star", "p_v"),), xtol=1e-14,
                          ftol=1e-14)
    return {"R1": joint.x[:3].tolist(), "R2": joint.x[3:].tolist(),
            "residual_px": worst(joint.x),
            "features_only": {"R1": feat.x[:3].tolist(), "R2": feat.x[3:].tolist(),
                              "residual_px": worst(feat.x)}}


def ch7_lyapunov(points_world: np.ndarray, T_wc_star: pin.SE3, A: np.ndarray,
                 controller: UncalibratedServo, feature: int = 0):
    """Ground truth of the Chapter 7 loop: ``V = V1 + V2``, (7-28) and (7-38).

    ``q`` is the true quaternion of ``R`` (F* relative to F, ``q0 >= 0``); ``e`` is
    computed from the true pose; ``phi~ = phi - phi_hat`` with the true ``phi`` of
    ``A`` and ``z_i*``, and the estimates the controller used at this tick. For checks
    only.

    Returns ``truth(t, plant) -> dict`` with ``V``, ``V1``, ``V2``, ``q_true`` (4,).
    """
    Pi = points_world[feature]
    x_star = T_wc_star.actInv(Pi)
    z_star = float(x_star[2])
    a11, a22 = float(A[0, 0]), float(A[1, 1])
    phi = np.concatenate(true_parameters(A, z_star))
    gam_inv = 1.0 / np.concatenate(controller.gains.Gamma)
    u_star, v_star = (A @ (x_star / z_star))[:2]

    def truth(t: float, plant) -> dict:
        T_wc = plant.camera_pose()
        R = (T_wc.inverse() * T_wc_star).rotation  # F* relative to F
        q = quaternion_from_rotation(R)
        qv = q[1:]
        V1 = float(qv @ qv + (1.0 - q[0]) ** 2)  # (7-28)
        x = T_wc.actInv(Pi)
        p = A @ (x / x[2])
        e = np.array([p[0] - u_star, p[1] - v_star, -math.log(z_star / x[2])])  # (7-21)
        pt = phi - controller.phi_hat_tick
        V2 = float(0.5 * z_star * (e[0] ** 2 / a11 + e[1] ** 2 / a22 + e[2] ** 2)
                   + 0.5 * pt @ (gam_inv * pt))  # (7-38)
        return {"V": V1 + V2, "V1": V1, "V2": V2, "q_true": q}

    return truth, {"V": (), "V1": (), "V2": (), "q_true": (4,)}


def _split(phi: np.ndarray) -> list[np.ndarray]:
    n1, n2, _ = N_PARAMETERS
    return [phi[:n1], phi[n1:n1 + n2], phi[n1 + n2:]]


def build_ch7(options: ScenarioOptions, K_w=None, check_gains: bool = False) -> BuiltScenario:
    """The Section 7.5 preset (free-flying camera).

    The printed ``K_w = diag(4, 2, 85)`` does not satisfy the sufficient conditions
    (7-26), not even with the true ``A`` (they need ``k_w3 > 429`` there, and
    ``k_w3 > 779`` with the preset's bounds): the preset runs it anyway and records the
    failed check in the summary (``gain_conditions_7_26``). ``check_gains=True`` makes
    the controller raise :class:`GainConditionError` instead.

    Parameters
    ----------
    options : ScenarioOptions
        ``duration`` (default 15 s) and ``dt`` are used.
    K_w : array_like, optional
        Rotation gains; the printed ones by default.
    check_gains : bool
        Enforce (7-26).
    """
    c = CH7
    duration = options.duration if options.duration is not None else c["default_duration"]
    A = c["A"]
    camera = PinholeCamera(A, c["resolution"])
    O = square_patch(c["half_side"]).points
    R1, R2 = printed_rotation(*c["R1"]), printed_rotation(*c["R2"])
    T0 = camera_pose_from_printed(R1, c["x_f1"])
    Ts = camera_pose_from_printed(R2, c["x_f2"])
    D = c["m_v"] @ Ts.rotation.T  # directions of F* in the world (patch frame I)
    p0 = camera.project(O @ R1.T + np.asarray(c["x_f1"]))
    p_star = camera.project(O @ R2.T + np.asarray(c["x_f2"]))
    p_v0 = project_directions(A, R1 @ R2.T, c["m_v"])
    p_v_star = project_directions(A, np.eye(3), c["m_v"])
    i = c["feature"]
    z_star = float(Ts.actInv(O[i])[2])
    phi = true_parameters(A, z_star)  # ground truth: initialization only (Section 7.5)
    bounds = CalibrationBounds(**c["bounds"])
    K_w = np.array(c["K_w"] if K_w is None else K_w, dtype=float)
    gains = TranslationGains(np.array(c["K_v"]), gamma_from_pixel_degrees(*c["Gamma_scale"]))
    ctrl = UncalibratedServo(np.vstack((p_star, p_v_star)), len(O), bounds, K_w, gains,
                             [0.5 * x for x in phi], feature=i, check_gains=check_gains)
    truth, shapes = ch7_lyapunov(O, Ts, A, ctrl, i)
    o = PRINTED_ORDER
    initial = {"p": p0[o].tolist(), "p_star": p_star[o].tolist(),
               "p_v": p_v0[o].tolist(), "p_v_star": p_v_star[o].tolist()}
    residual = {k: float(np.abs(np.array(initial[k]) - np.array(c["printed"][k])).max())
                for k in initial}
    return BuiltScenario(
        plant=FreeFlyingCamera(T0), camera=camera, controller=ctrl, points_world=O,
        duration=duration, truth=truth, truth_shapes=shapes, initial_pixels=initial,
        converge_px=1e-2,
        scene={"target_pose": pin.SE3.Identity(),
               "desired_camera_poses": np.array([pin.SE3ToXYZQUAT(Ts)]),
               "desired_times": np.array([0.0]), "reference_camera_pose": Ts},
        extra_summary={"A": A.tolist(), "R1_deg": list(c["R1"]), "R2_deg": list(c["R2"]),
                       "printed_pixels": c["printed"], "reproduction_residual_px": residual,
                       "z_star_true": z_star, "K_w": K_w.tolist(), "K_v": list(c["K_v"]),
                       "phi_true": np.concatenate(phi).tolist(),
                       "phi_hat0": "phi_true / 2 (ground truth, Section 7.5)",
                       "gain_conditions_7_26": _gain_report(ctrl)},
        directions_world=D,
    )


def _gain_report(ctrl: UncalibratedServo) -> dict:
    if ctrl.gain_check is not None:
        return {"satisfied": True, "split": ctrl.gain_check.split,
                "lower_bounds": ctrl.gain_check.lower_bounds}
    return {"satisfied": False, "error": ctrl.gain_check_error}


def arm_directions() -> np.ndarray:
    """The arm scenario's vanishing directions in the target frame, (4, 3).

    :func:`armservo.scenarios.arm.place_target` turns the target by ``Rx(pi + tilt)``
    relative to the home camera, so a direction ``d`` of the home camera frame is
    ``Rx(pi + tilt)^T d`` in the target frame.
    """
    R = pin.utils.rotate("x", math.pi + ARM["target_tilt"])
    return ARM_CH7["directions_home"] @ R  # rows: R^T d


def arm_bounds(A_nominal: np.ndarray, resolution, focal_margin: float) -> CalibrationBounds:
    """Bounds (7-2), (7-3) from a nominal focal length and the image size.

    ``a11, a22`` within ``1 -+ focal_margin`` of the nominal values; the principal
    point inside the image (``|a13| < width``, ``|a23| < height``); ``|a12|`` below 1 %
    of the focal length plus one pixel.
    """
    f1, f2 = float(A_nominal[0, 0]), float(A_nominal[1, 1])
    m = float(focal_margin)
    return CalibrationBounds((f1 * (1 - m), f1 * (1 + m)), (f2 * (1 - m), f2 * (1 + m)),
                             0.01 * f1 + 1.0, float(resolution[0]), float(resolution[1]))


def build_arm_ch7(options: ScenarioOptions, K_w=None) -> BuiltScenario:
    """The Chapter 7 controller on an arm (regulation to the recorded desired image).

    The controller gets the desired image (features and vanishing points), the bounds
    of :func:`arm_bounds` and ``phi_hat(0) = phi / 2`` (``phi`` from the robot config's
    ``A`` and the true depth: ground truth, initialization only, as in Section 7.5).
    The gains must satisfy (7-26) with those bounds.
    """
    a = ARM_CH7
    if options.duration is None:
        options = ScenarioOptions(robot=options.robot, duration=a["default_duration"],
                                  dt=options.dt, solver=options.solver,
                                  quaternion_sign=options.quaternion_sign)
    info: dict = {}

    def make_controller(teach):
        A = teach.camera.A  # the simulated camera's (ground truth)
        nf = teach.points_world.shape[0]
        desired = teach.images[0]  # regulation: the one desired image is F*
        T_star = teach.desired_pose(0.0)
        z_star = float(T_star.actInv(teach.points_world[0])[2])
        phi = true_parameters(A, z_star)  # ground truth: initialization only
        bounds = arm_bounds(A, teach.camera.resolution, a["focal_margin"])
        if not bounds.contains(A):
            raise GainConditionError("the arm's A lies outside the assumed bounds (7-2), (7-3)")
        kw = np.array(a["K_w"] if K_w is None else K_w, dtype=float)
        check = check_rotation_gains(kw, bounds)  # (7-26), raises when it fails
        gains = TranslationGains(np.array(a["K_v"]),
                                 gamma_from_pixel_degrees(*a["Gamma_scale"], base=a["Gamma_base"]))
        ctrl = UncalibratedServo(desired, nf, bounds, kw, gains, [0.5 * x for x in phi])
        truth, shapes = ch7_lyapunov(teach.points_world, T_star, A, ctrl)
        info.update(p_v=teach.p0[nf:].tolist(), p_v_star=desired[nf:].tolist())
        return ctrl, truth, shapes, {
            "A": A.tolist(), "z_star_true": z_star, "K_w": kw.tolist(),
            "K_v": list(a["K_v"]), "bounds": {"a11": bounds.a11, "a22": bounds.a22,
                                              "a12_max": bounds.a12_max,
                                              "a13_max": bounds.a13_max,
                                              "a23_max": bounds.a23_max},
            "gain_conditions_7_26": {"satisfied": True, "split": check.split,
                                     "lower_bounds": check.lower_bounds},
            "phi_hat0": "phi_true / 2 (ground truth, as in Section 7.5)"}

    built = build_arm_camera_in_hand(options, make_controller, regulation=True,
                                     directions_world=arm_directions(), converge_px=0.1)
    built.initial_pixels.update(info)
    return built


register(Scenario(
    "ch7-uncalibrated",
    "Section 7.5: regulation with an uncalibrated camera (the controller knows no A): "
    "rotation from four vanishing points, robust rotation law (7-25), adaptive "
    "translation law (7-35), (7-36), printed gains, phi_hat(0) = phi/2 (free-flying).",
    "free-flying", CH7["default_duration"], lambda o: build_ch7(o)))
register(Scenario(
    "arm-uncalibrated",
    "Chapter 7 regulation on a robot arm: the wrist camera projects with the robot "
    "config's A, the controller is given none (only bounds on its elements) and uses "
    "four vanishing points; gains satisfy (7-26).",
    "arm", ARM_CH7["default_duration"], lambda o: build_arm_ch7(o)))
