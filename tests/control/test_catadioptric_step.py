"""The compiled step of the catadioptric law (Section 5.5, :func:`step_5`) against a plain
transcription of the Python update it replaced (its reconstruction on the sphere
included), tick after tick on perturbed pixels, random times and steps (relative
agreement: 1e-12); a rejected sample changes nothing; the scenarios run the compiled
loop and log the law's signals as the Python loop does."""

from __future__ import annotations

import copy
import math

import numpy as np
import pinocchio as pin
import pytest

from armservo.control.base import angular_velocity_3_19, depth_update, minimal_error_quaternion
from armservo.control.catadioptric import linear_velocity_5_37, step_5
from armservo.control.desired import desired_rotation_3_14
from armservo.errors import (
    DecompositionError,
    DegenerateFeaturesError,
    InvalidMeasurementError,
    PointsBehindCameraError,
)
from armservo.geometry.catadioptric import check_sphere_points
from armservo.geometry.catadioptric.sphere import _normalize_sphere_homography
from armservo.geometry.homography.decomposition import _decompose_homography
from armservo.geometry.homography.selection import _select_solution
from armservo.geometry.rotations import project_to_so3, quaternion_2_20
from armservo.scenarios import REGISTRY, ScenarioOptions
from armservo.sim.loop import CompiledTick, measure, run_closed_loop

N_TICKS = 150
CH5, ARM = "ch5-catadioptric", "arm-catadioptric"


class OldCatadioptric:
    """``CatadioptricTracker._update`` and ``SphereReconstructor.reconstruct`` before
    :func:`step_5`, on their own state."""

    def __init__(self, c):
        self.c, self.rec = c, copy.deepcopy(c.rec)
        self.rec.reset()
        self.z_hat = c.z_hat0

    def reconstruct(self, p):
        rec = self.rec
        s = rec.camera.lift(p)
        if s.shape[0] > 4:
            check_sphere_points(s, "current sphere points")
        H = _normalize_sphere_homography(rec.reference.homography(s, "current sphere points"),
                                         rec.s_ref, s)
        sols = _decompose_homography(H, rec.s_ref, rec.normal)
        R = project_to_so3(H) if len(sols) == 1 else \
            _select_solution(sols, rec.normal, rec.previous_R).R
        Hs = rec.s_ref @ H.T
        alpha = 1.0 / np.sqrt((Hs * Hs).sum(axis=1))  # (5-16)
        rec.previous_R = R
        return R, alpha, s

    def update(self, p, t, dt):
        c, g, i, n = self.c, self.c.gains, self.c.i, self.c.n_rows
        R, alpha, s = self.reconstruct(p)
        y, yd = c.desired._signal(t)
        p_d = np.column_stack((y[:n], y[n:2 * n]))
        q_d, w_cd = desired_rotation_3_14(y[2 * n + 3:], yd[2 * n + 3:])
        rho, rho_dot = y[2 * n:2 * n + 3], yd[2 * n:2 * n + 3]
        qt = minimal_error_quaternion(quaternion_2_20(R), q_d)  # (5-22)
        w_c = angular_velocity_3_19(g.K_w, qt, w_cd)  # (5-35)
        s_i = s[i]
        assert s_i[2] > 1e-6
        m_e = np.array((s_i[0] / s_i[2], s_i[1] / s_i[2], math.log(s_i[2])))  # (5-25)
        beta = float(alpha[i]) * c._zs_star / s_i[2]
        m_d = np.array((rho[0] / rho[2], rho[1] / rho[2], rho[2]))  # (5-26)
        e = np.array((m_e[0] - m_d[0], m_e[1] - m_d[1],
                      -math.log(beta) - math.log(rho[2])))  # (5-24)
        z_used = self.z_hat
        v_c, W = linear_velocity_5_37(beta, m_e, m_d, e, rho_dot, w_c, g.K_v, z_used)  # (5-37)
        self.z_hat = depth_update(z_used, g.gamma, e, W, dt)  # (5-38)
        off = np.degrees(np.arccos(np.clip(s[:, 2], -1.0, 1.0)))
        return (np.r_[v_c, w_c], e, qt, z_used, p_d, beta, m_e, off), np.r_[self.z_hat]


def _flat(values) -> np.ndarray:
    return np.concatenate([np.ravel(np.asarray(v, dtype=float)) for v in values])


def _fresh(built_once, name):
    """A fresh controller of the scenario and the pixels seen by a camera moved by the
    body twist ``xi``."""
    built = built_once(name, **({"robot": "ur5"} if name == ARM else {}))
    T_wc, X, D = built.plant.sense(0.0)

    def pixels(xi=None):
        return measure(built.camera, T_wc if xi is None else T_wc * pin.exp6(xi), X, D)

    return copy.deepcopy(built.controller), pixels


def test_the_tracker_runs_step_5(built_once):
    c, _ = _fresh(built_once, CH5)
    assert c.kernel is step_5
    assert c.log_shapes() == {"beta": (), "m_e": (3,), "off_axis_deg": (c.n_rows,)}


@pytest.mark.parametrize("name", [CH5, ARM])
def test_the_compiled_step_is_the_old_python_update(built_once, name):
    c, pixels = _fresh(built_once, name)
    old = OldCatadioptric(c)
    rng = np.random.default_rng(19)
    t, xi, worst = 0.0, np.zeros(6), 0.0
    for _ in range(N_TICKS):
        xi = xi + rng.normal(scale=3e-3, size=6)  # a random walk of the camera
        p = pixels(xi) + rng.normal(scale=0.5, size=pixels().shape)
        t += rng.uniform(0.0, 0.1)
        dt = rng.uniform(1e-4, 1e-2)
        out = c.update(p, t, dt)
        want, want_state = old.update(p, t, dt)
        got = _flat((out.twist, out.e, out.q_tilde, [out.z_hat], out.p_d,
                     *out.extra.values()))
        want = _flat(want)
        for a, b in ((got, want), (np.r_[c.z_hat], want_state)):
            worst = max(worst, float(np.abs(a - b).max() / max(1.0, np.abs(b).max())))
    assert worst <= 1e-12, worst


def _bad_samples(p, i, name):
    nan = p.copy()
    nan[1, 0] = np.nan
    coincide = p.copy()
    coincide[1] = coincide[0]
    far = p.copy()  # the feature's ray far off axis, behind the viewpoint's plane
    far[i] = p[i] + 1e5 * (p[i] - p.mean(axis=0)) / np.linalg.norm(p[i] - p.mean(axis=0))
    swap = p[[1, 0, *range(2, p.shape[0])]]
    return [(nan, 1e-3, InvalidMeasurementError), (p[:-1], 1e-3, InvalidMeasurementError),
            (coincide, 1e-3, DegenerateFeaturesError), (p, 1e300, InvalidMeasurementError),
            (far, 1e-3, DecompositionError), (swap, 1e-3, DecompositionError),
            *([(p[::-1].copy(), 1e-3, PointsBehindCameraError)] if name == CH5 else [])]


@pytest.mark.parametrize("name", [CH5, ARM])
def test_a_rejected_sample_leaves_the_state_unchanged(built_once, name):
    c, pixels = _fresh(built_once, name)
    p, twin = pixels(), copy.deepcopy(c)
    c.update(p, 0.1, 1e-3)
    twin.update(p, 0.1, 1e-3)
    for bad, dt, error in _bad_samples(p, c.i, name):
        before = [np.copy(a) for a in c.kernel_args]
        prior = c.rec.state()
        with pytest.raises(error):
            c.update(bad, 0.2, dt)
        for a, b in zip(c.kernel_args[:-1], before[:-1], strict=True):  # out is scratch
            np.testing.assert_array_equal(a, b)
        assert c.rec.state()[1] is prior[1]
    a, b = c.update(p, 0.3, 1e-3), twin.update(p, 0.3, 1e-3)
    np.testing.assert_array_equal(_flat((a.twist, a.e, a.q_tilde, a.p_d, *a.extra.values())),
                                  _flat((b.twist, b.e, b.q_tilde, b.p_d, *b.extra.values())))
    assert c.z_hat == twin.z_hat


def test_errors_keep_their_messages(built_once):
    c, pixels = _fresh(built_once, CH5)
    p = pixels()
    c.update(p, 0.0, 1e-3)
    with pytest.raises(InvalidMeasurementError, match="estimate z_hat"):
        c.update(p, 0.1, 1e300)
    q = p.copy()
    q[1] = q[0]
    with pytest.raises(DegenerateFeaturesError, match="current sphere points"):  # 4 rays
        c.update(q, 0.1, 1e-3)
    with pytest.raises(DecompositionError, match="depth ratios of both signs"):
        c.update(p[[1, 0, 2, 3]], 0.1, 1e-3)
    # the view reversed: the homography holds, the feature's ray is at z < 0
    assert c.camera.lift(p[::-1])[c.i, 2] < 0.0
    with pytest.raises(PointsBehindCameraError, match=f"feature {c.i + 1} reached z_i <= 0"):
        c.update(p[::-1].copy(), 0.1, 1e-3)


@pytest.mark.parametrize("name", [CH5, ARM])
def test_the_scenario_runs_the_compiled_loop_and_logs_as_the_python_loop(name, monkeypatch):
    logs = []
    kwargs = {"robot": "ur5"} if name == ARM else {}
    for compiled in (True, False):
        built = REGISTRY[name].build(ScenarioOptions(duration=0.2, **kwargs))
        assert CompiledTick.supports(built.plant, built.camera, built.controller) is True
        if not compiled:  # the Python loop: the controller's update, one call a tick
            monkeypatch.setattr(CompiledTick, "supports", staticmethod(lambda *a: False))
        r = run_closed_loop(built.plant, built.camera, built.controller, built.duration,
                            built.dt, progress=False)
        assert r.status == "finished"
        logs.append(r.log)
    for key in ("p", "twist", "e", "q_tilde", "z_hat", "p_d", "camera_pose",
                *built.controller.log_shapes()):
        a, b = logs[0][key], logs[1][key]
        assert np.all(np.isfinite(a)), key
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9, err_msg=key)
