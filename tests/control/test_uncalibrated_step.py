"""The compiled Chapter 7 tick (step_7) against a plain transcription of the Python update
it replaced; a rejected sample changes no state; the scenario runs the compiled path and
logs the law's own signals as the Python path does."""

from __future__ import annotations

import re

import numpy as np
import pytest
from transcriptions import PythonOnly

from armservo.control.uncalibrated import step_7
from armservo.control.uncalibrated_regressor import (
    N_PARAMETERS,
    regressor_row1,
    regressor_row2,
    regressor_row3,
)
from armservo.errors import (
    DecompositionError,
    DegenerateFeaturesError,
    InvalidMeasurementError,
)
from armservo.geometry.uncalibrated import (
    measurable_quaternion,
    rotation_bar_from_vanishing_points,
    uncalibrated_homography,
)
from armservo.scenarios import REGISTRY, ScenarioOptions
from armservo.sim.loop import CompiledTick, measure, run_closed_loop

DT = 1e-3


def old_update_7(ctrl, phi: np.ndarray, p: np.ndarray, dt: float):
    """The Python update before step_7, transcribed: the measurement by the public
    stage-by-stage functions, then (7-25), (7-21), (7-22), (7-35) written out and the
    Euler step of (7-36). Returns ``(twist, e, q_bar, alpha, phi_next)``."""
    n, i, p_star = ctrl.n, ctrl.i, ctrl.p_star
    R_bar = rotation_bar_from_vanishing_points(p_star[n:], p[n:])  # (7-7)-(7-12)
    q_bar = measurable_quaternion(R_bar)  # (7-16), (7-17)
    _, alpha = uncalibrated_homography(p_star[:n], p[:n], R_bar)  # Appendix E
    a, K_v = alpha[i], ctrl.gains.K_v
    w = -ctrl.K_w * q_bar[1:]  # (7-25)
    e = np.r_[p[i] - p_star[i], -np.log(a)]  # (7-21), (7-22)
    phi1, phi2, phi3 = np.split(phi, np.cumsum(N_PARAMETERS)[:2])
    u, v = p[i]
    Y3 = np.array(regressor_row3(u, v, *w))  # (7-35), rows 3, 2, 1
    vc3 = (K_v[2] * e[2] + Y3 @ phi3) / a
    Y2 = np.array(regressor_row2(u, v, a, *w, vc3))
    vc2 = (K_v[1] * e[1] + Y2 @ phi2) / a
    Y1 = np.array(regressor_row1(u, v, a, *w, vc2, vc3))
    vc1 = (K_v[0] * e[0] + Y1 @ phi1) / a
    Gamma = np.concatenate(ctrl.gains.Gamma)
    phi_next = phi + Gamma * np.r_[Y1, Y2, Y3] * np.repeat(e, N_PARAMETERS) * dt  # (7-36)
    return np.r_[vc1, vc2, vc3, w], e, q_bar, alpha, phi_next


def rel(got, want) -> float:
    got, want = np.asarray(got, float), np.asarray(want, float)
    return float(np.abs(got - want).max() / max(1.0, np.abs(want).max()))


def build(name: str = "ch7-uncalibrated", duration: float = 1.0):
    kw = {"robot": "ur5"} if name.startswith("arm") else {}
    return REGISTRY[name].build(ScenarioOptions(duration=duration, **kw))


def pixels(built, t: float) -> np.ndarray:
    T_wc, X, D = built.plant.sense(t)
    return measure(built.camera, T_wc, X, D)


def test_the_compiled_tick_is_the_old_update_over_a_run():
    built = build()
    ctrl = built.controller
    phi = ctrl.phi_hat0.copy()
    dt, worst = 5e-3, 0.0  # larger steps than the scenario's: phi_hat moves further
    for k in range(300):
        p = pixels(built, k * dt)
        twist, e, q_bar, alpha, phi_next = old_update_7(ctrl, phi, p, dt)
        out = ctrl.update(p, k * dt, dt)
        worst = max(worst, rel(out.twist, twist), rel(out.e, e), rel(out.q_tilde, q_bar),
                    rel(out.extra["q_bar"], q_bar), rel(out.extra["alpha"], alpha),
                    rel(out.extra["phi_hat"], phi), rel(ctrl.phi_hat_tick, phi),
                    rel(ctrl._phi, phi_next))
        assert np.isnan(out.z_hat)
        np.testing.assert_array_equal(out.p_d, ctrl.p_star)
        phi = phi_next
        built.plant.apply(out.twist, dt)
    assert worst <= 1e-12, worst
    assert rel(phi, ctrl.phi_hat0) > 1e-3  # it adapted


def bad_samples(ctrl, p: np.ndarray) -> dict:
    """Samples the controller must reject, with the error each raised before step_7."""
    n = ctrl.n
    nan = p.copy()
    nan[2, 1] = np.nan
    coincident = p.copy()
    coincident[1] = coincident[0]
    not_rotation = p.copy()
    not_rotation[n:] = 3.0 * (p[n:] - 100.0) + 100.0
    not_rotation[-1, 0] += 5.0
    half_turn = p.copy()  # the vanishing points turned by pi about the image centre ...
    c = p[n:].mean(0)
    half_turn[n:] = 2.0 * c - p[n:]  # ... the features not: negative depth ratios
    return {"NaN": (nan, InvalidMeasurementError, "NaN"),
            "a row missing": (p[:-1], InvalidMeasurementError, ""),
            "coincident features": (coincident, DegenerateFeaturesError, "current features"),
            "not a rotation": (not_rotation, DecompositionError, "tr(R_bar)"),
            "features against R_bar": (half_turn, DecompositionError, ""),
            "huge dt": (p, InvalidMeasurementError, "estimate _phi")}


@pytest.mark.parametrize("case", ["NaN", "a row missing", "coincident features",
                                  "not a rotation", "features against R_bar", "huge dt"])
def test_a_rejected_sample_changes_no_state(case):
    built = build()
    ctrl = built.controller
    p = pixels(built, 0.0)
    ctrl.update(p, 0.0, DT)
    ctrl.update(p, DT, DT)
    bad, error, words = bad_samples(ctrl, p)[case]
    dt = 1e300 if case == "huge dt" else DT
    before = (ctrl._phi.copy(), ctrl.phi_hat_tick.copy())
    with pytest.raises(error, match=re.escape(words) if words else None):
        ctrl.update(bad, 2 * DT, dt)
    np.testing.assert_array_equal(ctrl._phi, before[0])
    np.testing.assert_array_equal(ctrl.phi_hat_tick, before[1])
    if bad.shape == p.shape and np.isfinite(bad).all():  # the kernel itself keeps its state
        assert step_7(bad, 2 * DT, dt, *ctrl.kernel_args) != 0
        np.testing.assert_array_equal(ctrl._phi, before[0])
        np.testing.assert_array_equal(ctrl.phi_hat_tick, before[1])
    twin = build().controller  # the same ticks without the rejected one
    twin.update(p, 0.0, DT)
    twin.update(p, DT, DT)
    a, b = ctrl.update(p, 2 * DT, DT), twin.update(p, 2 * DT, DT)
    np.testing.assert_array_equal(a.twist, b.twist)
    np.testing.assert_array_equal(ctrl._phi, twin._phi)


@pytest.mark.parametrize("name", ["ch7-uncalibrated", "arm-uncalibrated"])
def test_the_scenario_runs_compiled_and_logs_what_the_python_tick_logs(name):
    fast, slow = build(name), build(name)
    assert CompiledTick.supports(fast.plant, fast.camera, fast.controller)
    assert not CompiledTick.supports(slow.plant, slow.camera, PythonOnly(slow.controller))
    a = run_closed_loop(fast.plant, fast.camera, fast.controller, 1.0, fast.dt, progress=False)
    b = run_closed_loop(slow.plant, slow.camera, PythonOnly(slow.controller), 1.0, slow.dt,
                        progress=False)
    assert a.status == b.status == "finished" and a.steps == b.steps
    for key in ("p", "twist", "e", "q_tilde", "phi_hat", "alpha", "q_bar"):
        assert not np.isnan(a.log[key]).any(), key
        assert np.abs(a.log[key] - b.log[key]).max() <= 1e-9 * max(
            1.0, np.abs(b.log[key]).max()), key
