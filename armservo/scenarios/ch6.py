"""Chapter 6 presets: regulation despite camera-calibration error.

``ch6-calibration-error`` reproduces Section 6.7 with a free-flying camera: the
printed ``A`` (true) and ``A_hat`` (best guess, the only one the controller
knows), the square of (6-53), four vanishing points and ``K_w = K_v = 5``.
Conventions (see the reading guide): ``Rx Ry Rz`` is computed as ``Rx @ Rz @ Ry``,
a point is ``R O_i + x_f``, the vanishing points are the directions printed in F*
(``p_v* = A m_v``, ``p_v(0) = A R m_v``), and every printed list follows the order
1, 2, 4, 3.

``arm-calibration-error`` runs the same law on a robot arm whose wrist camera
projects with the robot config's true ``A`` while the controller is given a
deliberately wrong ``A_hat``.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from armservo.control.calibration_error import CalibrationErrorController, CalibrationErrorGains
from armservo.geometry.camera import PinholeCamera
from armservo.geometry.rotations import quaternion_from_rotation
from armservo.geometry.vanishing import calibration_error_matrix, vanishing_pixels
from armservo.scenarios.arm import ARM, build_arm_camera_in_hand
from armservo.scenarios.base import BuiltScenario, Scenario, ScenarioOptions, register
from armservo.scenarios.common import camera_pose_from_printed
from armservo.scenarios.dissertation import PRINTED_ORDER, printed_rotation
from armservo.sim.loop import FreeFlyingCamera
from armservo.sim.scene import square_patch

__all__ = ["CH6", "ARM_CH6", "ch6_lyapunov", "wrong_intrinsics", "arm_directions",
           "build_ch6", "build_arm_ch6", "sym_eigenvalues"]

# Section 6.7
CH6 = {
    "A": np.array([[122.5, -3.77, 100.0], [0.0, 122.56, 100.0], [0.0, 0.0, 1.0]]),
    "A_hat": np.array([[100.0, -4.0, 80.0], [0.0, 100.0, 110.0], [0.0, 0.0, 1.0]]),
    # Not printed: the principal point (100, 100) suggests a 200 x 200 image; both
    # signs keep every point and vanishing point inside it (72..146 px seen).
    "resolution": (200, 200),
    "half_side": 0.05,  # (6-53)
    "m_v": np.array([[0.02, 0.02, 1.0], [0.02, -0.02, 1.0], [-0.02, 0.02, 1.0],
                     [-0.02, -0.02, 1.0]]),  # vanishing directions in F*
    "R1": (160.0, 30.0, -30.0), "x_f1": (0.5, 0.5, 2.5),  # F (initial camera)
    "R2": (120.0, -20.0, 80.0), "x_f2": (1.0, 1.0, 3.5),  # F* (desired)
    "K_w": 5.0, "K_v": 5.0,
    "feature": 0,  # e of (6-16) on m_1 (Figure 6-1)
    "default_duration": 10.0,  # 1e-3 px at 7.5 s (+1) and 8.2 s (-1)
    "printed": {
        "p": [[126.50, 123.64], [124.24, 127.91], [120.92, 125.40], [123.25, 121.11]],
        "p_star": [[132.17, 133.17], [135.72, 133.61], [135.71, 136.91], [132.10, 136.44]],
        "p_v": [[124.02, 139.34], [129.02, 141.61], [131.02, 136.54], [126.03, 134.35]],
        "p_v_star": [[102.37, 102.45], [102.53, 97.55], [97.63, 97.55], [97.47, 102.45]],
    },
}

# Arm: our choices (the dissertation has no arm experiment for Chapter 6).
ARM_CH6 = {
    "focal_factors": (1.15, 0.87),  # A_hat focal lengths = factor x true ones
    "principal_shift": (18.0, -14.0),  # px added to the principal point of A_hat
    "skew": 2.0,  # px of skew in A_hat (the true A has none)
    # vanishing directions, as seen from the home (reference) camera: lines receding
    # from the camera about 8 deg around its optical axis (the patch's own edges are
    # parallel to the image plane, so their vanishing points are not in the image)
    "directions_home": np.array([[0.15, 0.15, 1.0], [0.15, -0.15, 1.0], [-0.15, 0.15, 1.0],
                                 [-0.15, -0.15, 1.0]]),
    "K_w": 4.0, "K_v": 1.5,  # 0.1 px in about 4 s (UR5) and 3 s (Panda)
    "default_duration": 8.0,
}


def sym_eigenvalues(A_tilde: np.ndarray) -> tuple[float, float]:
    """``lambda_min`` and ``lambda_max`` of ``(A~ + A~^T)/2``, (6-42), (6-43)."""
    w = np.linalg.eigvalsh(0.5 * (A_tilde + A_tilde.T))
    return float(w[0]), float(w[-1])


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


def arm_directions() -> np.ndarray:
    """The arm scenario's vanishing directions in the target frame, (4, 3).

    The target is placed by :func:`armservo.scenarios.arm.place_target` with the
    rotation ``Rx(pi + tilt)`` relative to the home camera, so a direction ``d`` of
    the home camera frame is ``Rx(pi + tilt)^T d`` in the target frame.
    """
    R = pin.utils.rotate("x", math.pi + ARM["target_tilt"])
    return ARM_CH6["directions_home"] @ R  # rows: R^T d


def ch6_lyapunov(points_world: np.ndarray, T_wc_star: pin.SE3, sign: int, feature: int = 0):
    """Ground truth of the Chapter 6 loop and V of (6-44), for checks only.

    ``q`` is the true quaternion of ``R`` (F* relative to F), started with
    ``q0 >= 0`` and kept continuous, so that with ``sign = -1`` it can reach
    ``q0 = -1``; ``V = q_v^T q_v + (1 - sign q0)^2 + e^T e`` (6-44) and its
    counterpart for the negative sign (end of Section 6.6), with
    ``e = (z_i/z_i*) m_i - m_i*`` (6-16).

    Returns ``truth(t, plant) -> dict`` with ``V``, ``q_true`` (4,), ``e_true`` (3,).
    """
    T_sw = T_wc_star.inverse()
    Pi = points_world[feature]
    x_star = T_sw.act(Pi)
    z_star = float(x_star[2])
    m_star = x_star / z_star
    state = {"q": None}
    s = 1.0 if sign >= 0 else -1.0

    def truth(t: float, plant) -> dict:
        T_wc = plant.camera_pose()
        R = (T_wc.inverse() * T_wc_star).rotation  # F* relative to F
        q = quaternion_from_rotation(R)
        prev = state["q"]
        if prev is not None and float(q @ prev) < 0.0:
            q = -q  # continuous along the run
        state["q"] = q
        x = T_wc.actInv(Pi)
        e = x / z_star - m_star  # (6-16): (z_i/z_i*) m_i - m_i*
        qv = q[1:]
        V = float(qv @ qv + (1.0 - s * q[0]) ** 2 + e @ e)  # (6-44)
        return {"V": V, "q_true": q.copy(), "e_true": e}

    return truth, {"V": (), "q_true": (4,), "e_true": (3,)}


def build_ch6(options: ScenarioOptions, A_hat: np.ndarray | None = None) -> BuiltScenario:
    """The Section 6.7 preset (free-flying camera).

    Parameters
    ----------
    options : ScenarioOptions
        ``duration`` (default 12 s), ``dt`` and ``quaternion_sign`` are used.
    A_hat : numpy.ndarray, optional
        The controller's intrinsics; the printed best guess by default (the camera
        always projects with the printed true ``A``).
    """
    c = CH6
    A_hat = c["A_hat"] if A_hat is None else np.asarray(A_hat, dtype=float)
    duration = options.duration if options.duration is not None else c["default_duration"]
    sign = int(options.quaternion_sign)
    camera = PinholeCamera(c["A"], c["resolution"])
    O = square_patch(c["half_side"]).points
    R1, R2 = printed_rotation(*c["R1"]), printed_rotation(*c["R2"])
    T0 = camera_pose_from_printed(R1, c["x_f1"])
    Ts = camera_pose_from_printed(R2, c["x_f2"])
    D = c["m_v"] @ Ts.rotation.T  # directions of F* in the world (patch frame I)
    p0 = camera.project(O @ R1.T + np.asarray(c["x_f1"]))
    p_star = camera.project(O @ R2.T + np.asarray(c["x_f2"]))
    p_v0 = vanishing_pixels(c["A"], R1 @ R2.T, c["m_v"])  # p_v(0) = A R m_v
    p_v_star = vanishing_pixels(c["A"], np.eye(3), c["m_v"])  # p_v* = A m_v
    gains = CalibrationErrorGains(c["K_w"], c["K_v"])
    ctrl = CalibrationErrorController(A_hat, p_star, p_v_star, gains, sign, c["feature"])
    truth, shapes = ch6_lyapunov(O, Ts, sign, c["feature"])
    order = PRINTED_ORDER
    initial = {"p": p0[order].tolist(), "p_star": p_star[order].tolist(),
               "p_v": p_v0[order].tolist(), "p_v_star": p_v_star[order].tolist()}
    residual = {k: float(np.abs(np.array(initial[k]) - np.array(c["printed"][k])).max())
                for k in initial}
    At = calibration_error_matrix(A_hat, c["A"])
    lam0, lam1 = sym_eigenvalues(At)
    return BuiltScenario(
        plant=FreeFlyingCamera(T0), camera=camera, controller=ctrl, points_world=O,
        duration=duration, truth=truth, truth_shapes=shapes, initial_pixels=initial,
        converge_px=1e-3,
        scene={"target_pose": pin.SE3.Identity(),
               "desired_camera_poses": np.array([pin.SE3ToXYZQUAT(Ts)]),
               "desired_times": np.array([0.0]), "reference_camera_pose": Ts},
        extra_summary={"quaternion_sign": sign, "A": c["A"].tolist(),
                       "A_hat": A_hat.tolist(), "A_tilde": At.tolist(),
                       "lambda_min_sym_A_tilde": lam0, "lambda_max_sym_A_tilde": lam1,
                       "printed_pixels": c["printed"], "reproduction_residual_px": residual,
                       "z_star_true": float(Ts.actInv(O[c["feature"]])[2])},
        directions_world=D,
    )


def build_arm_ch6(options: ScenarioOptions, A_hat=None,
                  gains: CalibrationErrorGains | None = None) -> BuiltScenario:
    """The Chapter 6 law on an arm: true ``A`` in the camera, a wrong ``A_hat`` in the law.

    Parameters
    ----------
    options : ScenarioOptions
    A_hat : numpy.ndarray or callable, optional
        The controller's intrinsics, or ``A_hat(A)`` of the robot config's true ``A``;
        by default :func:`wrong_intrinsics` with the :data:`ARM_CH6` errors.
    gains : CalibrationErrorGains, optional
    """
    a = ARM_CH6
    sign = int(options.quaternion_sign)
    g = gains if gains is not None else CalibrationErrorGains(a["K_w"], a["K_v"])
    if options.duration is None:
        options = ScenarioOptions(robot=options.robot, duration=a["default_duration"],
                                  dt=options.dt, solver=options.solver,
                                  quaternion_sign=options.quaternion_sign)
    info: dict = {}

    def make_controller(teach):
        A = teach.camera.A
        if A_hat is None:
            Ah = wrong_intrinsics(A, a["focal_factors"], a["principal_shift"], a["skew"])
        else:
            Ah = np.asarray(A_hat(A) if callable(A_hat) else A_hat, dtype=float)
        nf = teach.points_world.shape[0]
        desired = teach.images[0]  # regulation: the one desired image is F*
        ctrl = CalibrationErrorController(Ah, desired[:nf], desired[nf:], g, sign)
        truth, shapes = ch6_lyapunov(teach.points_world, teach.desired_pose(0.0), sign)
        At = calibration_error_matrix(Ah, A)
        lam0, lam1 = sym_eigenvalues(At)
        info.update(p_v=teach.p0[nf:].tolist(), p_v_star=desired[nf:].tolist())
        return ctrl, truth, shapes, {"quaternion_sign": sign, "A": A.tolist(),
                                     "A_hat": Ah.tolist(), "A_tilde": At.tolist(),
                                     "lambda_min_sym_A_tilde": lam0,
                                     "lambda_max_sym_A_tilde": lam1,
                                     "K_w": g.K_w, "K_v": g.K_v,
                                     "desired_image": "F* of (6-2) is the desired image p_d "
                                                      "(p_star is the teaching reference)"}

    built = build_arm_camera_in_hand(options, make_controller, regulation=True,
                                     directions_world=arm_directions(), converge_px=0.1)
    built.initial_pixels.update(info)
    return built


register(Scenario(
    "ch6-calibration-error",
    "Section 6.7: regulation with a best-guess A_hat (true A in the camera), the rotation "
    "from four vanishing points and the quaternion estimate (6-22), (6-23); either sign "
    "of the estimate (options.quaternion_sign) converges (free-flying camera).",
    "free-flying", CH6["default_duration"], lambda o: build_ch6(o)))
register(Scenario(
    "arm-calibration-error",
    "Chapter 6 regulation on a robot arm: the wrist camera projects with the true A, the "
    "controller knows a wrong A_hat (focal lengths +15 %/-13 %, principal point shifted, "
    "skew) and uses four vanishing points. Use the default quaternion_sign +1: with -1 the "
    "camera turns the long way round (about 360 deg minus the small initial error) and "
    "the target leaves the image.",
    "arm", ARM_CH6["default_duration"], lambda o: build_arm_ch6(o)))
