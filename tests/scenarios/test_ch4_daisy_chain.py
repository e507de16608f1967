"""Chapter 4 (daisy chaining, moving camera): printed pixels, geometry, controller, scenarios."""

import math

import numpy as np
import pinocchio as pin
import pytest

from armservo.control.daisy_chain import (
    DaisyChainTracker,
    interaction_Lv_prime,
    translation_error,
)
from armservo.control.quaternion_tracking import TrackingGains
from armservo.errors import (
    CameraParameterError,
    ConfigError,
    DecompositionError,
    DegenerateFeaturesError,
    GainConditionError,
    GeometryError,
    InsufficientFeaturesError,
    InvalidMeasurementError,
)
from armservo.geometry.daisy_chain import (
    DaisyChainReconstructor,
    decompose_with_normal,
    depths_from_known_patch,
    quaternion_441_from_rotation,
    reconstruct_m_prime,
    rotation_from_quaternion_441,
)
from armservo.geometry.homography import decompose_homography
from armservo.geometry.rotations import (
    angular_velocity_from_quaternion_rate,
    error_quaternion,
    rotation_from_quaternion,
    skew,
)
from armservo.robot import VelocityResolver
from armservo.runner import run_built
from armservo.scenarios import REGISTRY, ScenarioOptions
from armservo.scenarios.presets import SECTION_4_7, ch4_rotation

RNG = np.random.default_rng(4)
A1 = np.array([[1545.1, 0.0, 640.0], [0.0, 1545.1, 512.0], [0.0, 0.0, 1.0]])
A2 = np.array([[900.0, 3.0, 420.0], [0.0, 880.0, 300.0], [0.0, 0.0, 1.0]])  # with skew
S = SECTION_4_7.other["s"]


def ch4_points(R, x, s):
    """Points ``x + R s_i`` of a patch in a camera frame, (4-2)-(4-4)."""
    return s @ np.asarray(R).T + np.asarray(x, dtype=float)


# --- printed numbers of Section 4.7 ----------------------------------------------------
@pytest.fixture(scope="module")
def built(built_once):
    return built_once("ch4-daisy-chain")


def test_printed_pixels_reproduced(built):
    got = built.initial_pixels
    assert list(got) == ["p", "p_star", "p_r_star", "p_rd"]
    for key in ("p_star", "p_r_star", "p_rd"):
        d = np.abs(np.array(got[key]) - np.array(SECTION_4_7.printed[key]))
        assert d.max() < 0.1, key  # the print's precision
    # p(0): the printed pose misses the printed pixels by up to 4.34 px (point 3)
    d = np.linalg.norm(np.array(got["p"]) - np.array(SECTION_4_7.printed["p"]), axis=1)
    assert 2.0 < d.max() < 4.5
    res = built.extra_summary["printed_pixel_residual_px"]
    assert res["p"] == pytest.approx(d.max())


def test_initial_depth_estimate_from_reference_image(built):
    # z_r1* = 4.0 m: p_r* and the known s_i give it (A2 of Section 4.7)
    assert built.extra_summary["z_star_hat0"] == pytest.approx(4.0, abs=1e-9)
    assert built.extra_summary["z_star_true"] == pytest.approx(4.0, abs=1e-12)


def test_feedforward_from_the_desired_video_matches_the_printed_twist(built):
    desired = built.controller.desired
    for t in np.linspace(0.5, 24.5, 25):
        w = desired.sample(t).w_cd  # (4-50) from the fitted video, in F_d
        # the video was integrated with a zero-order hold: w_cd(t - dt/2) to O(dt^2)
        s = 0.1 * math.sin(t - 5e-4)
        np.testing.assert_allclose(w, [s, s, 0.5], atol=2e-6)


# --- the (4-41) quaternion convention ------------------------------------------------------
def _literal_441(q):
    q0, qv = q[0], np.asarray(q[1:])
    return (q0 * q0 - qv @ qv) * np.eye(3) + 2 * np.outer(qv, qv) + 2 * q0 * skew(qv)  # (4-41)


def test_quaternion_convention_of_4_41():
    for _ in range(20):
        q = RNG.normal(size=4)
        q /= np.linalg.norm(q)
        R = rotation_from_quaternion_441(q)
        np.testing.assert_allclose(R, _literal_441(q), atol=1e-14)
        # (4-41) is the transpose of (2-15), i.e. (2-15) of the conjugate
        np.testing.assert_allclose(R, rotation_from_quaternion(q).T, atol=1e-14)
        np.testing.assert_allclose(R, rotation_from_quaternion(q * [1, -1, -1, -1]), atol=1e-14)
        q2 = quaternion_441_from_rotation(R)
        assert q2[0] >= 0.0
        np.testing.assert_allclose(q2, q * np.sign(q[0]), atol=1e-12)
        np.testing.assert_allclose(_literal_441(q2), R, atol=1e-12)
        # the two conventions differ: (2-15) of q is not R unless qv = 0
        assert np.abs(rotation_from_quaternion(q) - R).max() > 1e-3


def test_error_quaternion_4_44_gives_R_tilde_4_43():
    for _ in range(20):
        Rp = rotation_from_quaternion(RNG.normal(size=4))
        Rd = rotation_from_quaternion(RNG.normal(size=4))
        q, qd = quaternion_441_from_rotation(Rp), quaternion_441_from_rotation(Rd)
        q0, qv, d0, dv = q[0], q[1:], qd[0], qd[1:]
        qt = np.r_[q0 * d0 + qv @ dv, d0 * qv - q0 * dv + np.cross(qv, dv)]  # (4-44)
        np.testing.assert_allclose(error_quaternion(q, qd), qt, atol=1e-14)
        # (4-43): R~ = R'^T R_rd = (q~0^2 - q~v.q~v) I + 2 q~v q~v^T - 2 q~0 [q~v]x (2-15)
        np.testing.assert_allclose(rotation_from_quaternion(qt), Rp.T @ Rd, atol=1e-12)


def test_angular_velocity_4_50_is_the_body_rate_of_F_d():
    R0 = rotation_from_quaternion(RNG.normal(size=4))
    w = np.array([0.3, -0.2, 0.5])
    h = 1e-6
    q = quaternion_441_from_rotation(R0)
    qn = quaternion_441_from_rotation(R0 @ pin.exp3(w * h))  # R_dot = R [w]x: body rate
    qp = quaternion_441_from_rotation(R0 @ pin.exp3(-w * h))
    qn, qp = qn * np.sign(qn @ q), qp * np.sign(qp @ q)
    np.testing.assert_allclose(angular_velocity_from_quaternion_rate(q, (qn - qp) / (2 * h)), w,
                               atol=1e-8)


# --- geometry (4-35)-(4-40) ----------------------------------------------------------------
def _random_scene(rng):
    """Random poses of F*, F (seen by I) and I_R, with everything in front of the cameras."""
    T_R_star = pin.SE3(ch4_rotation(80.0) @ pin.exp3(rng.normal(size=3) * 0.3),
                       np.array([-0.5, 0.8, 4.0]) + rng.normal(size=3) * 0.3)
    T_I_star = pin.SE3(ch4_rotation(-20.0) @ pin.exp3(rng.normal(size=3) * 0.3),
                       np.array([0.8, 0.5, 3.5]) + rng.normal(size=3) * 0.3)
    T_I_F = pin.SE3(ch4_rotation(40.0) @ pin.exp3(rng.normal(size=3) * 0.4),
                    np.array([-0.5, 0.3, 4.0]) + rng.normal(size=3) * 0.3)
    return T_R_star, T_I_star, T_I_F


def _pix(A, T):
    m = ch4_points(T.rotation, T.translation, S)
    return ((m / m[:, 2:3]) @ A.T)[:, :2], m


@pytest.mark.parametrize("branch", ["known-normal", "decompose"])
def test_daisy_chain_reconstruction_exact_on_synthetic_data(branch):
    rng = np.random.default_rng(7)
    for _ in range(25):
        T_R_star, T_I_star, T_I_F = _random_scene(rng)
        p_r_star, _ = _pix(A2, T_R_star)
        p_star, mb_star = _pix(A1, T_I_star)
        p, mb = _pix(A1, T_I_F)
        chain = DaisyChainReconstructor(A1, A2, p_r_star, T_R_star.rotation, branch=branch)
        rec = chain.reconstruct(p, p_star)
        T_R_I = T_R_star * T_I_star.inverse()
        T_R_F = T_R_I * T_I_F
        mp = ch4_points(T_R_F.rotation, T_R_F.translation, S)
        n_star = T_I_star.rotation[:, 2] * np.sign(T_I_star.rotation[:, 2] @ mb_star[0])
        d_star = n_star @ mb_star[0]
        tol = 1e-9
        np.testing.assert_allclose(rec.m_prime, mp / mp[:, 2:3], atol=tol)  # (4-39)
        np.testing.assert_allclose(rec.z_ratio, mp[:, 2] / mb[:, 2], atol=tol)  # (4-40)
        np.testing.assert_allclose(rec.R_prime, T_R_F.rotation, atol=tol)  # (4-1)
        np.testing.assert_allclose(rec.R_r, T_R_I.rotation, atol=tol)
        np.testing.assert_allclose(rec.R_star, T_I_star.rotation, atol=tol)
        np.testing.assert_allclose(rec.R, T_I_F.rotation, atol=tol)
        np.testing.assert_allclose(rec.R_bar, T_I_F.rotation @ T_I_star.rotation.T, atol=tol)
        np.testing.assert_allclose(rec.n_star, n_star, atol=tol)
        np.testing.assert_allclose(rec.x_hr, T_R_I.translation / d_star, atol=tol)  # (4-30)
        np.testing.assert_allclose(rec.alpha, mb_star[:, 2] / mb[:, 2], atol=tol)
        z_r = ch4_points(T_R_star.rotation, T_R_star.translation, S)[:, 2]  # z_ri*
        np.testing.assert_allclose(rec.alpha_r, mb_star[:, 2] / z_r, atol=tol)
        n = T_I_F.rotation @ T_I_star.rotation.T @ n_star  # normal of pi in I
        np.testing.assert_allclose(rec.n, n, atol=tol)
        np.testing.assert_allclose(rec.R_n, rec.R_bar.T, atol=tol)
        # (4-15), (4-14) with s_2i = s_1i, scaled as in (4-30)
        R_bar = T_I_F.rotation @ T_I_star.rotation.T
        x_bar_f = T_I_F.translation - R_bar @ T_I_star.translation
        x_bar_n = T_I_star.translation - R_bar.T @ T_I_F.translation
        np.testing.assert_allclose(rec.x_h, x_bar_f / d_star, atol=tol)
        np.testing.assert_allclose(rec.x_nh, x_bar_n / (n @ mb[0]), atol=tol)
        # ln(z_i'/z_ri*) of Section 4.5
        for i in range(4):
            assert rec.log_z_prime_over_z_r_star(i) == pytest.approx(
                math.log(mp[i, 2] / z_r[i]), abs=tol)


def test_m_prime_formula_4_39_4_40_directly():
    rng = np.random.default_rng(3)
    T_R_star, T_I_star, T_I_F = _random_scene(rng)
    T_R_I = T_R_star * T_I_star.inverse()
    mb_star = ch4_points(T_I_star.rotation, T_I_star.translation, S)
    mb = ch4_points(T_I_F.rotation, T_I_F.translation, S)
    n_star = -T_I_star.rotation[:, 2]
    if n_star @ mb_star[0] < 0:
        n_star = -n_star
    d_star = n_star @ mb_star[0]
    n = T_I_F.rotation @ T_I_star.rotation.T @ n_star
    m_prime, z_ratio = reconstruct_m_prime(T_R_I.rotation, T_R_I.translation / d_star,
                                           mb_star[:, 2] / mb[:, 2], n_star, n,
                                           mb_star / mb_star[:, 2:3], mb / mb[:, 2:3])
    mp = mb @ T_R_I.rotation.T + T_R_I.translation  # (4-12)
    np.testing.assert_allclose(m_prime, mp / mp[:, 2:3], atol=1e-12)
    np.testing.assert_allclose(z_ratio, mp[:, 2] / mb[:, 2], atol=1e-12)


def test_branch_choice_against_every_candidate():
    """The physics picks the true solution among all decompositions; the others differ."""
    rng = np.random.default_rng(11)
    for _ in range(10):
        T_R_star, T_I_star, T_I_F = _random_scene(rng)
        p_r_star, _ = _pix(A2, T_R_star)
        p_star, _ = _pix(A1, T_I_star)
        p, _ = _pix(A1, T_I_F)
        chain = DaisyChainReconstructor(A1, A2, p_r_star, T_R_star.rotation, branch="decompose")
        rec = chain.reconstruct(p, p_star)
        R_r_true = (T_R_star * T_I_star.inverse()).rotation
        cands = decompose_homography(rec.H_r, rec.m_star)
        assert len(cands) == 4
        visible = [c for c in cands if c.visible]
        assert len(visible) == 2  # cheirality leaves two: the normal must decide
        # (R, t, n) and (R, -t, -n) share R; of the two visible ones exactly one is true
        errs = sorted(np.abs(c.R - R_r_true).max() for c in visible)
        assert errs[0] < 1e-9 and errs[1] > 1e-3
        np.testing.assert_allclose(rec.R_r, R_r_true, atol=1e-9)
        # the closed form with the known normal gives the same branch
        Rt, _ = decompose_with_normal(np.linalg.inv(rec.H_r), chain.n_r_star, chain.m_r_star)
        np.testing.assert_allclose(Rt.T, rec.R_r, atol=1e-9)
        R_bar_true = T_I_F.rotation @ T_I_star.rotation.T
        cg = [c for c in decompose_homography(rec.H, rec.m_star) if c.visible]
        assert len(cg) == 2
        errs = sorted(np.abs(c.R - R_bar_true).max() for c in cg)
        assert errs[0] < 1e-9 and errs[1] > 1e-3
        np.testing.assert_allclose(rec.R_bar, R_bar_true, atol=1e-9)


def test_depths_from_known_patch():
    rng = np.random.default_rng(5)
    T_R_star, _, _ = _random_scene(rng)
    p, m = _pix(A2, T_R_star)
    np.testing.assert_allclose(depths_from_known_patch(A2, p, S), m[:, 2], atol=1e-9)


# --- bad input ---------------------------------------------------------------------------
def test_bad_input_raises_typed_errors(built):
    T_R_star, T_I_star, T_I_F = _random_scene(np.random.default_rng(1))
    p_r_star, _ = _pix(A2, T_R_star)
    p_star, _ = _pix(A1, T_I_star)
    p, _ = _pix(A1, T_I_F)
    chain = DaisyChainReconstructor(A1, A2, p_r_star, T_R_star.rotation)
    bad = p.copy()
    bad[2, 0] = np.nan
    with pytest.raises(InvalidMeasurementError):
        chain.reconstruct(bad, p_star)
    with pytest.raises(InsufficientFeaturesError):
        chain.reconstruct(p[:3], p_star)
    with pytest.raises(InvalidMeasurementError):
        chain.reconstruct(p, np.vstack((p_star, p_star[:1] + 5.0)))
    collinear = np.array([[100.0, 100.0], [200.0, 200.0], [300.0, 300.0], [120.0, 400.0]])
    with pytest.raises(DegenerateFeaturesError):
        chain.reconstruct(collinear, p_star)
    dup = p.copy()
    dup[1] = dup[0]
    with pytest.raises(DegenerateFeaturesError):
        chain.reconstruct(dup, p_star)
    with pytest.raises(CameraParameterError):
        DaisyChainReconstructor(A1 * [[1, 1, 1], [1, -1, 1], [1, 1, 1]], A2, p_r_star,
                                T_R_star.rotation)
    with pytest.raises(ConfigError):
        DaisyChainReconstructor(A1, A2, p_r_star, 2.0 * T_R_star.rotation)
    with pytest.raises(ConfigError):
        DaisyChainReconstructor(A1, A2, p_r_star, T_R_star.rotation, branch="guess")
    with pytest.raises(DecompositionError):
        decompose_with_normal(np.diag([3.0, 1.0, 1.0]), np.array([0.0, 0.0, 1.0]),
                              np.array([[0.0, 0.0, 1.0]]))
    ctrl = built.controller
    with pytest.raises(InvalidMeasurementError):
        ctrl.update(p, 0.0, 1e-3)  # only pi: pi* rows missing
    with pytest.raises(GainConditionError):
        TrackingGains(np.array([1.0, -1.0, 1.0]), np.full(3, 5.0), 20.0)
    with pytest.raises(ConfigError):
        DaisyChainTracker(ctrl.chain, ctrl.desired, S[0], ctrl.gains, z_star_hat0=-1.0)
    with pytest.raises(InvalidMeasurementError):
        DaisyChainTracker(ctrl.chain, ctrl.desired, np.array([0.0, np.nan, 0.0]), ctrl.gains, 4.0)
    # every error above is a GeometryError or a ConfigError, none a bare ValueError
    assert issubclass(InvalidMeasurementError, GeometryError)


def test_translation_error_4_46():
    e, m_e, m_ed = translation_error(np.array([0.1, -0.2, 1.0]), 0.3, (0.05, 0.1), -0.1)
    np.testing.assert_allclose(m_e, [0.1, -0.2, 0.3])
    np.testing.assert_allclose(m_ed, [0.05, 0.1, -0.1])
    np.testing.assert_allclose(e, [0.05, -0.3, 0.4])
    L = interaction_Lv_prime(np.array([0.1, -0.2, 1.0]))  # L_v' of (4-51)
    np.testing.assert_allclose(np.linalg.inv(L), [[1, 0, 0.1], [0, 1, -0.2], [0, 0, 1]])


# --- the Section 4.7 preset, run once ---------------------------------------------------------
def test_preset_rotation_converges_with_printed_gains(run_once):
    run = run_once("ch4-daisy-chain")
    summary, log = run.summary, run.log
    assert summary["duration_s"] == pytest.approx(25.0)
    assert summary["status"] in ("converged", "finished")
    assert summary["final_rotation_error"] <= 1e-5
    qv = np.linalg.norm(log["q_tilde"][:, 1:], axis=1)
    t = log["t"]
    # (4-53) with K_w = 1 from 120 deg: tan(theta/4) = tan(30 deg) exp(-t/2)
    k = np.searchsorted(t, 20.0)
    assert qv[k] == pytest.approx(2 * math.tan(math.radians(30)) * math.exp(-10.0), rel=0.05)


def test_preset_translation_and_pixels(run_once):
    run = run_once("ch4-daisy-chain")
    summary, log = run.summary, run.log
    # e -> 0 like z~ m_ed_dot / K_v: the depth estimate converges slowly with the
    # printed gamma = 20 (time constant ~600 s), so the pixel error plateaus near 1 px
    assert summary["final_translation_error"] < 1e-3
    assert summary["final_pixel_error_px"] < 1.5
    assert summary["max_pixel_error_px"] > 800  # 879 px at t = 0
    # the controller's desired pixels in camera I match their ground truth
    assert log["p_d_true_error"].max() < 1e-4
    # rows 4-7 (pi*) are not controlled: zero error by definition
    assert np.abs(log["p"][:, 4:] - log["p_d"][:, 4:]).max() == 0.0


def test_preset_lyapunov_non_increasing(run_once):
    run = run_once("ch4-daisy-chain")
    assert run.summary["lyapunov_max_increase"] <= 1e-9
    assert run.log["V"][-1] < 1e-3 * run.log["V"][0]


# --- the arm scenario ---------------------------------------------------------------------------
@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_arm_daisy_chain_converges_without_limit_violation(run_once, robot):
    run = run_once("arm-daisy-chain", robot=robot)
    summary = run.summary
    assert summary["status"] == "converged"
    assert summary["final_pixel_error_px"] < 0.01
    assert summary["max_joint_limit_violation_rad"] == 0.0
    assert summary["lyapunov_max_increase"] <= 1e-9
    assert summary["joint_limit_made_lyapunov_increase"] is False
    assert list(summary["initial_pixels"]) == ["p", "p_star", "p_r_star", "p_rd"]
    assert run.log["p_d_true_error"].max() < 0.01


def test_arm_flags_a_lyapunov_increase_while_a_joint_bound_is_active(tmp_path):
    """A joint boxed in to +-2 mrad cannot realise the twist: V rises and it is flagged."""
    b = REGISTRY["arm-daisy-chain"].build(ScenarioOptions(robot="ur5", duration=2.0))
    arm = b.plant.body
    robot = arm.robot
    robot.q_min[0], robot.q_max[0] = arm.q[0] - 2e-3, arm.q[0] + 2e-3
    robot._bq_min = robot.q_min[robot.bounded_q_idx]
    robot._bq_max = robot.q_max[robot.bounded_q_idx]
    robot._bq_min_list, robot._bq_max_list = robot._bq_min.tolist(), robot._bq_max.tolist()
    arm.resolver = VelocityResolver(robot, arm.frame_id, 1e-3)
    summary = run_built(b, out=tmp_path, replay=False, progress=False)
    assert summary["max_joint_limit_violation_rad"] == 0.0
    assert summary["joint_limit_active_ticks"] > 1000
    assert summary["joint_limit_made_lyapunov_increase"] is True
    assert summary["lyapunov_increase_with_active_bound_ticks"] > 0
