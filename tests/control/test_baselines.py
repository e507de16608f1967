"""The classical baselines: their equations against transcriptions, convergence on the arm
scenarios, the two classical failure cases, and their errors."""

from __future__ import annotations

import cv2
import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from armservo.control.ibvs import (
    SIGMA_DAMP,
    SIGMA_STOP,
    ibvs_velocity,
    interaction_point,
    interaction_points,
)
from armservo.control.pbvs import feedforward_twist, pbvs_velocity
from armservo.control.vs_2_5d import interaction_2_5d, velocity_2_5d
from armservo.errors import (
    ConfigError,
    DegenerateFeaturesError,
    GainConditionError,
    InvalidMeasurementError,
    SingularInteractionError,
)
from armservo.geometry.planar_pose import planar_pose, target_frame
from armservo.geometry.rotations import quaternion_2_20, rotation_2_15, theta_u
from armservo.runner import run_scenario
from armservo.scenarios import REGISTRY, ScenarioOptions
from armservo.scenarios.baselines import CONTROLLERS, gains_for, law_for

RNG = np.random.default_rng(12)
DRAWS = 200


def _rotation() -> np.ndarray:
    return Rotation.from_rotvec(RNG.normal(size=3) * 0.8).as_matrix()


def _twist_motion(X: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """``X_dot`` of camera-frame points under the camera's body twist ``xi = (v, w)``."""
    return -xi[:3] - np.cross(xi[3:], X)


# --- the equations against transcriptions -----------------------------------------------------
def test_theta_u_is_the_rotation_vector():
    for _ in range(DRAWS):
        R = _rotation()
        q = quaternion_2_20(R)
        np.testing.assert_allclose(rotation_2_15(q), R, atol=1e-12)
        np.testing.assert_allclose(theta_u(q), Rotation.from_matrix(R.T).as_rotvec(),
                                   atol=1e-9)
    np.testing.assert_allclose(theta_u(np.array([0.0, 0.0, 0.0, 1.0])), [0.0, 0.0, np.pi])
    np.testing.assert_allclose(theta_u(np.array([1.0, 1e-10, 0.0, 0.0])), [2e-10, 0.0, 0.0])


def test_interaction_matrix_is_the_point_velocity():
    """``L_x xi`` is the rate of ``(x, y)`` under the twist (a finite difference)."""
    h = 1e-6
    for _ in range(DRAWS):
        X = RNG.uniform([-0.3, -0.3, 0.3], [0.3, 0.3, 1.5])
        xi = RNG.normal(size=6)
        X2 = X + h * _twist_motion(X, xi)
        rate = (X2[:2] / X2[2] - X[:2] / X[2]) / h
        L = interaction_point(X[0] / X[2], X[1] / X[2], X[2])
        np.testing.assert_allclose(L @ xi, rate, rtol=1e-4, atol=1e-5)
        L_v, L_w = interaction_2_5d(np.r_[X[:2] / X[2], 1.0], X[2])
        rate3 = np.r_[rate, (np.log(X2[2]) - np.log(X[2])) / h]
        np.testing.assert_allclose(L_v @ xi[:3] + L_w @ xi[3:], rate3, rtol=1e-4, atol=1e-5)


def test_ibvs_law_is_the_printed_one():
    for _ in range(DRAWS):
        m = np.column_stack((RNG.uniform(-0.4, 0.4, (4, 2)), np.ones(4)))
        Z = RNG.uniform(0.3, 1.2, 4)
        L = interaction_points(m, Z)
        L_np = np.vstack([[[-1 / z, 0, x / z, x * y, -(1 + x * x), y],
                           [0, -1 / z, y / z, 1 + y * y, -x * y, -x]]
                          for (x, y, _), z in zip(m, Z, strict=True)])
        np.testing.assert_allclose(L, L_np, rtol=1e-14, atol=1e-14)
        e, sd, lam = RNG.normal(size=8), RNG.normal(size=8), RNG.uniform(0.1, 5.0)
        v = ibvs_velocity(L, e, sd, lam)  # v = -lambda L^+ e + L^+ s_d_dot
        np.testing.assert_allclose(v, _damped_pinv(L_np) @ (-lam * e + sd), rtol=1e-9,
                                   atol=1e-10)
        if np.linalg.cond(L_np) < 0.1 / SIGMA_DAMP:  # well conditioned: the plain L^+
            np.testing.assert_allclose(v, np.linalg.lstsq(L_np, -lam * e + sd,
                                                          rcond=None)[0],
                                       rtol=1e-9, atol=1e-10)


def _damped_pinv(L: np.ndarray) -> np.ndarray:
    """``L^+`` with ``1 / s`` replaced by ``s / tau^2`` below ``tau = SIGMA_DAMP s_max``."""
    U, s, Vt = np.linalg.svd(L, full_matrices=False)
    tau = SIGMA_DAMP * s[0]
    return Vt.T @ np.diag(np.where(s >= tau, 1.0 / np.maximum(s, tau), s / tau ** 2)) @ U.T


def test_ibvs_inverse_is_damped_only_where_l_is_nearly_singular():
    """A rank-deficient L plus a tiny perturbation: the plain L^+ amplifies the
    perturbed direction by 1 / sigma; the damped one by at most 1 / (SIGMA_DAMP s_max)."""
    m = np.array([[0.1, 0.1, 1.0], [-0.1, 0.1, 1.0], [-0.1, -0.1, 1.0], [0.1, -0.1, 1.0]])
    L_cur = interaction_points(m, np.ones(4))
    m_rot = m.copy()
    m_rot[:, :2] *= -1.0  # the same square turned by 180 deg: the mean L loses rank
    L = 0.5 * (L_cur + interaction_points(m_rot, np.ones(4)))
    s = np.linalg.svd(L, compute_uv=False)
    assert s[-1] / s[0] < 1e-12  # singular
    L = L + 1e-9 * RNG.normal(size=L.shape)
    e = RNG.normal(size=8) * 0.05
    plain = np.linalg.pinv(L) @ (-1.5 * e)
    v = ibvs_velocity(L, e, np.zeros(8), 1.5)
    np.testing.assert_allclose(v, _damped_pinv(L) @ (-1.5 * e), rtol=1e-9, atol=1e-12)
    s = np.linalg.svd(L, compute_uv=False)
    assert np.linalg.norm(plain) > 1e5  # what the undamped law would command
    assert np.linalg.norm(v) <= np.linalg.norm(1.5 * e) / (SIGMA_DAMP * s[0]) + 1e-12
    assert np.linalg.norm(v) < 10.0


def test_2_5d_law_is_the_printed_one():
    for _ in range(DRAWS):
        m = np.r_[RNG.uniform(-0.4, 0.4, 2), 1.0]
        Z = RNG.uniform(0.3, 1.2)
        L_v, L_w = interaction_2_5d(m, Z)
        e, sd, w = RNG.normal(size=3), RNG.normal(size=3), RNG.normal(size=3)
        lam = RNG.uniform(0.1, 5.0)
        v = velocity_2_5d(L_v, L_w, e, sd, w, lam)
        np.testing.assert_allclose(L_v @ v + L_w @ w, -lam * e + sd, rtol=1e-9, atol=1e-10)


def test_pbvs_laws_are_the_printed_ones():
    for _ in range(DRAWS):
        R_E, t_E = _rotation(), RNG.normal(size=3)
        t_co, lam = RNG.uniform([-0.2, -0.2, 0.3], [0.2, 0.2, 1.0]), RNG.uniform(0.1, 3.0)
        t_do = R_E @ t_co + t_E
        tu = Rotation.from_matrix(R_E).as_rotvec()
        v, w = pbvs_velocity(R_E, t_E, t_co, t_do, lam, False)
        np.testing.assert_allclose(v, -lam * R_E.T @ t_E, atol=1e-12)
        np.testing.assert_allclose(w, -lam * tu, atol=1e-9)
        v, w = pbvs_velocity(R_E, t_E, t_co, t_do, lam, True)
        np.testing.assert_allclose(v, -lam * ((t_do - t_co) + np.cross(t_co, tu)), atol=1e-9)
        # the feedforward is Ad(E^-1) xi_d
        xi_d = RNG.normal(size=6)
        v_ff, w_ff = feedforward_twist(R_E, t_E, xi_d[:3], xi_d[3:])
        ad = pin.SE3(R_E, t_E).inverse().action
        np.testing.assert_allclose(np.r_[v_ff, w_ff], ad @ xi_d, atol=1e-12)


def test_planar_pose_is_the_pnp_pose():
    A = np.array([[800.0, 0.0, 320.0], [0.0, 780.0, 240.0], [0.0, 0.0, 1.0]])
    P = np.array([[0.06, 0.06, 0.0], [-0.06, 0.07, 0.0], [0.05, -0.06, 0.0],
                  [-0.06, -0.06, 0.0]]) @ _rotation().T + [0.3, 0.1, -0.2]
    R_t, c, model = target_frame(P)
    np.testing.assert_allclose((P - c) @ R_t[:, 2], 0.0, atol=1e-12)  # the plane's normal
    Xo = np.column_stack((model, np.zeros(4)))
    for _ in range(50):
        R, t = Rotation.from_rotvec(RNG.normal(size=3) * 0.4).as_matrix(), \
            RNG.uniform([-0.05, -0.05, 0.4], [0.05, 0.05, 0.8])
        Xc = Xo @ R.T + t
        p = np.ascontiguousarray(((Xc / Xc[:, 2:]) @ A.T)[:, :2])
        R2, t2 = planar_pose(A, model, p)
        np.testing.assert_allclose(R2, R, atol=1e-10)
        np.testing.assert_allclose(t2, t, atol=1e-10)
        ok, rv, tv = cv2.solvePnP(Xo, p, A, None, flags=cv2.SOLVEPNP_IPPE)
        assert ok
        np.testing.assert_allclose(cv2.Rodrigues(rv)[0], R2, atol=1e-6)
        np.testing.assert_allclose(tv.ravel(), t2, atol=1e-6)
    with pytest.raises(DegenerateFeaturesError):  # three of the points collinear
        planar_pose(A, model, np.array([[100.0, 100.0], [200.0, 200.0], [300.0, 300.0],
                                        [100.0, 300.0]]))
    with pytest.raises(ConfigError, match="plane"):
        target_frame(np.r_[P[:3], [[1.0, 2.0, 3.0]]])


# --- on the arm scenarios -----------------------------------------------------------------------
@pytest.mark.parametrize("robot", ["ur5", "panda"])
@pytest.mark.parametrize("controller", ["ibvs", "pbvs", "2.5d"])
def test_each_baseline_converges_on_arm_regulation(tmp_path, robot, controller):
    s = run_scenario("arm-regulation", robot=robot, controller=controller, out=tmp_path / "r",
                     progress=False, replay=False)
    assert s["status"] == "converged", s["status"]
    assert s["final_pixel_error_px"] < 0.1
    assert s["max_pixel_error_px"] > 100.0  # it came from far
    assert s["max_joint_limit_violation_rad"] == 0.0
    assert s["controller"] == controller and s["lambda" if controller != "2.5d"
                                                else "lambda_v"] == 1.5


def _run(tmp_path, scenario, controller, **kw) -> dict:
    return run_scenario(scenario, controller=controller, out=tmp_path / controller,
                        progress=False, replay=False, **kw)


def test_rotation_180(tmp_path):
    """Chaumette 1998: IBVS retreats the camera, Hu's law turns in place."""
    hu, ibvs = _run(tmp_path, "rotation-180", "hu"), _run(tmp_path, "rotation-180", "ibvs")
    assert abs(hu["turn_angle_deg"] - 180.0) < 1e-9
    assert hu["status"] == "converged" and hu["final_pixel_error_px"] < 0.1
    assert hu["camera_target_distance_growth"] <= 1.1
    assert hu["camera_target_distance_min_ratio"] >= 0.9
    assert ibvs["camera_target_distance_growth"] > 1.5 or ibvs["status"].startswith("stopped")
    assert "backed the camera away" in ibvs["outcome"] and "kept the camera within" in hu["outcome"]


V_BOUND = 10.0  # m/s


@pytest.mark.parametrize("interaction", [1, 2])
def test_ibvs_desired_or_mean_l_at_180_deg_is_bounded_or_a_typed_stop(interaction):
    """Before the damped inverse the mean L at 180 deg commanded 156 m/s and 539 rad/s
    on the second tick: now every commanded twist is below V_BOUND, or the run stops
    with SingularInteractionError (the mean L at tick 0: sigma ratio ~1e-16)."""
    from armservo.sim.loop import run_closed_loop

    b = REGISTRY["rotation-180"].build(ScenarioOptions(
        robot="ur5", controller="ibvs", gains=(("interaction", interaction),)))
    r = run_closed_loop(b.plant, b.camera, b.controller, b.duration, b.dt, progress=False)
    tw = r.log["twist"]
    if len(tw):
        assert float(np.linalg.norm(tw[:, :3], axis=1).max()) < V_BOUND
        assert float(np.linalg.norm(tw[:, 3:], axis=1).max()) < V_BOUND  # rad/s
    assert not r.status.startswith("stopped") or "OutOfView" in r.status \
        or "SingularInteractionError" in r.status, r.status
    if interaction == 2:  # exactly singular at the start
        assert r.status.startswith("stopped: SingularInteractionError"), r.status
        assert str(SIGMA_STOP) in r.status or f"{SIGMA_STOP:g}" in r.status
        with pytest.raises(SingularInteractionError, match="sigma_min"):
            b.controller.update(b.teaching.p0, 0.0, 1e-3)


def test_large_rotation_offaxis(tmp_path):
    """PBVS lets a feature leave the image (or reach its border), IBVS does not."""
    pbvs = _run(tmp_path, "large-rotation-offaxis", "pbvs")
    ibvs = _run(tmp_path, "large-rotation-offaxis", "ibvs")
    h = min(ibvs["image_size"])
    assert "OutOfView" in pbvs["status"] or pbvs["min_image_margin_px"] < 0.05 * h
    assert not ibvs["status"].startswith("stopped")
    assert ibvs["min_image_margin_px"] > 0.05 * h
    assert ibvs["final_pixel_error_px"] < 0.1
    assert "lost a feature" in pbvs["outcome"] or "border" in pbvs["outcome"]


# --- errors and state ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def built():
    return {c: REGISTRY["arm-tracking"].build(ScenarioOptions(controller=c, duration=0.05))
            for c in CONTROLLERS[1:]}


@pytest.mark.parametrize("controller", CONTROLLERS[1:])
def test_rejected_samples_change_nothing(built, controller):
    b = built[controller]
    c, p0 = b.controller, b.teaching.p0
    first = c.update(p0, 0.1, 1e-3)
    assert np.all(np.isfinite(first.twist)) and np.linalg.norm(first.twist) > 0
    bad = p0.copy()
    bad[1, 0] = np.nan
    with pytest.raises(InvalidMeasurementError):
        c.update(bad, 0.1, 1e-3)
    with pytest.raises(InvalidMeasurementError):
        c.update(p0[:3], 0.1, 1e-3)  # too few points
    again = c.update(p0, 0.1, 1e-3)
    np.testing.assert_array_equal(again.twist, first.twist)
    np.testing.assert_array_equal(again.p_d, first.p_d)


def test_unknown_names_and_bad_gains():
    sc = REGISTRY["arm-regulation"]
    with pytest.raises(ConfigError, match="unknown controller"):
        law_for(sc, "visp")
    with pytest.raises(ConfigError, match="needs a camera in hand"):
        law_for(REGISTRY["ch4-daisy-chain"], "ibvs")
    with pytest.raises(GainConditionError):
        law_for(sc, "ibvs").retuned({"lam": -1.0})
    with pytest.raises(ConfigError, match="unknown gain"):
        law_for(sc, "pbvs").retuned({"K_v": 2.0})
    with pytest.raises(ConfigError, match="interaction"):
        law_for(sc, "ibvs").retuned({"interaction": "sideways"})
    assert law_for(sc, "ibvs").retuned({"interaction": 2}).tunable == (
        "lam", "interaction", "z_star_hat0")
    assert gains_for("ch3-tracking", "ibvs")["lam"] == 25.0
    assert gains_for("arm-tracking", "2.5d") == {"lam_v": 1.5, "lam_w": 1.5}
