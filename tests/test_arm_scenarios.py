"""Chapter 3 servo on real arms: UR5, Panda, and a robot that ships no config."""

import json
from pathlib import Path

import numpy as np
import pytest

from armservo.errors import ConfigError
from armservo.geometry.camera import PinholeCamera
from armservo.robot import example_robot_data_share
from armservo.runner import run_built, run_scenario
from armservo.scenarios import REGISTRY, ScenarioOptions

ROBOTS = ["ur5", "panda"]
UR5_TOML = Path(__file__).resolve().parents[1] / "robots" / "ur5.toml"


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("name", ["arm-tracking", "arm-regulation", "arm-eye-to-hand"])
def test_arm_scenarios_converge_within_joint_limits(tmp_path, name, robot):
    summary = run_scenario(name, robot=robot, out=tmp_path, replay=False, progress=False)
    assert summary["status"] == "converged", summary["status"]
    assert summary["final_pixel_error_px"] < 0.1
    assert summary["max_joint_limit_violation_rad"] == 0.0
    assert summary["lyapunov_max_increase"] <= 1e-6
    log = np.load(tmp_path / "signals.npz")
    q = log["q"][:-1]
    assert q.shape[1] == (6 if robot == "ur5" else 7)
    assert np.isfinite(q).all()
    assert summary["max_pixel_error_px"] > 10.0  # it really started away from the goal


def test_features_leaving_the_image_stop_the_arm_and_keep_the_record(tmp_path):
    built = REGISTRY["arm-tracking"].build(ScenarioOptions(robot="ur5", duration=4.0))
    # a narrower sensor: the recorded path runs out of it
    built.camera = PinholeCamera(built.camera.A, (640, 300))
    summary = run_built("arm-tracking", built, ScenarioOptions(), out=tmp_path, replay=False,
                        progress=False)
    assert summary["status"].startswith("stopped: FeaturesOutOfViewError")
    assert summary["max_joint_limit_violation_rad"] == 0.0
    assert json.loads((tmp_path / "summary.json").read_text())["status"] == summary["status"]
    assert np.load(tmp_path / "signals.npz")["t"].size < 4001
    assert np.all(built.plant.qd == 0.0)  # the arm was stopped


def _third_robot_toml(tmp_path: Path) -> Path:
    """A UR3 loaded from its URDF, described by a config file only."""
    share = example_robot_data_share()
    urdf = share / "example-robot-data/robots/ur_description/urdf/ur3_robot.urdf"
    text = UR5_TOML.read_text()
    text = text.replace('name = "ur5"', 'name = "my-ur3"', 1)
    text = text.replace('source = "example-robot-data"', 'source = "urdf"')
    text = text.replace('name = "ur5"', f'urdf = "{urdf}"')
    path = tmp_path / "my_ur3.toml"
    path.write_text(text)
    return path


def test_a_robot_that_is_not_shipped_works_from_a_config_file_alone(tmp_path):
    toml = _third_robot_toml(tmp_path)
    summary = run_scenario("arm-regulation", robot=str(toml), out=tmp_path / "run",
                           replay=False, progress=False)
    assert summary["robot"] == "my-ur3"
    assert summary["status"] == "converged"
    assert summary["final_pixel_error_px"] < 0.1
    assert summary["max_joint_limit_violation_rad"] == 0.0


def test_saturated_joints_are_flagged_when_they_make_V_increase(tmp_path):
    # the same UR5 with 2 % of its velocity limits: the QP cannot realise the twist
    text = UR5_TOML.read_text().replace('name = "ur5"', 'name = "ur5-slow"', 1)
    text = text.replace("velocity_limit_scale = 1.0", "velocity_limit_scale = 0.02")
    toml = tmp_path / "ur5_slow.toml"
    toml.write_text(text)
    s = run_scenario("arm-regulation", robot=str(toml), duration=3.0, out=tmp_path / "run",
                     replay=False, progress=False)
    assert s["max_joint_limit_violation_rad"] == 0.0
    assert s["joint_limit_made_lyapunov_increase"] is True
    assert s["lyapunov_increase_with_active_bound_ticks"] == s["lyapunov_increase_ticks"] > 100
    log = np.load(tmp_path / "run" / "signals.npz")
    v_max = 0.02 * np.array([3.15, 3.15, 3.15, 3.2, 3.2, 3.2])  # the UR5's URDF limits
    qd = np.abs(log["qd"][:-1])
    assert np.all(qd <= v_max + 1e-12)
    assert np.isclose(qd.max(axis=0), v_max).sum() >= 3  # several joints saturated


def test_a_pinhole_law_refuses_a_catadioptric_config(tmp_path):
    text = UR5_TOML.read_text().replace('model = "pinhole"', 'model = "catadioptric"\nxi = 0.8')
    toml = tmp_path / "ur5_mirror.toml"
    toml.write_text(text)
    with pytest.raises(ConfigError, match="pinhole"):
        run_scenario("arm-tracking", robot=str(toml), duration=0.1, out=tmp_path / "run",
                     replay=False, progress=False)
