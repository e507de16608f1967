"""Section 3.5 reproduced: printed pixels, convergence and a non-increasing V (3-26)."""

import json

import numpy as np
import pytest

from armservo.geometry.camera import PinholeCamera
from armservo.runner import run_built, run_scenario
from armservo.scenarios import REGISTRY, ScenarioOptions
from armservo.scenarios.dissertation import CH3


@pytest.fixture(scope="module")
def tracking(tmp_path_factory):
    out = tmp_path_factory.mktemp("ch3-tracking")
    return run_scenario("ch3-tracking", out=out, replay=False, progress=False), out


def test_printed_pixels_reproduced_to_0_05_px(tracking):
    summary, _ = tracking
    for key in ("p", "p_star", "p_d"):
        got = np.array(summary["initial_pixels"][key])
        want = np.array(CH3["printed"][key])
        assert np.abs(got - want).max() < 0.05, key


def test_tracking_converges_with_printed_gains(tracking):
    summary, out = tracking
    assert summary["status"] == "converged"
    assert summary["duration_s"] == pytest.approx(10.0)
    assert summary["final_rotation_error"] <= 1e-5
    assert summary["final_pixel_error_px"] <= 0.2
    log = np.load(out / "signals.npz")
    qv = np.linalg.norm(log["q_tilde"][:, 1:], axis=1)
    t = log["t"]
    # rotation error decays like exp(-K_w t / 2) per (3-20)
    assert qv[np.searchsorted(t, 5.0)] < 1e-3
    # the desired plane turns more than 360 deg over the run (w_cd = 1.5 rad/s)
    assert 1.5 * t[-1] > 2 * np.pi
    assert (out / "summary.json").exists()
    for name in (
        "pixels.png",
        "translation_error.png",
        "rotation_error.png",
        "linear_velocity.png",
        "angular_velocity.png",
        "depth_estimate.png",
    ):
        assert (out / name).stat().st_size > 10_000


def test_lyapunov_non_increasing(tracking):
    summary, out = tracking
    V = np.load(out / "signals.npz")["V"]
    assert V[-1] < 1e-2 * V[0]
    assert summary["lyapunov_max_increase"] <= 1e-6


def test_feedforward_from_images_matches_ground_truth():
    built = REGISTRY["ch3-tracking"].build(ScenarioOptions(duration=10.0))
    desired = built.controller.desired
    for t in np.linspace(0.5, 9.5, 19):
        s = desired.sample(t)
        # ground truth of Section 3.5: w_cd = [0, 0, 1.5] rad/s in F_d
        np.testing.assert_allclose(s.w_cd, [0.0, 0.0, 1.5], atol=2e-3)


def test_regulation_converges_below_1e_3_px(tmp_path):
    summary = run_scenario("ch3-regulation", out=tmp_path, replay=False, progress=False)
    assert summary["status"] == "converged"
    assert summary["final_pixel_error_px"] < 1e-3
    assert summary["lyapunov_max_increase"] <= 1e-6


def test_features_leaving_the_image_stop_the_run_and_keep_the_log(tmp_path):
    built = REGISTRY["ch3-tracking"].build(ScenarioOptions(duration=3.0))
    built.camera = PinholeCamera(CH3["A"], (1280, 740))  # the path dips below v = 740
    summary = run_built(
        "ch3-tracking", built, ScenarioOptions(), out=tmp_path, replay=False, progress=False
    )
    assert summary["status"].startswith("stopped: FeaturesOutOfViewError")
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["status"] == summary["status"]
    log = np.load(tmp_path / "signals.npz")
    assert 0 < log["t"].size < 3001
