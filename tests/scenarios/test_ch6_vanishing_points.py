"""Chapter 6: vanishing points, R_hat from H_hat, the quaternion estimate and the presets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from armservo.control.calibration_error import CalibrationErrorController, CalibrationErrorGains
from armservo.errors import (
    ConfigError,
    DecompositionError,
    DegenerateFeaturesError,
    GainConditionError,
    InsufficientFeaturesError,
    InvalidMeasurementError,
    PointsBehindCameraError,
)
from armservo.geometry import vanishing as V
from armservo.geometry.projective import projective_basis
from armservo.geometry.rotations import quaternion_from_rotation, rotation_from_quaternion
from armservo.scenarios.presets import SECTION_6_7, printed_rotation

S = SECTION_6_7
A = S.A
A_HAT = S.other["A_hat"]
R1 = printed_rotation(*S.poses["F"]["angles"])
R2 = printed_rotation(*S.poses["F*"]["angles"])
CH6 = {"m_v": S.other["m_v"], "x_f1": S.poses["F"]["x"], "x_f2": S.poses["F*"]["x"]}
R0 = R1 @ R2.T  # F* relative to F at t = 0
A_T = V.calibration_error_matrix(A_HAT, A)


def _rot(axis, angle):
    u = np.asarray(axis, float) / np.linalg.norm(axis)
    return rotation_from_quaternion(np.r_[math.cos(angle / 2), math.sin(angle / 2) * u])


# --- printed pixels ------------------------------------------------------------------------
def test_printed_pixels_reproduced(built_once):
    built = built_once("ch6-calibration-error")
    ip = built.initial_pixels
    assert set(ip) == {"p", "p_star", "p_d", "p_v", "p_v_star"}
    for key, printed in S.printed.items():
        res = np.abs(np.array(ip[key]) - np.array(printed)).max()
        assert res < 0.05, (key, res)
    # and the reproduction is much better than the tolerance (0.004-0.006 px measured)
    assert max(built.extra_summary["printed_pixel_residual_px"].values()) < 0.01


# --- R_hat from H_hat ------------------------------------------------------------------------
def test_rotation_from_vanishing_points_exact_calibration():
    pv = V.vanishing_pixels(A, R0, CH6["m_v"])
    pvs = V.vanishing_pixels(A, np.eye(3), CH6["m_v"])
    R_hat = V.estimated_rotation(pvs, pv, A)
    assert np.abs(R_hat - R0).max() < 1e-9


def test_rotation_from_vanishing_points_is_similar_to_R():
    pv = V.vanishing_pixels(A, R0, CH6["m_v"])
    pvs = V.vanishing_pixels(A, np.eye(3), CH6["m_v"])
    R_hat = V.estimated_rotation(pvs, pv, A_HAT)
    assert np.abs(R_hat - A_T @ R0 @ np.linalg.inv(A_T)).max() < 1e-9  # (6-7), (6-9)
    assert abs(np.linalg.det(R_hat) - 1.0) < 1e-12  # (6-11)
    assert abs(np.trace(R_hat) - np.trace(R0)) < 1e-9
    assert np.abs(R_hat @ R_hat.T - np.eye(3)).max() > 0.05  # not a rotation


def test_rotation_from_many_vanishing_points_dlt():
    rng = np.random.default_rng(3)
    mv = np.c_[rng.uniform(-0.05, 0.05, (7, 2)), np.ones(7)]
    pv = V.vanishing_pixels(A, R0, mv)
    pvs = V.vanishing_pixels(A, np.eye(3), mv)
    assert np.abs(V.estimated_rotation(pvs, pv, A) - R0).max() < 1e-9


def test_rotation_from_homography_any_scale_and_sign():
    R_hat = A_T @ R0 @ np.linalg.inv(A_T)
    for s in (3.7, -0.02):
        assert np.abs(V.rotation_from_homography(s * R_hat) - R_hat).max() < 1e-12


def test_homography_scale_gives_depth_ratio():
    # feature homography of the printed poses, in estimated coordinates
    O = np.array([[0.05, 0.05, 0], [0.05, -0.05, 0], [-0.05, 0.05, 0], [-0.05, -0.05, 0]])
    x0, xs = O @ R1.T + CH6["x_f1"], O @ R2.T + CH6["x_f2"]
    Ai = np.linalg.inv(A_HAT)
    m = V.normalized_estimates(Ai, (x0 / x0[:, 2:]) @ A.T)
    ms = V.normalized_estimates(Ai, (xs / xs[:, 2:]) @ A.T)
    M = 0.37 * V.point_homography(ms, m)
    R_hat = A_T @ R0 @ np.linalg.inv(A_T)
    H = V.homography_scale(M, R_hat) * M
    assert np.linalg.matrix_rank(H - R_hat, tol=1e-9) == 1  # (6-6)
    ratio = ms @ H[2]  # z_i / z_i* = (H m_i*)_3
    assert np.abs(ratio - x0[:, 2] / xs[:, 2]).max() < 1e-9


# --- quaternion estimate (6-22), (6-23) --------------------------------------------------
def test_estimate_relations_624_629():
    R_hat = A_T @ R0 @ np.linalg.inv(A_T)
    q = quaternion_from_rotation(R0)
    u = q[1:] / np.linalg.norm(q[1:])
    gamma = 1.0 / np.linalg.norm(A_T @ u)  # (6-28)
    qp = V.quaternion_estimate(R_hat, +1)
    qm = V.quaternion_estimate(R_hat, -1)
    assert abs(qp[0] - q[0]) < 1e-12  # (6-24)
    assert np.abs(qp[1:] - gamma * A_T @ q[1:]).max() < 1e-12  # (6-29), + sign = (6-40)
    assert np.abs(qm[1:] + gamma * A_T @ q[1:]).max() < 1e-12  # (6-29), - sign
    assert abs(qp @ qp - 1.0) < 1e-12  # unit norm (end of 6.4.2)


def test_estimate_with_exact_calibration_is_the_quaternion():
    for axis, ang in (([1, 2, 3], 0.3), ([0, -1, 0.2], 2.5), ([-1, 0, 0], 1e-4)):
        R = _rot(axis, ang)
        assert np.abs(V.quaternion_estimate(R, +1) - quaternion_from_rotation(R)).max() < 1e-9


def test_estimator_chooses_sign_once_then_continuous():
    axis = np.array([0.3, -0.5, 0.8])
    angles = np.radians(np.linspace(150.0, 230.0, 81))  # through 180 deg
    Ai = np.linalg.inv(A_T)
    for sign in (1, -1):
        est = V.QuaternionEstimator(sign)
        assert est.update(np.eye(3))[1:].tolist() == [0.0, 0.0, 0.0]
        assert est.axis is None  # identity: the sign is not chosen yet
        qs, flips, prev = [], 0, None
        for th in angles:
            R_hat = A_T @ _rot(axis, th) @ Ai
            qs.append(est.update(R_hat).copy())
            memoryless = V.quaternion_estimate(R_hat, sign)
            if prev is not None and memoryless[1:] @ prev[1:] < 0:
                flips += 1
            prev = memoryless
        qs = np.array(qs)
        # the first estimate has the chosen sign: along +/- A~ u
        d = A_T @ axis
        assert np.sign(qs[0, 1:] @ d) == sign
        # the estimator keeps u_hat: q_v_hat never jumps and keeps its direction
        assert np.abs(np.diff(qs[:, 1:], axis=0)).max() < 0.05
        assert np.all(np.sign(qs[:, 1:] @ d) == sign)
        assert flips == 1  # the memoryless estimate flips at 180 deg; the estimator does not


# --- bad inputs ---------------------------------------------------------------------------
def test_bad_inputs_raise_typed_errors():
    pvs = V.vanishing_pixels(A, np.eye(3), CH6["m_v"])
    pv = V.vanishing_pixels(A, R0, CH6["m_v"])
    with pytest.raises(InsufficientFeaturesError):
        V.estimated_rotation(pvs[:3], pv[:3], A_HAT)
    bad = pv.copy()
    bad[1, 0] = np.nan
    with pytest.raises(InvalidMeasurementError):
        V.estimated_rotation(pvs, bad, A_HAT)
    line = np.array([[10.0, 10.0], [20.0, 20.0], [30.0, 30.0], [40.0, 40.0]])
    with pytest.raises(DegenerateFeaturesError):
        V.estimated_rotation(pvs, line, A_HAT)
    status, _ = projective_basis(np.array([[0, 0, 1], [1, 1, 1], [2, 2, 1], [0, 1, 1.0]]))
    assert status != 0
    with pytest.raises(DecompositionError):
        V.rotation_from_homography(np.zeros((3, 3)))
    with pytest.raises(DecompositionError):
        V.rotation_from_homography(np.diag([1.0, 1.0, 0.0]))
    with pytest.raises(DecompositionError):  # trace 4.5 > 3: not similar to a rotation
        V.quaternion_estimate(np.diag([2.0, 1.5, 1.0]), +1)
    with pytest.raises(DecompositionError):  # no double eigenvalue
        V.homography_scale(np.diag([1.0, 2.0, 3.0]), np.eye(3))
    with pytest.raises(ConfigError):
        V.QuaternionEstimator(0)
    with pytest.raises(PointsBehindCameraError):
        V.vanishing_pixels(A, np.eye(3), np.array([[0.0, 0.0, -1.0]]))
    with pytest.raises(GainConditionError):
        CalibrationErrorGains(K_w=0.0)


def test_controller_rejects_bad_pixels(built_once):
    built = built_once("ch6-calibration-error")
    ctrl = built.controller
    order = [0, 1, 3, 2, 4, 5, 7, 6]  # printed order back to O1..O4, v1..v4
    p = np.vstack((built.initial_pixels["p"], built.initial_pixels["p_v"]))[order]
    out = ctrl.update(p, 0.0, 1e-3)
    assert np.all(np.isfinite(out.twist))
    with pytest.raises(InvalidMeasurementError):
        ctrl.update(p[:7], 0.0, 1e-3)
    q = p.copy()
    q[5, 1] = np.inf
    with pytest.raises(InvalidMeasurementError):
        ctrl.update(q, 0.0, 1e-3)
    q = p.copy()
    q[4:] = [[10.0, 10.0], [20.0, 20.0], [30.0, 30.0], [40.0, 40.0]]
    with pytest.raises(DegenerateFeaturesError):
        ctrl.update(q, 0.0, 1e-3)
    q = p.copy()
    q[1] = q[0]
    with pytest.raises(DegenerateFeaturesError):
        ctrl.update(q, 0.0, 1e-3)
    with pytest.raises(InsufficientFeaturesError):
        CalibrationErrorController(A_HAT, p[:3], p[4:])


# --- the Section 6.7 preset --------------------------------------------------------------
@pytest.mark.parametrize("sign", [1, -1])
def test_ch6_converges_with_both_signs(run_once, sign):
    run = run_once("ch6-calibration-error", quaternion_sign=sign)
    s, log = run.summary, run.log
    assert s["status"] == "converged"
    assert s["final_pixel_error_px"] < 1e-3  # a regulation preset
    assert s["converge_px"] == 1e-3
    assert s["lyapunov_max_increase"] <= 1e-6  # V (6-44) non-increasing
    assert s["lyapunov_final"] < 1e-10 * s["lyapunov_V0"]
    # the true quaternion ends at +1 for the + sign and at -1 (same rotation) for the -
    assert abs(log["q_true"][-1, 0] - sign) < 1e-9
    assert s["quaternion_sign"] == sign


def test_ch6_signs_start_opposite(run_once):
    qp = run_once("ch6-calibration-error", quaternion_sign=1).log["q_tilde"][0]
    qm = run_once("ch6-calibration-error", quaternion_sign=-1).log["q_tilde"][0]
    assert abs(qp[0] - qm[0]) < 1e-12
    assert np.abs(qp[1:] + qm[1:]).max() < 1e-12  # Figures 6-2 and 6-3
    q = quaternion_from_rotation(R0)
    u = q[1:] / np.linalg.norm(q[1:])
    assert np.abs(qp[1:] - A_T @ q[1:] / np.linalg.norm(A_T @ u)).max() < 1e-9  # (6-40)


# --- the arm scenario ----------------------------------------------------------------------
@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_arm_calibration_error(run_once, robot):
    s = run_once("arm-calibration-error", robot=robot).summary
    assert s["status"] == "converged"
    assert s["final_pixel_error_px"] < 0.01
    assert s["max_joint_limit_violation_rad"] == 0.0
    A_true, A_hat = np.array(s["A"]), np.array(s["A_hat"])
    # the controller really had a wrong calibration: focal lengths off by >= 10 %
    assert abs(A_hat[0, 0] / A_true[0, 0] - 1) >= 0.1 and abs(A_hat[1, 1] / A_true[1, 1] - 1) >= 0.1
    assert np.abs(A_hat[:2, 2] - A_true[:2, 2]).min() >= 10.0
    assert s["max_pixel_error_px"] > 10.0  # it had somewhere to go
