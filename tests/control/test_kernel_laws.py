"""The compiled steps of the camera-to-hand law (Section 3.4, :func:`step_3_4`) and of the
calibration-error law (Chapter 6, :func:`step_6`) against a plain transcription of the
Python updates they replaced, tick after tick on perturbed pixels, random times and
steps (relative agreement: 1e-12); a rejected sample changes nothing; the scenarios run
the compiled loop and log the laws' own signals as the Python loop does."""

from __future__ import annotations

import copy
import math

import numpy as np
import pinocchio as pin
import pytest

from armservo import status as st
from armservo.control.base import angular_velocity_3_19, depth_update, minimal_error_quaternion
from armservo.control.camera_to_hand import linear_velocity_3_38, patch_point_update_3_40
from armservo.control.quaternion_tracking import interaction_3_18, translation_error_3_6
from armservo.errors import (
    DecompositionError,
    DegenerateFeaturesError,
    InvalidMeasurementError,
)
from armservo.geometry.linalg3 import adjugate, dot
from armservo.geometry.projective import _normalized_coordinates
from armservo.geometry.rotations import quaternion_2_20
from armservo.geometry.vanishing import QuaternionEstimator, double_eigenvalue
from armservo.scenarios import REGISTRY, ScenarioOptions
from armservo.sim.loop import CompiledTick, measure, run_closed_loop

N_TICKS = 150
EYE, CH6 = "ch3-eye-to-hand", "ch6-calibration-error"


# --- the Python updates replaced by the compiled steps, transcribed ----------------------
class OldCameraToHand:
    """``CameraToHandTracker._update`` before :func:`step_3_4`, on its own state."""

    def __init__(self, c):
        self.c, self.rec = c, copy.deepcopy(c.rec)
        self.rec.reset()
        self.z_hat, self.s_hat = c.z_hat0, c.s_hat0.copy()

    def update(self, p, t, dt):
        c, g, i = self.c, self.c.gains, self.c.i
        rec = self.rec.reconstruct(p)
        d = c.desired.sample(t)
        R = rec.R @ c.R_star  # (3-30)
        qt = minimal_error_quaternion(quaternion_2_20(R.T @ c.R_star), d.q_d)  # (3-33)
        w_e = angular_velocity_3_19(g.K_w, qt, d.w_cd)  # (3-37)
        alpha_i = float(rec.alpha[i])
        e = translation_error_3_6(p[i], alpha_i, d.p_ed)  # (3-6)
        L_v = interaction_3_18(c.A, rec.m[i])  # (3-18)
        s_used, z_used = self.s_hat.copy(), self.z_hat
        v_e = linear_velocity_3_38(R, L_v, alpha_i, e, d.p_ed_dot, g.K_v, z_used, w_e,
                                   s_used)  # (3-38)
        self.z_hat = depth_update(z_used, g.gamma, e, -d.p_ed_dot, dt)  # (3-39)
        self.s_hat = patch_point_update_3_40(s_used, alpha_i, c.Gamma, w_e, R, L_v, e,
                                             dt)  # (3-40)
        return (np.r_[v_e, w_e], e, qt, z_used, d.p_d, s_used), np.r_[self.z_hat, self.s_hat]


class OldCalibrationError:
    """``CalibrationErrorController._update`` before :func:`step_6`, on its own state
    (with the scale (6-6) as it was: ``np.linalg.det`` and ``@``)."""

    def __init__(self, c):
        self.c, self.estimator = c, QuaternionEstimator(c.quaternion_sign)

    def update(self, p, t, dt):
        c, N, i = self.c, self.c.N, self.c.i
        m = _normalized_coordinates(c.A_hat_inv, p[:N])  # (6-1)
        M_f = c.features.homography(m, "current features")  # (6-4)
        R_hat = c.rotation.rotation(p[N:])  # (6-9)-(6-13)
        q_hat = self.estimator.update(R_hat)  # (6-22), (6-23)
        assert abs(np.linalg.det(R_hat) - 1.0) < 1e-6
        status, mu = double_eigenvalue(adjugate(R_hat) @ M_f)  # (6-6)
        assert status == st.OK
        ratio = (1.0 / mu) * dot(M_f[2], c.m_star[i])  # (6-4)
        e_hat = ratio * m[i] - c.m_star[i]  # (6-37)
        twist = np.r_[c.gains.K_v * e_hat, -c.gains.K_w * q_hat[1:]]  # (6-36), (6-33)
        return (twist, e_hat, q_hat, math.nan, c.p_d, ratio), self.estimator.u.copy()


def _flat(values) -> np.ndarray:
    return np.concatenate([np.ravel(np.asarray(v, dtype=float)) for v in values])


def _fresh(built_once, name):
    """A fresh controller of the scenario and a function of the pixels seen by a camera
    moved by the body twist ``xi`` (world points, then directions)."""
    built = built_once(name)
    T_wc, X, D = built.plant.sense(0.0)

    def pixels(xi=None):
        return measure(built.camera, T_wc if xi is None else T_wc * pin.exp6(xi), X, D)

    return copy.deepcopy(built.controller), pixels


STATE = {EYE: lambda c: np.r_[c.z_hat, c.s_hat], CH6: lambda c: c.estimator.u.copy()}
OLD = {EYE: OldCameraToHand, CH6: OldCalibrationError}
NOISE = {EYE: 0.5, CH6: 1e-3}  # px (Chapter 6's two homographies must agree: RANK_ONE_TOL)


@pytest.mark.parametrize("name", [EYE, CH6])
def test_the_compiled_step_is_the_old_python_update(built_once, name):
    c, pixels = _fresh(built_once, name)
    old = OLD[name](c)
    rng = np.random.default_rng(19)
    t, xi, worst = 0.0, np.zeros(6), 0.0
    for _ in range(N_TICKS):
        xi = xi + rng.normal(scale=3e-3, size=6)  # a random walk of the camera
        p = pixels(xi) + rng.normal(scale=NOISE[name], size=pixels().shape)
        t += rng.uniform(0.0, 0.1)
        dt = rng.uniform(1e-4, 1e-2)
        out = c.update(p, t, dt)
        (want, want_state) = old.update(p, t, dt)
        got = _flat((out.twist, out.e, out.q_tilde, [out.z_hat], out.p_d,
                     *out.extra.values()))
        want = _flat(want)
        assert np.array_equal(np.isnan(got), np.isnan(want))
        for a, b in ((got, want), (STATE[name](c), want_state)):
            a, b = a[~np.isnan(b)], b[~np.isnan(b)]
            worst = max(worst, float(np.abs(a - b).max() / max(1.0, np.abs(b).max())))
    assert worst <= 1e-12, worst


def _bad_samples(p, name):
    nan = p.copy()
    nan[1, 0] = np.nan
    coincide = p.copy()
    coincide[1] = coincide[0]
    line = p.copy()  # the patch's points or the vanishing points on a line
    line[-4:] = [[10.0, 10.0], [20.0, 20.0], [30.0, 30.0], [40.0, 40.0]]
    return [(nan, 1e-3, InvalidMeasurementError), (p[:-1], 1e-3, InvalidMeasurementError),
            (coincide, 1e-3, DegenerateFeaturesError), (line, 1e-3, DegenerateFeaturesError),
            *([(p, 1e300, InvalidMeasurementError)] if name == EYE else [])]


@pytest.mark.parametrize("name", [EYE, CH6])
def test_a_rejected_sample_leaves_the_state_unchanged(built_once, name):
    c, pixels = _fresh(built_once, name)
    p, twin = pixels(), copy.deepcopy(c)
    c.update(p, 0.1, 1e-3)
    twin.update(p, 0.1, 1e-3)
    for bad, dt, error in _bad_samples(p, name):
        before = [np.copy(a) for a in c.kernel_args]
        with pytest.raises(error):
            c.update(bad, 0.2, dt)
        for a, b in zip(c.kernel_args[:-1], before[:-1], strict=True):  # out is scratch
            np.testing.assert_array_equal(a, b)
    a, b = c.update(p, 0.3, 1e-3), twin.update(p, 0.3, 1e-3)
    np.testing.assert_array_equal(_flat((a.twist, a.e, a.q_tilde, a.p_d)),
                                  _flat((b.twist, b.e, b.q_tilde, b.p_d)))
    np.testing.assert_array_equal(STATE[name](c), STATE[name](twin))


def test_errors_keep_their_messages(built_once):
    c, pixels = _fresh(built_once, EYE)
    p = pixels()
    c.update(p, 0.0, 1e-3)
    with pytest.raises(InvalidMeasurementError, match="estimate z_hat"):
        c.update(p, 0.1, 1e300)
    q = p.copy()
    q[1] = q[0]
    with pytest.raises(DegenerateFeaturesError, match="points 1 and 2 coincide"):
        c.update(q, 0.1, 1e-3)
    c6, pixels6 = _fresh(built_once, CH6)
    p6 = pixels6()
    q = p6.copy()
    q[4:] = [[10.0, 10.0], [20.0, 20.0], [30.0, 30.0], [40.0, 40.0]]
    with pytest.raises(DegenerateFeaturesError, match="current vanishing points"):
        c6.update(q, 0.0, 1e-3)
    q = p6.copy()
    q[:4] = q[[1, 0, 2, 3]]  # the features swapped: another homography, same R_hat
    with pytest.raises(DecompositionError):
        c6.update(q, 0.0, 1e-3)


@pytest.mark.parametrize("name", [EYE, CH6])
def test_the_scenario_runs_the_compiled_loop_and_logs_as_the_python_loop(name, monkeypatch):
    logs = []
    for compiled in (True, False):
        built = REGISTRY[name].build(ScenarioOptions(duration=0.2))
        assert CompiledTick.supports(built.plant, built.camera, built.controller) is True
        if not compiled:  # the Python loop: the controller's update, one call a tick
            monkeypatch.setattr(CompiledTick, "supports", staticmethod(lambda *a: False))
        r = run_closed_loop(built.plant, built.camera, built.controller, built.duration,
                            built.dt, progress=False)
        assert r.status == "finished"
        logs.append(r.log)
    # the two loops integrate the plant differently: 1e-12 apart after 200 ticks
    for key in ("p", "twist", "e", "q_tilde", "p_d", *built.controller.log_shapes()):
        a, b = logs[0][key], logs[1][key]
        assert np.all(np.isfinite(a)), key
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9, err_msg=key)
