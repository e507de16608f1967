"""Chapter 5: catadioptric camera model, sphere homography, controller and presets."""

import math

import numpy as np
import pinocchio as pin
import pytest

from armservo.control.catadioptric import matrix_Lv, matrix_Lvw
from armservo.errors import (
    CameraParameterError,
    DecompositionError,
    DegenerateFeaturesError,
    FeaturesOutOfViewError,
    InsufficientFeaturesError,
    InvalidMeasurementError,
    PointsBehindCameraError,
)
from armservo.geometry.camera import PinholeCamera
from armservo.geometry.catadioptric import (
    CatadioptricCamera,
    SphereReconstructor,
    check_sphere_points,
    normalize_sphere_homography,
    sphere_depth_ratios,
    sphere_homography,
)
from armservo.geometry.homography import decompose_homography
from armservo.geometry.rotations import rot_x, rot_y, rot_z
from armservo.robot import load_robot
from armservo.scenarios import REGISTRY, ScenarioOptions
from armservo.scenarios.arms import catadioptric_from_config
from armservo.scenarios.presets import CHAPTER_5, twist_5
from armservo.sim.motion import Motion
from armservo.sim.scene import points_in_frame


def pinhole_60deg() -> PinholeCamera:
    w, h = CHAPTER_5.resolution
    f = 0.5 * w / math.tan(math.radians(30.0))
    return PinholeCamera([[f, 0.0, 0.5 * w], [0.0, f, 0.5 * h], [0.0, 0.0, 1.0]], (w, h))

A_SKEW = np.array([[300.0, 2.5, 640.0], [0.0, 290.0, 512.0], [0.0, 0.0, 1.0]])


def directions(theta_max: float, n_theta: int = 300, n_phi: int = 121) -> np.ndarray:
    th, ph = np.meshgrid(np.linspace(0.0, theta_max, n_theta), np.linspace(0, 2 * np.pi, n_phi))
    return np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)],
                    axis=-1).reshape(-1, 3)


# --- camera model ---------------------------------------------------------------
@pytest.mark.parametrize("xi", [0.05, 0.3, 0.8, 1.0])
def test_lift_inverts_projection_over_the_whole_fov(xi):
    cam = CatadioptricCamera(A_SKEW, xi, (1280, 1024))
    d = directions(cam.rim_angle)
    assert np.degrees(cam.rim_angle) > 90.0 and np.count_nonzero(d[:, 2] < -0.01) > 100
    ranges = np.random.default_rng(0).uniform(0.05, 50.0, (len(d), 1))
    s = cam.lift(cam.project(d * ranges, check_bounds=False))  # (5-4), (5-17), then (5-6)
    assert np.abs(s - d).max() <= 1e-12
    # beyond the rim up to the model limit arccos(-xi) (check_bounds off)
    th = np.linspace(cam.rim_angle, cam.max_angle - 1e-4, 500)
    d2 = np.stack([np.sin(th) * np.cos(1.0), np.sin(th) * np.sin(1.0), np.cos(th)], axis=1)
    assert np.abs(cam.lift(cam.project(d2, check_bounds=False)) - d2).max() <= 1e-12


def test_projection_is_pointwise():
    cam = CatadioptricCamera(A_SKEW, 0.8, (1280, 1024))
    d = directions(cam.rim_angle, 40, 13) * 1.7
    big_uv = cam.project(d, check_bounds=False)
    small_uv = np.vstack([cam.project(d[k:k + 4], check_bounds=False)
                          for k in range(0, len(d) - 3, 4)])
    np.testing.assert_array_equal(small_uv, big_uv[:len(small_uv)])
    np.testing.assert_array_equal(
        np.vstack([cam.lift(big_uv[k:k + 4]) for k in range(0, len(d) - 3, 4)]),
        cam.lift(big_uv)[:len(small_uv)])
    with pytest.raises(FeaturesOutOfViewError):
        cam.project(np.array([[1.0, 0.0, -1.0], [0.0, 0.0, 1.0]]))  # 135 deg > rim
    with pytest.raises(InvalidMeasurementError):
        cam.lift(np.array([[math.inf, 0.0]]))


def test_projection_matches_the_unified_model_formulas():
    cam = CatadioptricCamera(A_SKEW, 0.8, (1280, 1024))
    X = np.array([[0.3, -0.2, 1.0], [1.0, 0.5, -0.2], [0.0, 0.0, 2.0]])
    L = np.linalg.norm(X, axis=1)
    m_p = np.column_stack((X[:, 0] / (X[:, 2] + 0.8 * L), X[:, 1] / (X[:, 2] + 0.8 * L),
                           np.ones(3)))  # (5-4)
    np.testing.assert_allclose(cam.project(X), (m_p @ A_SKEW.T)[:, :2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(cam.project(X)[2], [640.0, 512.0], atol=1e-12)


@pytest.mark.parametrize("xi", [0.0, -0.1, 1.0 + 1e-9, 2.0, math.nan, math.inf, "a", None])
def test_xi_out_of_range_raises(xi):
    with pytest.raises(CameraParameterError):
        CatadioptricCamera(A_SKEW, xi, (640, 480))


@pytest.mark.parametrize("A", [
    [[300.0, 0.0, 320.0], [1.0, 300.0, 240.0], [0.0, 0.0, 1.0]],  # not upper triangular
    [[-300.0, 0.0, 320.0], [0.0, 300.0, 240.0], [0.0, 0.0, 1.0]],  # negative focal
    [[300.0, 0.0, 320.0], [0.0, 300.0, 240.0], [0.0, 0.0, 2.0]],  # A[2,2] != 1
    [[300.0, 0.0], [0.0, 300.0]],  # wrong shape
    [[300.0, 0.0, math.nan], [0.0, 300.0, 240.0], [0.0, 0.0, 1.0]],
])
def test_bad_intrinsics_raise(A):
    with pytest.raises(CameraParameterError):
        CatadioptricCamera(A, 0.8, (640, 480))


def test_bad_resolution_and_rim_raise():
    with pytest.raises(CameraParameterError):
        CatadioptricCamera(A_SKEW, 0.8, (0, 480))
    with pytest.raises(CameraParameterError):  # beyond the model limit arccos(-0.8) = 143 deg
        CatadioptricCamera(A_SKEW, 0.8, (640, 480), rim_angle=math.radians(150.0))
    assert math.degrees(CatadioptricCamera(A_SKEW, 0.1, (9, 9)).rim_angle) == pytest.approx(
        math.degrees(math.acos(-0.1)) - 1.0)


def test_visible_region_and_typed_errors():
    cam = CatadioptricCamera(A_SKEW, 0.8, (1280, 1024), rim_angle=math.radians(105.0))

    def at(deg: float, r: float = 2.0) -> np.ndarray:
        a = math.radians(deg)
        return np.array([[r * math.sin(a), 0.0, r * math.cos(a)]])

    for deg in (0.0, 60.0, 95.0, 104.9):  # beyond a hemisphere: z < 0 is seen
        uv = cam.project(at(deg))
        assert cam.in_image(uv).all()
    with pytest.raises(FeaturesOutOfViewError):  # between the rim and the model limit
        cam.project(at(120.0))
    assert not cam.in_image(cam.project(at(120.0), check_bounds=False)).any()
    for deg in (143.2, 150.0, 180.0):  # z/L + xi <= 0: not imaged (5-6)
        with pytest.raises(PointsBehindCameraError):
            cam.project(at(deg), check_bounds=False)
    with pytest.raises(PointsBehindCameraError):  # at the viewpoint
        cam.project(np.zeros((1, 3)))
    A_small = np.array([[300.0, 0.0, 100.0], [0.0, 300.0, 100.0], [0.0, 0.0, 1.0]])
    narrow = CatadioptricCamera(A_small, 0.8, (200, 200))  # sensor smaller than the rim
    with pytest.raises(FeaturesOutOfViewError):
        narrow.project(at(60.0))
    with pytest.raises(InvalidMeasurementError):
        cam.project(np.array([[math.nan, 0.0, 1.0]]))
    assert math.degrees(narrow.half_fov()) < 60.0 < math.degrees(cam.half_fov())


# --- homography on the sphere (5-16) -------------------------------------------------
def _plane_scene(rng, beyond_hemisphere: bool):
    """Four points on a plane n*^T m = d* (in F*) and a current pose (R, x_f)."""
    n = np.array([0.2, -0.1, 1.0])
    n /= np.linalg.norm(n)
    d = 1.3
    u = np.cross(n, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    c = d * n
    O = np.array([c + 0.4 * (a * u + b * v) for a, b in
                  [(1.0, 1.0), (1.0, -0.8), (-1.2, 1.0), (-1.0, -1.0)]])
    R = rot_x(math.radians(105.0 if beyond_hemisphere else 30.0)) @ rot_z(0.7) @ rot_y(-0.3)
    x_f = np.array([0.1, 0.0, 0.0] if beyond_hemisphere else [0.3, -0.2, 0.4])
    return O, n, d, R, x_f


@pytest.mark.parametrize("beyond", [False, True])
def test_sphere_homography_decomposition_recovers_R_and_normal(beyond):
    cam = CatadioptricCamera(A_SKEW, 0.8, (1280, 1024), rim_angle=math.radians(140.0))
    O, n, d, R, x_f = _plane_scene(np.random.default_rng(0), beyond)
    m = O @ R.T + x_f  # (5-12)
    if beyond:
        assert np.all(m[:, 2] < 0.0)  # every current point behind the image plane (92-139 deg)
    p, p_star = cam.project(m, check_bounds=False), cam.project(O)
    s, s_ref = cam.lift(p), cam.lift(p_star)
    H = normalize_sphere_homography(sphere_homography(s_ref, s), s_ref, s)
    H_true = R + np.outer(x_f / d, n)  # (5-15)
    np.testing.assert_allclose(H, H_true, atol=1e-10)
    alpha_true = np.linalg.norm(O, axis=1) / np.linalg.norm(m, axis=1)  # L*/L
    np.testing.assert_allclose(sphere_depth_ratios(H, s_ref), alpha_true, rtol=1e-10)
    np.testing.assert_allclose(alpha_true[:, None] * (s_ref @ H.T), s, atol=1e-10)  # (5-16)
    # every candidate: exactly one of the four is the truth, and it is visible
    sols = decompose_homography(H, s_ref)
    assert len(sols) == 4
    errs = [max(np.abs(c.R - R).max(), np.abs(c.n - n).max()) for c in sols]
    best = int(np.argmin(errs))
    assert errs[best] <= 1e-9 and sols[best].visible
    assert sorted(errs)[1] > 1e-3
    n_visible = sum(c.visible for c in sols)
    rec = SphereReconstructor(cam, p_star, normal=n + np.array([0.05, 0.0, 0.0])).reconstruct(p)
    assert np.abs(rec.R - R).max() <= 1e-9
    assert np.abs(rec.n - n).max() <= 1e-9
    assert np.abs(rec.t - x_f / d).max() <= 1e-9
    np.testing.assert_allclose(rec.alpha, alpha_true, rtol=1e-9)
    if n_visible == 2:  # no prior and two visible candidates: the ambiguity raises
        with pytest.raises(DecompositionError, match="two physically valid"):
            SphereReconstructor(cam, p_star).reconstruct(p)
    else:  # the visibility test alone decides
        assert np.abs(SphereReconstructor(cam, p_star).reconstruct(p).R - R).max() <= 1e-9


def test_degenerate_sphere_points_raise():
    s = np.array([[0, 0, 1.0], [0.6, 0, 0.8], [0, 0.6, 0.8], [-0.6, -0.48, 0.64]])
    check_sphere_points(s)
    with pytest.raises(InsufficientFeaturesError):
        sphere_homography(s[:3], s[:3])
    with pytest.raises(DegenerateFeaturesError):  # duplicate rays
        check_sphere_points(np.vstack((s[:3], s[1])))
    col = np.array([[0.6, 0, 0.8], [0, 0, 1.0], [-0.6, 0, 0.8], [0, 0.6, 0.8]])  # 3 in xz-plane
    with pytest.raises(DegenerateFeaturesError):
        check_sphere_points(col)
    with pytest.raises(InvalidMeasurementError):  # not unit rays
        check_sphere_points(2.0 * s)


# --- controller ----------------------------------------------------------------------
def test_Lv_Lvw_are_the_perspective_open_loop():
    rng = np.random.default_rng(3)
    m = np.array([rng.normal(), rng.normal(), 1.0])
    w = rng.normal(size=3)
    # (5-32)-(5-34): d/dt m_e from m_bar_dot = m_bar^x w with m_bar = z m, z = 1
    np.testing.assert_allclose(matrix_Lvw(m[0], m[1]) @ w, matrix_Lv(m[0], m[1]) @ np.cross(m, w),
                               atol=1e-14)


def test_closed_loop_translation_error_5_39_with_exact_depth():
    """With z*-hat = z*, (5-37) (with 1/beta_i) gives z* e_dot = -K_v e on the true error."""
    built = REGISTRY["ch5-catadioptric"].build(ScenarioOptions(duration=2.0))
    ctrl, cam, O = built.controller, built.camera, built.teaching.rig.world_points
    ctrl.z_hat = built.extra_summary["z_star_true"]
    ctrl.gains = type(ctrl.gains)(ctrl.gains.K_w, ctrl.gains.K_v, 0.0)  # freeze the estimate
    t, h = 0.5, 1e-3
    T = built.teaching.rig.start
    p = cam.project(points_in_frame(T.inverse(), O))
    out = ctrl.update(p, t, h)
    poses = {}
    for k in (-1, 1):
        poses[k] = T * pin.exp6(pin.Motion(out.twist * k * h))
    e_true = {}
    # desired pose from its scripted body twist (ground truth of the desired sequence)
    Td0 = built.teaching.rig.desired_start
    path = [Td0 * T_rel for T_rel in Motion(twist=twist_5).poses(int(round((t + 2 * h) / h)), h)]
    i = ctrl.i
    for k in (-1, 0, 1):
        Tc = T if k == 0 else poses[k]
        m = Tc.actInv(O[i])
        md = path[int(round(t / h)) + k].actInv(O[i])
        e_true[k] = np.array([m[0] / m[2] - md[0] / md[2], m[1] / m[2] - md[1] / md[2],
                              math.log(m[2] / md[2])])
    np.testing.assert_allclose(out.e, e_true[0], atol=1e-6)
    e_dot = (e_true[1] - e_true[-1]) / (2 * h)
    z_star = built.extra_summary["z_star_true"]
    np.testing.assert_allclose(z_star * e_dot, -ctrl.gains.K_v * e_true[0],
                               atol=2e-3 * np.abs(e_true[0]).max() + 1e-5)
    # the printed (5-37), beta_i instead of 1/beta_i, does not close the loop (5-39)
    beta = out.extra["beta"]
    printed = np.concatenate((out.twist[:3] * beta * beta, out.twist[3:]))
    e_pr = {}
    for k in (-1, 1):
        m = (T * pin.exp6(pin.Motion(printed * k * h))).actInv(O[i])
        md = path[int(round(t / h)) + k].actInv(O[i])
        e_pr[k] = np.array([m[0] / m[2] - md[0] / md[2], m[1] / m[2] - md[1] / md[2],
                            math.log(m[2] / md[2])])
    residual = z_star * (e_pr[1] - e_pr[-1]) / (2 * h) + ctrl.gains.K_v * e_true[0]
    assert abs(beta - 1.0) > 0.5 and np.abs(residual).max() > 1.0


# --- preset ----------------------------------------------------------------------------
def test_features_start_far_outside_a_pinhole_fov(run_once, built_once):
    summary = run_once("ch5-catadioptric").summary
    off = np.array(summary["initial_off_axis_deg"])
    assert off.min() >= 70.0 and off.max() > 90.0  # one even behind the image plane
    assert summary["pinhole_60deg_features_seen"] == 0
    built = built_once("ch5-catadioptric", duration=1.0)
    rig = built.teaching.rig
    m0 = points_in_frame(rig.start.inverse(), rig.world_points)
    pin60 = pinhole_60deg()
    assert math.degrees(pin60.half_fov()) < 40.0
    with pytest.raises((FeaturesOutOfViewError, PointsBehindCameraError)):
        pin60.project(m0)
    front = m0[m0[:, 2] > 0]
    assert not pin60.in_image(pin60.project(front, check_bounds=False)).any()
    built.camera.project(m0)  # the catadioptric camera sees all four
    assert built.camera.model == "catadioptric" and built.camera.xi == CHAPTER_5.other["xi"]


def test_preset_converges_as_a_tracking_preset(run_once):
    run = run_once("ch5-catadioptric")
    summary, log = run.summary, run.log
    assert summary["status"] == "converged"
    assert summary["duration_s"] == pytest.approx(10.0)
    assert summary["final_rotation_error"] <= 1e-5
    assert summary["final_pixel_error_px"] <= 0.2
    assert summary["max_pixel_error_px"] > 100.0  # it really started far away
    # the measured error (5-24) is the true one
    assert np.abs(log["e"] - log["e_true"]).max() < 1e-6


def test_lyapunov_non_increasing(run_once):
    run = run_once("ch5-catadioptric")
    assert run.summary["lyapunov_max_increase"] <= 1e-6
    assert run.log["V"][-1] < 0.6 * run.log["V"][0]


def test_feedforward_from_images_matches_ground_truth(built_once):
    desired = built_once("ch5-catadioptric").controller.desired
    for t in np.linspace(0.5, 9.5, 19):
        np.testing.assert_allclose(desired.sample(t).w_cd, twist_5(t)[3:], atol=2e-3)


# --- arm --------------------------------------------------------------------------------
@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_arm_catadioptric_converges(run_once, robot):
    summary = run_once("arm-catadioptric", robot=robot).summary
    assert summary["status"] == "converged"
    assert summary["final_pixel_error_px"] < 0.01
    assert summary["max_joint_limit_violation_rad"] == 0.0
    assert summary["camera_model"] == "catadioptric" and summary["xi"] == 0.8


def test_arm_camera_uses_a_catadioptric_config(tmp_path):
    from armservo.robot.config import shipped_robot_configs

    text = shipped_robot_configs()["ur5"].read_text()
    text = text.replace('model = "pinhole"', 'model = "catadioptric"\nxi = 0.6')
    path = tmp_path / "ur5_cata.toml"
    path.write_text(text)
    assert catadioptric_from_config(load_robot(str(path))).xi == 0.6
    assert catadioptric_from_config(load_robot("ur5")).xi == 0.8  # pinhole: its A, xi 0.8
