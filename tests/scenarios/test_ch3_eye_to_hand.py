"""Section 3.4: camera-to-hand tracking, free-flying and on an arm."""

import numpy as np
import pinocchio as pin
import pytest

from armservo.control.camera_to_hand import desired_rotation_map
from armservo.errors import GainConditionError
from armservo.geometry.rotations import quaternion_from_rotation
from armservo.scenarios.presets import SECTION_3_5


def test_images_are_those_of_section_3_5(run_once):
    summary = run_once("ch3-eye-to-hand").summary
    for key in ("p", "p_star", "p_d"):
        got = np.array(summary["initial_pixels"][key])
        assert np.abs(got - np.array(SECTION_3_5.printed[key])).max() < 0.05


def test_tracking_converges_and_V_decreases(run_once):
    run = run_once("ch3-eye-to-hand")
    summary, log = run.summary, run.log
    assert summary["status"] == "converged"
    assert summary["final_rotation_error"] <= 1e-5
    assert summary["final_pixel_error_px"] <= 0.2
    # O(dt^2) increases in the first 0.1 s of a fast transient (README)
    assert summary["lyapunov_max_increase"] <= 5e-4
    assert log["V"][-1] < 0.05 * log["V"][0]  # the parameter errors remain in V
    assert log["s_hat"].shape == (10001, 3)


def test_feedforward_w_ed_from_images_is_the_patch_rate(built_once):
    d = built_once("ch3-eye-to-hand").controller.desired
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
        assert quaternion_from_rotation(R_d.T @ R_star)[0] >= 0


def test_non_positive_adaptation_gain_is_rejected(built_once):
    c = built_once("ch3-eye-to-hand", duration=1.0).controller
    with pytest.raises(GainConditionError):
        type(c)(c.rec, c.desired, c.R_star, c.gains, [1e-4, 0.0, 1e-4], 4.0, [0, 0, 0])
