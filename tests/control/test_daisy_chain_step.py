"""The compiled Chapter 4 tick (step_4) against a plain transcription of the Python update
it replaced; a rejected sample changes no state; the scenarios run the compiled path and
log the law's own signals as the Python path does."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from transcriptions import PythonOnly

from armservo.control.base import angular_velocity_3_19, minimal_error_quaternion
from armservo.control.daisy_chain import DaisyChainTracker, step_4
from armservo.errors import (
    DecompositionError,
    DegenerateFeaturesError,
    InvalidMeasurementError,
)
from armservo.geometry.daisy_chain import DaisyChainReconstructor, normalized_homography
from armservo.geometry.homography import depth_ratios, known_normal_2_4
from armservo.geometry.rotations import quaternion_from_rotation
from armservo.scenarios import REGISTRY, ScenarioOptions
from armservo.sim.loop import CompiledTick, measure, run_closed_loop

DT = 1e-3


def _basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = n / np.linalg.norm(n)
    a1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    a1 /= np.linalg.norm(a1)
    return a1, np.cross(n, a1), n


def _known_normal(H: np.ndarray, n: np.ndarray, m_ref: np.ndarray):
    a1, a2, nn = _basis(n)
    status, _, R, t = known_normal_2_4(np.ascontiguousarray(H), nn, a1, a2, m_ref, 0.5)
    assert status == 0
    return R, t


def old_update_4(ctrl, z_hat: float, p: np.ndarray, t: float, dt: float):
    """The Python update before step_4, transcribed: the known-normal reconstruction of
    (4-35)-(4-40), (4-41)-(4-55) and the desired pixels in I, written out with numpy.
    Returns ``(twist, e, q~, p_d, p_rd, w_cd, z_prime_ratio, z_next)``."""
    ch, g, i, n = ctrl.chain, ctrl.gains, ctrl.i, ctrl.n

    def norm(A_inv, px):
        m = np.column_stack((px, np.ones(len(px)))) @ A_inv.T
        return m / m[:, 2:3]

    m, m_s = norm(ch.A1_inv, p[:n]), norm(ch.A1_inv, p[n:])  # (4-31)
    H_r = normalized_homography(m_s, ch.m_r_star)  # (4-38)
    H = normalized_homography(m_s, m)  # (4-35)
    Rt, _ = _known_normal(np.linalg.inv(H_r), ch.n_r_star, ch.m_r_star)
    R_r = Rt.T
    n_star = Rt @ ch.n_r_star
    x_hr = H_r @ n_star - R_r @ n_star
    R_bar, _ = _known_normal(H, n_star, m_s)
    alpha_r = depth_ratios(H_r, m_s, ch.m_r_star)
    alpha = depth_ratios(H, m_s, m)
    n_pi = R_bar @ n_star
    R_star = R_r.T @ ch.R_r_star  # (4-13)
    R = R_bar @ R_star
    R_prime = ch.R_r_star @ R_star.T @ R  # (4-1)
    nm = m @ n_pi
    c = alpha * (m_s @ n_star) / nm
    w = m @ R_r.T + np.outer(c * nm, x_hr)
    z_ratio = w[:, 2].copy()  # (4-40)
    m_prime = w / z_ratio[:, None]  # (4-39)
    d = ctrl.desired.sample(t)
    f = ctrl.desired.sample(t + ctrl.feedforward_lead * dt)
    q = quaternion_from_rotation(R_prime.T)  # (4-41)
    qt = minimal_error_quaternion(q, d.q_d)  # (4-44)
    w_c = angular_velocity_3_19(g.K_w, qt, f.w_cd)  # (4-52)
    ln_ratio = math.log(z_ratio[i] * alpha_r[i] / alpha[i])
    m_rd_i = ch.A2_inv @ np.array((d.p_ed[0], d.p_ed[1], 1.0))  # (4-32)
    m_ed_dot = ch.A2_inv @ np.array((f.p_ed_dot[0], f.p_ed_dot[1], 0.0))
    m_ed_dot[2] = f.p_ed_dot[2]
    e = np.array((m_prime[i, 0] - m_rd_i[0], m_prime[i, 1] - m_rd_i[1],
                  ln_ratio - d.p_ed[2]))  # (4-46), (4-47)
    L_inv = np.array(((1.0, 0.0, m_prime[i, 0]), (0.0, 1.0, m_prime[i, 1]), (0.0, 0.0, 1.0)))
    v_c = -math.exp(ln_ratio) * R_prime.T @ L_inv @ (g.K_v * e - z_hat * m_ed_dot) \
        - np.cross(w_c, ctrl.s_i)  # (4-54)
    z_next = z_hat + g.gamma * float(e @ -m_ed_dot) * dt  # (4-55)
    # the desired pixels in I
    m_rd = np.column_stack((d.p_d, np.ones(n))) @ ch.A2_inv.T
    H_rd = ch._ref_r(m_rd, "desired image")
    a = depth_ratios(H_rd, ch.m_r_star, m_rd)
    alpha_rd = a * (math.exp(-float(d.p_ed[2])) / a[i])  # (4-37)
    X_star = m_s / (m_s @ n_star)[:, None]
    z_r_star = X_star @ R_r[2] + x_hr[2]  # (4-22)
    X_I = (m_rd * (z_r_star / alpha_rd)[:, None] - x_hr) @ R_r
    pix = (X_I / X_I[:, 2:3]) @ ch.A1.T  # (4-31)
    p_d = np.vstack((pix[:, :2], p[n:]))
    return (np.r_[v_c, w_c], e, qt, p_d, d.p_d, f.w_cd, math.exp(ln_ratio), z_next)


def rel(got, want) -> float:
    got, want = np.asarray(got, float), np.asarray(want, float)
    return float(np.abs(got - want).max() / max(1.0, np.abs(want).max()))


def build(name: str = "ch4-daisy-chain", duration: float = 1.0):
    kw = {"robot": "ur5"} if name.startswith("arm") else {}
    return REGISTRY[name].build(ScenarioOptions(duration=duration, **kw))


def pixels(built, t: float) -> np.ndarray:
    T_wc, X, D = built.plant.sense(t)
    return measure(built.camera, T_wc, X, D)


@pytest.mark.parametrize("name", ["ch4-daisy-chain", "arm-daisy-chain"])
def test_the_compiled_tick_is_the_old_update_over_a_run(name):
    built = build(name)
    ctrl = built.controller
    z_hat = ctrl.z_hat0
    dt, worst = 5e-3, 0.0
    for k in range(200):
        t = k * dt
        p = pixels(built, t)
        twist, e, qt, p_d, p_rd, w_cd, zr, z_next = old_update_4(ctrl, z_hat, p, t, dt)
        out = ctrl.update(p, t, dt)
        worst = max(worst, rel(out.twist, twist), rel(out.e, e), rel(out.q_tilde, qt),
                    rel(out.p_d, p_d), rel(out.extra["p_rd"], p_rd),
                    rel(out.extra["w_cd"], w_cd), rel(out.extra["z_prime_ratio"], zr),
                    rel(out.z_hat, z_hat), rel(ctrl.z_hat, z_next))
        z_hat = z_next
        built.plant.apply(out.twist, dt)
    assert worst <= 1e-12, worst
    assert abs(z_hat - ctrl.z_hat0) > 1e-6  # it adapted


def bad_samples(ctrl, p: np.ndarray) -> dict:
    """Samples the controller must reject, with the error each raised before step_4."""
    n = ctrl.n
    nan = p.copy()
    nan[2, 1] = np.nan
    coincident = p.copy()
    coincident[1] = coincident[0]
    star_coincident = p.copy()
    star_coincident[n + 2] = star_coincident[n + 3]
    swapped = p.copy()  # pi* seen mirrored: no rotation fits the known normal
    swapped[n:] = p[n:][[1, 0, 2, 3]]
    return {"NaN": (nan, InvalidMeasurementError, "NaN"),
            "a row missing": (p[:-1], InvalidMeasurementError, ""),
            "coincident features": (coincident, DegenerateFeaturesError, "homography"),
            "coincident pi*": (star_coincident, DegenerateFeaturesError, "homography"),
            "mirrored pi*": (swapped, DecompositionError, ""),
            "huge dt": (p, InvalidMeasurementError, "estimate z_hat"),
            "huge z_hat": (p, InvalidMeasurementError, "twist")}


CASES = ["NaN", "a row missing", "coincident features", "coincident pi*", "mirrored pi*",
         "huge dt", "huge z_hat"]


def _tracker(case: str):
    """The scenario's tracker; for "huge dt" the literal sampled law (the feedforward at
    ``t``: at ``t + dt / 2`` a huge ``dt`` samples past the video, where it is zero)."""
    built = build()
    ctrl = built.controller
    if case == "huge dt":
        ctrl = DaisyChainTracker(ctrl.chain, ctrl.desired, ctrl.s_i, ctrl.gains, ctrl.z_hat0,
                                 feedforward_lead=0.0)
    return built, ctrl


@pytest.mark.parametrize("case", CASES)
def test_a_rejected_sample_changes_no_state(case):
    built, ctrl = _tracker(case)
    p = pixels(built, 0.0)
    ctrl.update(p, 0.0, DT)
    ctrl.update(p, DT, DT)
    bad, error, words = bad_samples(ctrl, p)[case]
    dt = 1e300 if case == "huge dt" else DT
    z0 = ctrl.z_hat
    if case == "huge z_hat":
        ctrl.z_hat = 1e305
    before, geo = ctrl.state.copy(), ctrl.geo.copy()
    with pytest.raises(error, match=re.escape(words) if words else None):
        ctrl.update(bad, 2 * DT, dt)
    np.testing.assert_array_equal(ctrl.state, before)
    np.testing.assert_array_equal(ctrl.geo, geo)
    if bad.shape == p.shape and np.isfinite(bad).all():  # the kernel itself keeps its state
        assert step_4(bad, 2 * DT, dt, *ctrl.kernel_args) != 0
        np.testing.assert_array_equal(ctrl.state, before)
        np.testing.assert_array_equal(ctrl.geo, geo)
    ctrl.z_hat = z0
    twin = _tracker(case)[1]  # the same ticks without the rejected one
    twin.update(p, 0.0, DT)
    twin.update(p, DT, DT)
    a, b = ctrl.update(p, 2 * DT, DT), twin.update(p, 2 * DT, DT)
    np.testing.assert_array_equal(a.twist, b.twist)
    np.testing.assert_array_equal(ctrl.state, twin.state)


def test_the_reconstructor_keeps_its_python_api():
    ctrl = build().controller
    built = build()
    p = pixels(built, 0.3)
    n = ctrl.n
    rec = ctrl.chain.reconstruct(p[:n], p[n:])
    out = ctrl.update(p, 0.3, DT)
    p_d = np.empty((n, 2))
    d = ctrl.desired.sample(0.3)
    ctrl.desired_pixels_in_I(rec, d.p_d, math.exp(-float(d.p_ed[2])), p_d)
    np.testing.assert_allclose(p_d, out.p_d[:n], rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", ["ch4-daisy-chain", "arm-daisy-chain"])
def test_the_decompose_branch_is_compiled_too(name):
    """Both branches of the chain in step_4: identical on exact data, the continuity prior
    kept by the kernel, and the Python reconstructor of that branch agrees."""
    built = build(name)
    ctrl = built.controller
    ch = ctrl.chain
    chain = DaisyChainReconstructor(ch.A1, ch.A2, ch.p_r_star, ch.R_r_star, branch="decompose")
    other = DaisyChainTracker(chain, ctrl.desired, ctrl.s_i, ctrl.gains, ctrl.z_hat0)
    n, worst = ctrl.n, 0.0
    for k in range(100):
        t = k * 5e-3
        p = pixels(built, t)
        a, b = ctrl.update(p, t, 5e-3), other.update(p, t, 5e-3)
        rec = chain.reconstruct(p[:n], p[n:])  # the Python path of the same branch
        worst = max(worst, rel(a.twist, b.twist), rel(a.p_d, b.p_d), rel(a.e, b.e),
                    rel(other.geo[7], rec.R_r), rel(other.geo[8], rec.R_bar))
        built.plant.apply(a.twist, 5e-3)
    assert worst <= 1e-9, worst
    assert other.state[1] == 1.0
    other.reset()
    assert other.state[1] == 0.0 and other.z_hat == ctrl.z_hat0


@pytest.mark.parametrize("name", ["ch4-daisy-chain", "arm-daisy-chain"])
def test_the_scenario_runs_compiled_and_logs_what_the_python_tick_logs(name):
    fast, slow = build(name), build(name)
    assert CompiledTick.supports(fast.plant, fast.camera, fast.controller)
    assert not CompiledTick.supports(slow.plant, slow.camera, PythonOnly(slow.controller))
    a = run_closed_loop(fast.plant, fast.camera, fast.controller, 1.0, fast.dt, progress=False)
    b = run_closed_loop(slow.plant, slow.camera, PythonOnly(slow.controller), 1.0, slow.dt,
                        progress=False)
    assert a.status == b.status == "finished" and a.steps == b.steps
    for key in a.log.columns:
        if key in ("t",) or not np.issubdtype(np.asarray(a.log[key]).dtype, np.floating):
            continue
        x, y = np.asarray(a.log[key]), np.asarray(b.log[key])
        assert x.shape == y.shape, key
        ok = np.isnan(x) == np.isnan(y)
        assert ok.all(), key
        diff = np.abs(np.where(ok & ~np.isnan(x), x - y, 0.0)).max()
        assert diff <= 1e-9 * max(1.0, np.nanmax(np.abs(y))), key
