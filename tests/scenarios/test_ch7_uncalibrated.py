"""Chapter 7 reproduced: the in-house regressor, the printed pixels, convergence, V, gains."""

import importlib.util
import inspect
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from armservo.control.uncalibrated import UncalibratedServo
from armservo.control.uncalibrated_gains import (
    CalibrationBounds,
    TranslationGains,
    check_rotation_gains,
)
from armservo.control.uncalibrated_regressor import (
    N_PARAMETERS,
    open_loop_terms,
    regressor_row1,
    regressor_row2,
    regressor_row3,
    true_parameters,
)
from armservo.errors import (
    CameraParameterError,
    DecompositionError,
    DegenerateFeaturesError,
    GainConditionError,
    InsufficientFeaturesError,
    InvalidMeasurementError,
)
from armservo.geometry.rotations import quaternion_from_rotation
from armservo.geometry.uncalibrated import (
    UncalibratedReconstructor,
    measurable_quaternion,
    project_directions,
    rotation_bar_from_vanishing_points,
    uncalibrated_homography,
)
from armservo.scenarios import REGISTRY, laws, with_law
from armservo.scenarios.model import ScenarioOptions
from armservo.scenarios.presets import SECTION_7_5
from armservo.sim.loop import run_closed_loop
from armservo.sim.record import load_signals

S7 = SECTION_7_5
CH7 = {"A": S7.A, "m_v": S7.other["m_v"], "bounds": S7.other["bounds"], "printed": S7.printed,
       "R1": S7.poses["F"]["angles"], "R2": S7.poses["F*"]["angles"]}


def build_ch7(duration: float, K_w=None, check_gains: bool = False):
    """The Section 7.5 preset with other rotation gains, optionally checked by (7-26)."""
    g = S7.gains
    law = laws.uncalibrated(g["K_w"] if K_w is None else K_w, g["K_v"], g["Gamma_scale"], 100.0,
                            CalibrationBounds(**S7.other["bounds"]), check_gains)
    return with_law("ch7-uncalibrated", law).build(ScenarioOptions(duration=duration))

# largest residuals measured against the printed pixels of Section 7.5 (px)
MEASURED_RESIDUAL = {"p": 0.0061, "p_star": 0.0037, "p_v": 0.0047, "p_v_star": 0.0045}


def _random_A(rng):
    return np.array([[rng.uniform(50, 2000), rng.uniform(-40, 40), rng.uniform(0, 900)],
                     [0.0, rng.uniform(50, 2000), rng.uniform(0, 900)], [0.0, 0.0, 1.0]])


def test_regressor_identity_on_1000_random_draws():
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(1000):
        A = _random_A(rng)
        z = rng.uniform(0.1, 10.0)
        u, v = rng.uniform(-200, 1200, 2)
        alpha = rng.uniform(0.2, 5.0)
        w, vc = rng.normal(size=3), rng.normal(size=3)
        phi = true_parameters(A, z)
        Y = (regressor_row1(u, v, alpha, *w, vc[1], vc[2]), regressor_row2(u, v, alpha, *w, vc[2]),
             regressor_row3(u, v, *w))
        assert tuple(len(y) for y in Y) == N_PARAMETERS == (15, 13, 5)
        got = np.array([np.dot(y, f) for y, f in zip(Y, phi, strict=True)])
        want = open_loop_terms(A, z, u, v, alpha, w, vc)  # straight from (7-23)
        scale = max(np.abs(np.multiply(y, f)).max() for y, f in zip(Y, phi, strict=True))
        worst = max(worst, float(np.abs(got - want).max() / scale))
    assert worst < 1e-13


def test_derivation_script_matches_the_code_symbolically():
    import importlib.util
    from pathlib import Path

    import sympy  # noqa: F401  (a test extra: the derivation needs it)

    path = Path(__file__).resolve().parents[2] / "scripts" / "derive_ch7_regressor.py"
    spec = importlib.util.spec_from_file_location("derive_ch7_regressor", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.check_against_armservo(mod.derive())  # raises SystemExit on any mismatch


def test_measurements_without_A_match_the_ground_truth():
    rng = np.random.default_rng(3)
    for k in range(300):
        A = _random_A(rng)
        R = Rotation.from_rotvec(rng.uniform(0.0, 2.5) * Rotation.random(random_state=k)
                                 .apply([1.0, 0.0, 0.0])).as_matrix()
        n = np.array([*rng.uniform(-0.3, 0.3, 2), 1.0])
        P = np.c_[rng.uniform(-0.3, 0.3, (4, 2)), np.zeros(4)]
        P[:, 2] = (2.0 - P[:, :2] @ n[:2]) / n[2]  # a plane at ~2 m in F*
        Pc = P @ R.T + rng.uniform(-0.3, 0.3, 3)
        d = np.c_[rng.uniform(-0.3, 0.3, (4, 2)), np.ones(4)]
        if Pc[:, 2].min() < 0.3 or (d @ R.T)[:, 2].min() < 0.2:
            continue
        ps, pc = (P @ A.T)[:, :2] / P[:, 2:], (Pc @ A.T)[:, :2] / Pc[:, 2:]
        rec = UncalibratedReconstructor(np.vstack((ps, project_directions(A, np.eye(3), d))), 4)
        m = rec.measure(np.vstack((pc, project_directions(A, R, d))))
        Rb = A @ R @ np.linalg.inv(A)  # (7-8)
        assert np.abs(m.R_bar - Rb).max() < 1e-7 * np.abs(Rb).max()
        q = quaternion_from_rotation(R)
        Aq = A @ q[1:]
        gamma = np.linalg.norm(q[1:]) / np.linalg.norm(Aq)  # (7-18), gamma > 0
        np.testing.assert_allclose(m.q_bar, [q[0], *(gamma * Aq)], atol=1e-8)
        np.testing.assert_allclose(m.alpha, P[:, 2] / Pc[:, 2], rtol=1e-8)  # Appendix E


def test_more_than_four_points_give_the_same_measurements():
    A = CH7["A"]
    R = Rotation.from_euler("xyz", [0.2, -0.1, 0.3]).as_matrix()
    d = np.array([[0.1, 0.1, 1], [0.1, -0.1, 1], [-0.1, 0.1, 1], [-0.1, -0.1, 1],
                  [0.05, 0.0, 1], [0.0, 0.12, 1]])
    P = np.array([[0.1, 0.1, 2], [0.1, -0.1, 2], [-0.1, 0.1, 2], [-0.1, -0.1, 2], [0.0, 0.05, 2]])
    Pc = P @ R.T + [0.05, -0.02, 0.3]
    ps, pc = (P @ A.T)[:, :2] / P[:, 2:], (Pc @ A.T)[:, :2] / Pc[:, 2:]
    Rb = rotation_bar_from_vanishing_points(project_directions(A, np.eye(3), d),
                                            project_directions(A, R, d))
    np.testing.assert_allclose(Rb, A @ R @ np.linalg.inv(A), atol=1e-9)
    _, alpha = uncalibrated_homography(ps, pc, Rb)
    np.testing.assert_allclose(alpha, P[:, 2] / Pc[:, 2], rtol=1e-9)


def test_quaternion_near_identity_keeps_its_precision():
    A = CH7["A"]
    R = Rotation.from_rotvec([3e-9, -2e-9, 5e-9]).as_matrix()
    q = measurable_quaternion(A @ R @ np.linalg.inv(A))
    qt = quaternion_from_rotation(R)
    g = np.linalg.norm(qt[1:]) / np.linalg.norm(A @ qt[1:])
    np.testing.assert_allclose(q[1:], g * A @ qt[1:], rtol=1e-5, atol=1e-14)


@pytest.fixture()
def preset(run_once):
    run = run_once("ch7-uncalibrated")
    return run.summary, run.out


def test_printed_pixels_reproduced(preset):
    summary, _ = preset
    for key, bound in MEASURED_RESIDUAL.items():
        got = np.array(summary["initial_pixels"][key])
        want = np.array(CH7["printed"][key])
        assert np.abs(got - want).max() <= bound, key


def test_pose_fit_is_the_stored_one_and_needs_the_vanishing_points():
    path = Path(__file__).resolve().parents[2] / "scripts" / "fit_printed_poses.py"
    spec = importlib.util.spec_from_file_location("fit_printed_poses", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    fit = mod.fit_printed_poses()
    np.testing.assert_allclose(fit["R1"], CH7["R1"], atol=1e-5)
    np.testing.assert_allclose(fit["R2"], CH7["R2"], atol=1e-5)
    for key, bound in MEASURED_RESIDUAL.items():
        assert fit["residual_px"][key] <= bound
    # the features alone fit as well but leave the vanishing points 0.27 px off
    only = fit["features_only"]["residual_px"]
    assert only["p"] <= 0.0061 and only["p_star"] <= 0.0039
    assert 0.25 < only["p_v"] < 0.3


def test_preset_converges_below_1e_2_px(preset):
    summary, out = preset
    assert summary["status"] == "converged"
    assert summary["final_pixel_error_px"] < 1e-2
    assert summary["final_pixel_error_px"] < 1e-6  # measured 9e-8 px at 15 s
    assert summary["converge_px"] == 1e-2
    log = load_signals(out)
    assert log["p"].shape[1:] == (8, 2)  # 4 features then 4 vanishing points
    assert log["phi_hat"].shape[1] == sum(N_PARAMETERS)
    np.testing.assert_allclose(log["phi_hat"][0], 0.5 * np.array(summary["phi_true"]))
    assert np.abs(log["phi_hat"][-1] - log["phi_hat"][0]).max() > 1e-3  # it adapted
    assert np.linalg.norm(log["q_true"][-1, 1:]) < 1e-8


def test_lyapunov_non_increasing(preset):
    summary, out = preset
    assert summary["lyapunov_max_increase"] <= 5e-6  # measured 2.7e-6 at dt = 1e-3
    V = load_signals(out)["V"]
    assert V[-1] < V[0]


def test_printed_K_w_breaks_7_26_and_V1_rises_briefly(preset):
    summary, out = preset
    assert summary["gain_conditions_7_26"]["satisfied"] is False
    with pytest.raises(GainConditionError, match="k_w3"):
        build_ch7(1.0, check_gains=True)
    log = load_signals(out)
    qv_dot_w = np.einsum("ij,ij->i", log["q_true"][:, 1:], log["twist"][:, 3:])  # (7-29)
    assert qv_dot_w.max() > 1e-4  # V1 of (7-28) increases (around t = 1.1-1.4 s)


def test_gains_satisfying_7_26_make_V1_decrease():
    built = build_ch7(3.0, K_w=(4.0, 2.0, 1000.0), check_gains=True)
    r = run_closed_loop(built.plant, built.camera, built.controller, 3.0, 1e-3, progress=False)
    assert r.status == "finished"
    truth = built.truth(r.log)
    q, w = truth["q_true"], r.log["twist"][:, 3:]
    assert np.einsum("ij,ij->i", q[:, 1:], w).max() < 0.0  # (7-33)
    assert np.diff(truth["V1"]).max() <= 1e-14


def test_gain_conditions_raise_when_broken():
    b = CalibrationBounds(**CH7["bounds"])
    ok = check_rotation_gains((4.0, 2.0, 1000.0), b)
    s = ok.split
    assert min(s.values()) > 0.0
    assert s["k_w21"] > ok.lower_bounds["k_w21"] and s["k_w31"] > ok.lower_bounds["k_w31"]
    assert s["k_w11"] + 2 == 4.0 and s["k_w21"] + s["k_w22"] + 1 == pytest.approx(2.0)
    with pytest.raises(GainConditionError, match="k_w1"):
        check_rotation_gains((2.0, 2.0, 1000.0), b)
    with pytest.raises(GainConditionError, match="k_w22"):
        check_rotation_gains((4.0, 1.0, 1000.0), b)
    with pytest.raises(GainConditionError, match="k_w3"):
        check_rotation_gains((4.0, 2.0, 85.0), b)
    with pytest.raises(GainConditionError, match="k_w31"):
        check_rotation_gains((4.0, 2.0, 1000.0), b, {"k_w21": 0.5, "k_w31": 600.0, "k_w32": 150})
    with pytest.raises(GainConditionError):
        TranslationGains((5.0, 5.0, 5.0), (np.ones(15), np.ones(12), np.ones(5)))
    with pytest.raises(GainConditionError):
        TranslationGains((5.0, -5.0, 5.0), (np.ones(15), np.ones(13), np.ones(5)))
    with pytest.raises(CameraParameterError):
        CalibrationBounds((150.0, 100.0), (100.0, 150.0), 5.0, 120.0, 120.0)
    arm = laws.uncalibrated((2.2, 1.5, 300.0), (0.001, 0.001, 0.5), (1e-3, 1e-3, 1e-3), 1e5,
                            0.25, check_gains=True)
    with pytest.raises(GainConditionError, match="k_w3"):
        with_law("arm-uncalibrated", arm).build(ScenarioOptions(robot="ur5", duration=1.0))


def test_controller_is_given_no_A():
    params = inspect.signature(UncalibratedServo).parameters
    assert "A" not in params and "A_hat" not in params
    built = REGISTRY["ch7-uncalibrated"].build(ScenarioOptions(duration=1.0))
    assert not any(isinstance(v, np.ndarray) and v.shape == (3, 3)
                   for v in vars(built.controller).values())


def test_degenerate_input_raises():
    A = CH7["A"]
    m_v = CH7["m_v"]
    pvs = project_directions(A, np.eye(3), m_v)
    line = np.array([[100.0, 100.0], [101.0, 101.0], [102.0, 102.0], [99.0, 101.5]])
    with pytest.raises(DegenerateFeaturesError):
        rotation_bar_from_vanishing_points(pvs, line)  # three collinear vanishing points
    with pytest.raises(DegenerateFeaturesError):
        rotation_bar_from_vanishing_points(pvs, np.repeat(pvs[:1], 4, axis=0))
    with pytest.raises(InsufficientFeaturesError):
        rotation_bar_from_vanishing_points(pvs[:3], pvs[:3])
    bad = pvs.copy()
    bad[2, 0] = np.nan
    with pytest.raises(InvalidMeasurementError):
        rotation_bar_from_vanishing_points(pvs, bad)
    with pytest.raises(DecompositionError, match="rotation"):  # not similar to a rotation
        rotation_bar_from_vanishing_points(pvs, 3.0 * (pvs - 100.0) + 100.0 + [[0, 0], [0, 0],
                                                                                 [0, 0], [5, 0]])
    ps = np.array(CH7["printed"]["p_star"])
    with pytest.raises(DecompositionError, match="det"):
        uncalibrated_homography(ps, ps, -np.eye(3))
    half_turn = A @ np.diag([-1.0, -1.0, 1.0]) @ np.linalg.inv(A)  # R = Rz(pi)
    with pytest.raises(DecompositionError, match="depth ratio"):
        uncalibrated_homography(ps, ps, half_turn)  # features contradict R_bar
    built = REGISTRY["ch7-uncalibrated"].build(ScenarioOptions(duration=1.0))
    ctrl = built.controller
    p = np.vstack((ps, pvs))
    with pytest.raises(InvalidMeasurementError):
        ctrl.update(p[:7], 0.0, 1e-3)  # a vanishing point missing
    p_nan = p.copy()
    p_nan[0, 1] = np.inf
    with pytest.raises(InvalidMeasurementError):
        ctrl.update(p_nan, 0.0, 1e-3)
    with pytest.raises(DegenerateFeaturesError):
        UncalibratedServo(np.vstack((line, pvs)), 4, ctrl.bounds, (4.0, 2.0, 1000.0),
                          ctrl.gains, ctrl.phi_hat)


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_arm_converges_without_A(run_once, robot):
    summary = run_once("arm-uncalibrated", robot=robot).summary
    assert summary["robot"] == robot
    assert summary["status"] == "converged"
    assert summary["final_pixel_error_px"] < 0.01
    assert summary["max_joint_limit_violation_rad"] == 0.0
    assert summary["gain_conditions_7_26"]["satisfied"] is True
    assert summary["max_pixel_error_px"] > 100.0  # a real motion, not a nudge
