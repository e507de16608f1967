"""The laws of the dissertation as scenario laws: controller, ground-truth checks, summary.

A controller is built from what the teaching phase recorded, through measurable signals
only. The truth functions run after the run, vectorized over the logged ticks: the true
errors from the logged poses and the desired poses of the teaching, the estimates each
tick used, and the law's Lyapunov function.
"""

from __future__ import annotations

from dataclasses import replace
from functools import partial

import numpy as np
import pinocchio as pin

from armservo.control.base import TrackingGains
from armservo.control.calibration_error import (
    CalibrationErrorController,
    CalibrationErrorGains,
    lyapunov_6_44,
)
from armservo.control.camera_to_hand import CameraToHandTracker, lyapunov_3_45
from armservo.control.catadioptric import build_catadioptric_tracker
from armservo.control.daisy_chain import DaisyChainTracker
from armservo.control.quaternion_tracking import CameraInHandTracker, lyapunov_3_26
from armservo.control.uncalibrated import (
    CalibrationBounds,
    TranslationGains,
    UncalibratedServo,
    gamma_from_pixel_degrees,
    lyapunov_7_28,
    lyapunov_7_38,
    true_parameters,
)
from armservo.geometry.vanishing import calibration_error_matrix
from armservo.scenarios.model import Law
from armservo.sim.truth import Poses, continuous, error_quaternions, project_pinhole, quaternions

__all__ = ["true_errors_in_hand", "camera_in_hand", "camera_to_hand", "daisy_chain", "catadioptric",
           "calibration_error", "uncalibrated"]


# --- shared ground truth -----------------------------------------------------------------
def _desired(teach, log, n: int) -> Poses:
    """The desired poses of the log's ``n`` rows (ticks ``log.base ..``), held after the
    taught motion."""
    k = np.minimum(getattr(log, "base", 0) + np.arange(n), len(teach.desired_poses) - 1)
    return Poses(teach.desired_poses[k])


def _pixel_error(A, m, md) -> np.ndarray:
    """``[u - u_d, v - v_d, ln(z / z_d)]`` (3-6), (3-7) of the true points."""
    return np.column_stack((project_pinhole(A, m) - project_pinhole(A, md),
                            np.log(m[:, 2] / md[:, 2])))


def _normalized_error(m, md) -> np.ndarray:
    """``[x/z - x_d/z_d, y/z - y_d/z_d, ln(z / z_d)]`` (4-46), (5-24) of the true points."""
    return np.column_stack((m[:, :2] / m[:, 2:] - md[:, :2] / md[:, 2:],
                            np.log(m[:, 2] / md[:, 2])))


def true_errors_in_hand(teach, i: int, log, pixels: bool = True) -> tuple:
    """``(q~, e, z_i*)`` of a camera-in-hand run from the logged poses: the rotation error
    (3-5) between the camera and the desired camera, and the error of feature ``i``,
    (3-6) in pixels (``pixels``) or (5-24) in normalized coordinates."""
    rig = teach.rig
    mount = rig.view.mount.on_body
    cam = Poses(log["camera_pose"])
    des = _desired(teach, log, len(cam)).compose(mount)
    ref = Poses.of(rig.reference * mount)
    P = rig.world_points[i]
    m, md, z_star = cam.points(P), des.points(P), float(ref.points(P)[0, 2])
    qt = error_quaternions(quaternions(cam.rotation_of(ref)), quaternions(des.rotation_of(ref)))
    e = _pixel_error(rig.view.camera.A, m, md) if pixels else _normalized_error(m, md)
    return qt, e, z_star


def _truth_in_hand(teach, ctrl, log, gamma: float, pixels: bool) -> dict:
    """V of (3-26) (``pixels``) or (5-42): the camera, the desired and the reference
    camera, and the controlled feature seen from each."""
    qt, e, z_star = true_errors_in_hand(teach, ctrl.i, log, pixels)
    return {"V": lyapunov_3_26(qt, e, z_star - log["z_hat"], z_star, gamma),
            "q_tilde_true": qt, "e_true": e}


def _summary_z(teach, ctrl) -> dict:
    rig = teach.rig
    T = rig.reference * rig.view.mount.on_body
    return {"z_star_hat0": ctrl.z_hat0,
            "z_star_true": float(T.actInv(rig.world_points[ctrl.i])[2])}


# --- Section 3.3: camera in hand ------------------------------------------------------------
def _tracker(teach, options, gains: TrackingGains, z_hat0: float):
    return CameraInHandTracker.from_images(teach.rig.view.camera.A, teach.p_star, teach.times,
                                           teach.images, teach.p0, gains, z_hat0,
                                           teach.info.get("views", ()))


def camera_in_hand(gains: TrackingGains, z_hat0: float) -> Law:
    """Section 3.3: (3-19), (3-21), (3-22), checked by V of (3-26)."""
    def tune(K_w=gains.K_w, K_v=gains.K_v, gamma=gains.gamma, z_star_hat0=z_hat0):
        return camera_in_hand(TrackingGains(K_w, K_v, gamma), z_star_hat0)

    return Law(partial(_tracker, gains=gains, z_hat0=z_hat0),
               partial(_truth_in_hand, gamma=gains.gamma, pixels=True), _summary_z, tune)


# --- Section 3.4: camera to hand -------------------------------------------------------------
def _fixed_camera(teach) -> pin.SE3:
    return teach.rig.view.mount.pose(0.0, teach.rig.reference)


def _camera_to_hand(teach, options, gains, Gamma, z_hat0, s_hat0):
    rig = teach.rig
    R_star = (_fixed_camera(teach).inverse() * rig.reference).rotation  # known a priori
    s0 = s_hat0(rig.body_points[0]) if callable(s_hat0) else s_hat0
    return CameraToHandTracker.from_images(rig.view.camera.A, teach.p_star, teach.times,
                                           teach.images, teach.p0, R_star, gains, Gamma,
                                           z_hat0, s0)


def _truth_3_45(teach, ctrl, log, gamma, Gamma) -> dict:
    rig, i = teach.rig, ctrl.i
    patch = Poses(log["body_pose"])
    n = len(patch)
    cam = Poses.of(_fixed_camera(teach), n)
    des = _desired(teach, log, n)
    q = quaternions(np.einsum("kji,jl->kil", cam.rotation_of(patch), ctrl.R_star))  # R^T R*
    q_d = quaternions(np.einsum("kji,jl->kil", cam.rotation_of(des), ctrl.R_star))
    qt = error_quaternions(q, q_d)
    s_i = rig.body_points[i]
    e = _pixel_error(rig.view.camera.A, cam.points_from(patch, s_i), cam.points_from(des, s_i))
    z_star = float(cam.points_from(Poses.of(rig.reference), s_i)[0, 2])
    return {"V": lyapunov_3_45(qt, e, z_star - log["z_hat"], s_i - log["s_hat"], z_star,
                               gamma, Gamma), "q_tilde_true": qt, "e_true": e}


def _summary_3_4(teach, ctrl) -> dict:
    s_i = teach.rig.body_points[ctrl.i]
    z = (_fixed_camera(teach).inverse() * teach.rig.reference).act(s_i)[2]
    return {"z_star_hat0": ctrl.z_hat0, "s_hat0": ctrl.s_hat0.tolist(),
            "z_star_true": float(z), "s_true": s_i.tolist()}


def camera_to_hand(gains: TrackingGains, Gamma, z_hat0: float, s_hat0) -> Law:
    """Section 3.4: (3-37)-(3-40), checked by V of (3-45). ``s_hat0`` may be a function
    of the true ``s_i`` (the arm scenario starts from half of it)."""
    def tune(K_w=gains.K_w, K_v=gains.K_v, gamma=gains.gamma, Gamma=Gamma, z_star_hat0=z_hat0):
        return camera_to_hand(TrackingGains(K_w, K_v, gamma), Gamma, z_star_hat0, s_hat0)

    return Law(partial(_camera_to_hand, gains=gains, Gamma=Gamma, z_hat0=z_hat0, s_hat0=s_hat0),
               partial(_truth_3_45, gamma=gains.gamma, Gamma=np.asarray(Gamma, float)),
               _summary_3_4, tune)


# --- Chapter 4: daisy chaining ------------------------------------------------------------------
def _reference_camera(teach) -> pin.SE3:
    return teach.rig.teacher.mount.pose(0.0, teach.rig.reference)


def _daisy(teach, options, gains, z_hat0):
    rig = teach.rig
    R_r_star = (_reference_camera(teach).inverse() * rig.reference).rotation  # known a priori
    # p* is pi* in I_R (the points of pi at F*)
    return DaisyChainTracker.from_images(rig.view.camera.A, rig.teacher.camera.A, teach.p_star,
                                         R_r_star, teach.times, teach.images, rig.body_points,
                                         gains, z_hat0)


def _truth_4_59(teach, ctrl, log, gamma) -> dict:
    rig, i = teach.rig, ctrl.i
    patch = Poses(log["body_pose"])
    ref = Poses.of(_reference_camera(teach), len(patch))
    des = _desired(teach, log, len(patch))
    # (4-41) quaternions are the (2-15) ones of the transposes
    q = quaternions(ref.rotation_of(patch).transpose(0, 2, 1))
    q_d = quaternions(ref.rotation_of(des).transpose(0, 2, 1))
    qt = error_quaternions(q, q_d)  # (4-44)
    s_i = rig.body_points[i]
    e = _normalized_error(ref.points_from(patch, s_i), ref.points_from(des, s_i))  # (4-46)
    z_star = float(ref.points(rig.world_points[i])[0, 2])  # z_ri*
    cam = Poses(log["camera_pose"])
    err = np.zeros(len(patch))
    for j, s_j in enumerate(rig.body_points):  # p_d of pi against its ground truth
        px = project_pinhole(rig.view.camera.A, cam.points_from(des, s_j))
        err = np.maximum(err, np.linalg.norm(px - log["p_d"][:, j], axis=1))
    return {"V": lyapunov_3_26(qt, e, z_star - log["z_hat"], z_star, gamma),
            "q_tilde_true": qt, "e_true": e, "p_d_true_error": err}


def _summary_4(teach, ctrl) -> dict:
    z = _reference_camera(teach).actInv(teach.rig.world_points[0])[2]
    return {"z_star_hat0": ctrl.z_hat0, "z_star_true": float(z),
            "measurement_rows": "pi in camera I (rows 0-3), then pi* in camera I (rows 4-7)"}


def daisy_chain(gains: TrackingGains, z_hat0: float | None) -> Law:
    """Chapter 4: (4-52), (4-54), (4-55), checked by V of (4-59). ``z_hat0`` None: from
    the reference image and the known ``s_i``."""
    def tune(K_w=gains.K_w, K_v=gains.K_v, gamma=gains.gamma, z_star_hat0=z_hat0):
        return daisy_chain(TrackingGains(K_w, K_v, gamma), z_star_hat0)

    return Law(partial(_daisy, gains=gains, z_hat0=z_hat0), partial(_truth_4_59, gamma=gains.gamma),
               _summary_4, tune)


# --- Chapter 5: catadioptric --------------------------------------------------------------------
def _catadioptric(teach, options, gains, z_hat0):
    return build_catadioptric_tracker(teach.rig.view.camera, teach.p_star, teach.times,
                                      teach.images, teach.p0, gains, z_hat0)


def _summary_5(teach, ctrl) -> dict:
    cam, start = teach.rig.view.camera, teach.rig.start
    m0 = (teach.rig.world_points - start.translation) @ start.rotation
    return {**_summary_z(teach, ctrl), "feature": ctrl.i + 1, "camera_model": "catadioptric",
            "xi": cam.xi, "initial_off_axis_deg": np.degrees(cam.angle_off_axis(m0)).tolist()}


def catadioptric(gains: TrackingGains, z_hat0: float) -> Law:
    """Chapter 5: (5-35), (5-37), (5-38), checked by V of (5-42)."""
    def tune(K_w=gains.K_w, K_v=gains.K_v, gamma=gains.gamma, z_star_hat0=z_hat0):
        return catadioptric(TrackingGains(K_w, K_v, gamma), z_star_hat0)

    return Law(partial(_catadioptric, gains=gains, z_hat0=z_hat0),
               partial(_truth_in_hand, gamma=gains.gamma, pixels=False), _summary_5, tune)


# --- Chapter 6: calibration error ---------------------------------------------------------------
def _goal(teach) -> Poses:
    rig = teach.rig
    return Poses(teach.desired_poses[-1:]).compose(rig.view.mount.on_body)


def _ch6(teach, options, gains, A_hat):
    rig = teach.rig
    A = rig.view.camera.A
    Ah = np.asarray(A_hat(A) if callable(A_hat) else A_hat, dtype=float)
    nf = len(rig.world_points)
    desired = teach.images[0]  # regulation: the one desired image is F*
    return CalibrationErrorController(Ah, desired[:nf], desired[nf:], gains,
                                      options.quaternion_sign)


def _truth_6_44(teach, ctrl, log) -> dict:
    cam = Poses(log["camera_pose"])
    goal = _goal(teach)
    P = teach.rig.world_points[ctrl.i]
    x_star = goal.points(P)[0]
    q = continuous(quaternions(np.einsum("kji,jl->kil", cam.R, goal.R[0])),  # F* rel F
                   getattr(log, "prev", {}).get("q_true"))  # continuous across chunks
    e = cam.points(P) / x_star[2] - x_star / x_star[2]  # (6-16)
    return {"V": lyapunov_6_44(q, e, ctrl.quaternion_sign), "q_true": q, "e_true": e}


def _summary_6(teach, ctrl) -> dict:
    A = teach.rig.view.camera.A
    At = calibration_error_matrix(ctrl.A_hat, A)
    w = np.linalg.eigvalsh(0.5 * (At + At.T))  # (6-42), (6-43)
    return {"quaternion_sign": ctrl.quaternion_sign, "A": A.tolist(),
            "A_hat": ctrl.A_hat.tolist(), "A_tilde": At.tolist(),
            "lambda_min_sym_A_tilde": float(w[0]), "lambda_max_sym_A_tilde": float(w[-1]),
            "z_star_true": float(_goal(teach).points(teach.rig.world_points[ctrl.i])[0, 2])}


def calibration_error(gains: CalibrationErrorGains, A_hat) -> Law:
    """Chapter 6: (6-33), (6-36), checked by V of (6-44). ``A_hat`` may be a function of
    the true ``A`` (the arm scenario's deliberately wrong guess).

    Tunable: ``K_w``, ``K_v`` and ``calibration_error``, the factor ``k`` of
    ``A_hat(k) = A + k (A_hat - A)``."""
    def tune(K_w=gains.K_w, K_v=gains.K_v, calibration_error=1.0):
        k = float(calibration_error)

        def A_hat_k(A):
            return A + k * (np.asarray(A_hat(A) if callable(A_hat) else A_hat, float) - A)

        law = calibration_error_law(CalibrationErrorGains(K_w, K_v), A_hat_k)
        return replace(law, tune=partial(_tune_from, tune, k))

    return Law(partial(_ch6, gains=gains, A_hat=A_hat), _truth_6_44, _summary_6, tune)


calibration_error_law = calibration_error


def _tune_from(tune, k: float, **over):
    """A retuned Chapter 6 law retunes from the scenario's ``A_hat`` (``k`` kept)."""
    return tune(**{"calibration_error": k, **over})


# --- Chapter 7: uncalibrated --------------------------------------------------------------
def _z_star_goal(teach) -> float:
    return float(_goal(teach).points(teach.rig.world_points[0])[0, 2])


def _ch7(teach, options, K_w, K_v, gamma, bounds, check_gains):
    rig = teach.rig
    A = rig.view.camera.A  # the simulated camera's: initialization phi/2 only (Section 7.5)
    b = bounds if isinstance(bounds, CalibrationBounds) else \
        CalibrationBounds.from_nominal(A, rig.view.camera.resolution, bounds)
    phi = true_parameters(A, _z_star_goal(teach))
    return UncalibratedServo(teach.images[0], len(rig.world_points), b, K_w,
                             TranslationGains(np.asarray(K_v, float), gamma),
                             [0.5 * x for x in phi], check_gains=check_gains)


def _truth_7_38(teach, ctrl, log) -> dict:
    cam = Poses(log["camera_pose"])
    goal = _goal(teach)
    A = teach.rig.view.camera.A
    P = teach.rig.world_points[ctrl.i]
    x_star = goal.points(P)[0]
    q = quaternions(np.einsum("kji,jl->kil", cam.R, goal.R[0]))
    m = cam.points(P)
    e = np.column_stack((project_pinhole(A, m) - project_pinhole(A, x_star[None])[0],
                         np.log(m[:, 2] / x_star[2])))  # (7-21), (7-22)
    phi = np.concatenate(true_parameters(A, float(x_star[2])))
    V1 = lyapunov_7_28(q)
    V2 = lyapunov_7_38(e, phi - log["phi_hat"], A, float(x_star[2]),
                       np.concatenate(ctrl.gains.Gamma))
    return {"V": V1 + V2, "V1": V1, "V2": V2, "q_true": q}


def _summary_7(teach, ctrl) -> dict:
    A = teach.rig.view.camera.A
    b = ctrl.bounds
    out = {"A": A.tolist(), "z_star_true": _z_star_goal(teach), "K_w": ctrl.K_w.tolist(),
           "K_v": ctrl.gains.K_v.tolist(),
           "phi_true": np.concatenate(true_parameters(A, _z_star_goal(teach))).tolist(),
           "phi_hat0": "phi_true / 2 (ground truth, as in Section 7.5)",
           "bounds": {"a11": b.a11, "a22": b.a22, "a12_max": b.a12_max, "a13_max": b.a13_max,
                      "a23_max": b.a23_max}}
    g = ctrl.gain_check
    out["gain_conditions_7_26"] = {"satisfied": g is not None, "error": ctrl.gain_check_error,
                                   "split": None if g is None else g.split,
                                   "lower_bounds": None if g is None else g.lower_bounds}
    return out


def uncalibrated(K_w, K_v, Gamma_scale, Gamma_base: float, bounds, check_gains: bool) -> Law:
    """Chapter 7: (7-25), (7-35), (7-36), checked by V1 + V2 of (7-28), (7-38).

    ``bounds``: a :class:`CalibrationBounds`, or a focal margin for
    :meth:`CalibrationBounds.from_nominal` of the camera's ``A``.
    """
    gamma = gamma_from_pixel_degrees(*Gamma_scale, base=Gamma_base)
    return Law(partial(_ch7, K_w=np.asarray(K_w, float), K_v=K_v, gamma=gamma, bounds=bounds,
                       check_gains=check_gains), _truth_7_38, _summary_7)
