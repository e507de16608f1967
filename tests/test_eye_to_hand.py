"""Camera-to-hand (Section 3.4): the controller (3-37)-(3-40) and its Lyapunov function (3-45)."""

import numpy as np
import pinocchio as pin
import pytest

from armservo.control.camera_to_hand import desired_rotation_map
from armservo.errors import GainConditionError
from armservo.geometry.rotations import quaternion_from_rotation
from armservo.runner import run_scenario
from armservo.scenarios import REGISTRY, ScenarioOptions
from armservo.scenarios.dissertation import CH3


@pytest.fixture(scope="module")
def preset(tmp_path_factory):
    out = tmp_path_factory.mktemp("ch3-eye-to-hand")
    return run_scenario("ch3-eye-to-hand", out=out, replay=False, progress=False), out


def test_images_are_those_of_section_3_5(preset):
    summary, _ = preset
    for key in ("p", "p_star", "p_d"):
        got = np.array(summary["initial_pixels"][key])
        assert np.abs(got - np.array(CH3["printed"][key])).max() < 0.05


def test_tracking_converges_and_V_is_non_increasing(preset):
    summary, out = preset
    assert summary["status"] == "converged"
    assert summary["final_rotation_error"] <= 1e-5
    assert summary["final_pixel_error_px"] <= 0.2
    assert summary["lyapunov_max_increase"] <= 1e-6
    log = np.load(out / "signals.npz")
    assert log["V"][-1] < 0.05 * log["V"][0]  # the parameter errors remain in V
    assert log["s_hat"].shape == (10001, 3)


def test_feedforward_w_ed_from_images_is_the_patch_rate():
    built = REGISTRY["ch3-eye-to-hand"].build(ScenarioOptions())
    d = built.controller.desired
    for t in np.linspace(0.5, 9.5, 10):
        np.testing.assert_allclose(d.sample(t).w_cd, [0.0, 0.0, 1.5], atol=2e-3)


def test_rotation_map_gives_R_d_transpose_R_star():
    rng = np.random.default_rng(0)
    for _ in range(20):
        R_star = pin.exp3(rng.normal(size=3))
        R_d = pin.exp3(rng.normal(size=3))
        R_bar_d = R_d @ R_star.T  # (3-30)
        np.testing.assert_allclose(desired_rotation_map(R_star)(R_bar_d), R_d.T @ R_star,
                                   atol=1e-12)
        q = quaternion_from_rotation(R_d.T @ R_star)
        assert q[0] >= 0


def test_non_positive_adaptation_gain_is_rejected():
    built = REGISTRY["ch3-eye-to-hand"].build(ScenarioOptions(duration=1.0))
    c = built.controller
    with pytest.raises(GainConditionError):
        type(c)(c.rec, c.desired, c.R_star, c.gains, [1e-4, 0.0, 1e-4], 4.0, [0, 0, 0])
