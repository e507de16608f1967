"""Section 3.5 reproduced: printed pixels, convergence and V (3-26)."""

import json

import numpy as np
import pytest

from armservo.geometry.camera import PinholeCamera
from armservo.runner import run_built
from armservo.scenarios import REGISTRY, ScenarioOptions
from armservo.scenarios.presets import SECTION_3_5
from armservo.sim.record import load_signals


def test_printed_pixels_reproduced_to_0_05_px(run_once):
    summary = run_once("ch3-tracking").summary
    for key in ("p", "p_star", "p_d"):
        got = np.array(summary["initial_pixels"][key])
        want = np.array(SECTION_3_5.printed[key])
        assert np.abs(got - want).max() < 0.05, key


def test_tracking_converges_with_printed_gains(run_once):
    run = run_once("ch3-tracking")
    summary, log = run.summary, run.log
    assert summary["status"] == "converged"
    assert summary["duration_s"] == pytest.approx(10.0)
    assert summary["final_rotation_error"] <= 1e-5
    assert summary["final_pixel_error_px"] <= 0.2
    qv = np.linalg.norm(log["q_tilde"][:, 1:], axis=1)
    t = log["t"]
    assert qv[np.searchsorted(t, 5.0)] < 1e-3  # rotation error decays like exp(-K_w t / 2)
    assert 1.5 * t[-1] > 2 * np.pi  # the desired plane turns more than 360 deg
    for name in ("pixels.png", "translation_error.png", "rotation_error.png",
                 "linear_velocity.png", "angular_velocity.png", "depth_estimate.png"):
        assert (run.out / name).stat().st_size > 10_000


def test_lyapunov_non_increasing(run_once):
    run = run_once("ch3-tracking")
    V = run.log["V"]
    assert V[-1] < 1e-2 * V[0]
    # V at the state and the estimate of the same tick: O(dt^2) increases only
    assert run.summary["lyapunov_max_increase"] <= 1e-6


def test_true_rotation_error_is_the_measured_one(run_once):
    log = run_once("ch3-tracking").log
    np.testing.assert_allclose(log["q_tilde_true"], log["q_tilde"], atol=1e-6)


def test_feedforward_from_images_matches_ground_truth(built_once):
    desired = built_once("ch3-tracking").controller.desired
    for t in np.linspace(0.5, 9.5, 19):
        # ground truth of Section 3.5: w_cd = [0, 0, 1.5] rad/s in F_d
        np.testing.assert_allclose(desired.sample(t).w_cd, [0.0, 0.0, 1.5], atol=2e-3)


def test_regulation_converges_below_1e_3_px(run_once):
    summary = run_once("ch3-regulation").summary
    assert summary["status"] == "converged"
    assert summary["final_pixel_error_px"] < 1e-3
    # the fast transient of K_v = 15 shows O(dt^2) discretization increases (README)
    assert summary["lyapunov_max_increase"] <= 2e-4


def test_lyapunov_increase_is_a_discretization_effect(run_once):
    coarse = run_once("ch3-regulation", duration=1.0).summary["lyapunov_max_increase"]
    fine = run_once("ch3-regulation", duration=1.0, dt=5e-4).summary["lyapunov_max_increase"]
    assert 0.0 < fine < coarse / 4.0  # at least O(dt^2)


def test_features_leaving_the_image_stop_the_run_and_keep_the_log(tmp_path):
    built = REGISTRY["ch3-tracking"].build(ScenarioOptions(duration=3.0))
    built.camera = PinholeCamera(SECTION_3_5.A, (1280, 740))  # the path dips below v = 740
    summary = run_built(built, out=tmp_path, replay=False, progress=False)
    assert summary["status"].startswith("stopped: FeaturesOutOfViewError")
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["status"] == summary["status"]
    log = load_signals(tmp_path)
    assert 0 < log["t"].size < 3001
