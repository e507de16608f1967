"""The resolver of a run: backends, the null-space objective, obstacles (issue 10).

End to end: ``arm-tracking`` on both backends, ``arm-obstacle`` with and without
avoidance on both backends, the UR5's honest shortfall, the margin objective, and the
configuration and scene files' errors.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from armservo.errors import ConfigError
from armservo.robot import VelocityResolver, load_robot
from armservo.robot.backends import make_resolver, secondary_of
from armservo.robot.constrained import ConstrainedResolver
from armservo.robot.mink_resolver import MinkResolver
from armservo.robot.obstacles import CollisionSettings, Obstacle, Scene, load_scene

D_MIN = CollisionSettings().d_min


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_arm_tracking_on_the_mink_backend(run_once, robot: str) -> None:
    s = run_once("arm-tracking", robot=robot, resolver="mink").summary
    assert s["status"] == "converged"
    assert s["resolver"] == "mink"
    assert s["final_pixel_error_px"] < 0.01
    assert s["max_joint_limit_violation_rad"] == 0.0
    assert s["resolver_report"]["ticks"] > 9000


@pytest.mark.parametrize("backend", ["pinocchio", "mink"])
def test_arm_obstacle_panda_goes_round_the_pole(run_once, backend: str) -> None:
    s = run_once("arm-obstacle", robot="panda", resolver=backend,
                 dynamics_limits=False).summary  # the collision rows alone
    assert s["status"] == "converged", s["status"]
    assert s["resolver"] == backend
    assert s["final_pixel_error_px"] < 0.01
    assert s["min_collision_distance_m"] >= D_MIN
    assert "pole" in s["min_collision_pair"]
    assert s["max_joint_limit_violation_rad"] == 0.0
    assert s["collision_avoidance"] is True and s["obstacles"] == ["pole"]


@pytest.mark.parametrize("backend", ["pinocchio", "mink"])
def test_arm_obstacle_panda_without_avoidance_goes_through(run_once, backend: str) -> None:
    s = run_once("arm-obstacle", robot="panda", resolver=backend, collision=False).summary
    assert s["collision_avoidance"] is False
    assert s["final_pixel_error_px"] < 0.01  # tracking does not care
    assert s["min_collision_distance_m"] < -0.01  # more than 1 cm into the pole


def test_arm_obstacle_ur5_keeps_d_min_and_says_what_it_gave_up(run_once) -> None:
    """No null space: avoidance and tracking conflict. d_min holds; the shortfall is
    reported, and the run is not called converged. (Without the dynamics limits: their
    own shortfall, the ramp-in and the acceleration bounds, would hide the rows'.)"""
    s = run_once("arm-obstacle", robot="ur5", dynamics_limits=False).summary  # the rows alone
    assert s["min_collision_distance_m"] >= D_MIN
    assert s["status"] != "converged"
    assert s["final_pixel_error_px"] > 0.1
    assert s["twist_shortfall_ticks"] > 1000
    assert 0.01 < s["twist_shortfall_ratio"] < 1.0
    free = run_once("arm-obstacle", robot="ur5", collision=False,
                    dynamics_limits=False).summary
    assert free["min_collision_distance_m"] < 0.0
    assert free["twist_shortfall_ratio"] < 1e-3


def test_margin_objective_raises_the_smallest_margin(run_once) -> None:
    # the kinematic setting: with acceleration bounds the null space shares their budget
    off = run_once("arm-tracking", robot="panda", secondary="none",
                   dynamics_limits=False).summary
    on = run_once("arm-tracking", robot="panda", secondary="margin",
                  dynamics_limits=False).summary
    assert on["secondary_objective"] == "margin" and off["secondary_objective"] == "none"
    assert on["min_joint_limit_margin_rad"] > off["min_joint_limit_margin_rad"] + 1e-3
    # the objective lives in the null space: the image does not change
    assert abs(on["final_pixel_error_px"] - off["final_pixel_error_px"]) < 1e-4


def test_make_resolver_picks_the_class() -> None:
    ur5, panda = load_robot("ur5"), load_robot("panda")
    plain = make_resolver(ur5, ur5.camera_frame_id, 1e-3)
    assert type(plain) is VelocityResolver and plain.backend == "pinocchio"
    assert plain.secondary is None  # 6 joints: no null space
    res = make_resolver(panda, panda.camera_frame_id, 1e-3)
    assert isinstance(res, ConstrainedResolver) and res.secondary.kind == "posture"
    assert type(make_resolver(panda, panda.camera_frame_id, 1e-3, secondary="none")) \
        is VelocityResolver
    assert isinstance(make_resolver(ur5, ur5.camera_frame_id, 1e-3, backend="mink"),
                      MinkResolver)
    assert secondary_of(ur5, "margin") is None
    with pytest.raises(ConfigError, match="backend"):
        make_resolver(ur5, ur5.camera_frame_id, 1e-3, backend="drake")
    with pytest.raises(ConfigError, match="mink backend solves with daqp"):
        make_resolver(ur5, ur5.camera_frame_id, 1e-3, backend="mink", solver="osqp")
    with pytest.raises(ConfigError, match="secondary objective"):
        make_resolver(panda, panda.camera_frame_id, 1e-3, secondary="elbow-up")


def _config(tmp_path, resolver: str = "pinocchio", extra_model: str = "") -> str:
    text = open(load_robot("ur5").config.path).read()
    text = text.replace('resolver = "pinocchio"', f'resolver = "{resolver}"', 1)
    text = text.replace("[model]\n", "[model]\n" + extra_model + "\n", 1)
    p = tmp_path / "robot.toml"
    p.write_text(text)
    return str(p)


def test_robot_config_backend_keys(tmp_path) -> None:
    assert load_robot(_config(tmp_path, "mink")).config.resolver == "mink"
    assert load_robot("ur5").config.resolver == "pinocchio"
    with pytest.raises(ConfigError, match="resolver"):
        load_robot(_config(tmp_path, "ikfast"))
    with pytest.raises(ConfigError, match="mjcf"):
        load_robot(_config(tmp_path, extra_model='mjcf = "nowhere.xml"'))


def test_redundancy_table(tmp_path) -> None:
    p = tmp_path / "panda.toml"
    text = open(load_robot("panda").config.path).read()
    p.write_text(text + '\n[redundancy]\nobjective = "margin"\ngain = 2.0\n')
    r = load_robot(str(p))
    assert (r.config.secondary, r.config.secondary_gain) == ("margin", 2.0)
    p.write_text(text + '\n[redundancy]\nobjective = "sideways"\n')
    with pytest.raises(ConfigError, match="objective"):
        load_robot(str(p))
    p.write_text(text + '\n[redundancy]\nobjective = "posture"\nweight = 1\n')
    with pytest.raises(ConfigError, match="unknown key"):
        load_robot(str(p))


SCENE = """
[collision]
d_min = 0.03
d_influence = 0.12

[[obstacle]]
name = "table"
shape = "plane"
position = [0.0, 0.0, -0.01]

[[obstacle]]
name = "crate"
shape = "box"
size = [0.2, 0.2, 0.2]
position = [0.6, 0.4, 0.1]
rpy = [0.0, 0.0, 0.3]
"""


def test_scene_file(tmp_path) -> None:
    p = tmp_path / "scene.toml"
    p.write_text(SCENE)
    scene = load_scene(p)
    assert [o.name for o in scene.obstacles] == ["table", "crate"]
    assert scene.settings.d_min == 0.03 and scene.settings.d_influence == 0.12
    crate = scene.obstacles[1]
    assert crate.dims == (0.2, 0.2, 0.2)
    np.testing.assert_allclose(crate.pose.translation, [0.6, 0.4, 0.1])
    np.testing.assert_allclose(scene.obstacles[0].normal, [0, 0, 1])


@pytest.mark.parametrize(("text", "match"), [
    ('[[obstacle]]\nshape = "cone"\nradius = 1.0\n', "unknown shape"),
    ('[[obstacle]]\nshape = "cylinder"\nradius = 0.1\n', "needs"),
    ('[[obstacle]]\nshape = "sphere"\nradius = -0.1\n', "positive"),
    ('[[obstacle]]\nshape = "box"\nsize = [1, 1]\n', "3 finite numbers"),
    ('[[obstacle]]\nshape = "sphere"\nradius = 0.1\nmass = 2\n', "unknown keys"),
    ('[[obstacle]]\nname = "a"\nshape = "sphere"\nradius = 0.1\n'
     '[[obstacle]]\nname = "a"\nshape = "sphere"\nradius = 0.2\n', "unique"),
    ('[collision]\nd_min = 0.2\nd_influence = 0.1\n', "d_influence"),
    ('[collision]\nmargin = 0.2\n', "unknown \\[collision\\] keys"),
    ('[obstacles]\n', "unknown keys"),
    ('not toml = = =', "not valid TOML"),
])
def test_scene_file_errors(tmp_path, text: str, match: str) -> None:
    p = tmp_path / "scene.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_scene(p)


def test_missing_scene_file_is_a_config_error(tmp_path) -> None:
    with pytest.raises(ConfigError, match="cannot read the scene file"):
        load_scene(tmp_path / "nope.toml")


def test_cli_scene_and_backend(tmp_path) -> None:
    """``--scene`` adds obstacles to any arm scenario; the summary names them and the
    backend; a bad backend is a one-line error."""
    scene = tmp_path / "scene.toml"
    scene.write_text('[[obstacle]]\nname = "crate"\nshape = "box"\nsize = [0.2, 0.2, 0.2]\n'
                     'position = [0.5, -0.5, 0.1]\n')
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "armservo.cli", "run", "arm-regulation", "--headless",
           "--quiet", "--duration", "1", "--scene", str(scene), "--out", str(out), "--json"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout.strip().splitlines()[-1])
    assert s["obstacles"] == ["crate"] and s["resolver"] == "pinocchio"
    assert s["files"]["replay"] == "replay.html" and "lost" not in s  # the crate drawn
    assert math.isfinite(s["min_collision_distance_m"]) and s["min_collision_distance_m"] > 0.1
    bad = subprocess.run(cmd[:-3] + ["--resolver", "drake"], capture_output=True, text=True,
                         timeout=600)
    assert bad.returncode == 2 and "invalid choice" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1 and bad.stderr.startswith("armservo: error")


def test_obstacle_name_must_be_a_node_name() -> None:
    import pinocchio as pin

    with pytest.raises(ConfigError, match="name"):
        Obstacle("a/b", "sphere", (0.1,), pin.SE3.Identity())
    with pytest.raises(ConfigError, match="unique"):
        Scene((Obstacle("a", "sphere", (0.1,), pin.SE3.Identity()),) * 2)


ARM_SCENARIOS = ["arm-tracking", "arm-regulation", "arm-eye-to-hand", "arm-daisy-chain",
                 "arm-catadioptric", "arm-calibration-error", "arm-uncalibrated",
                 "arm-obstacle", "rotation-180", "large-rotation-offaxis", "arm-occluded"]


def test_every_arm_scenario_is_listed() -> None:
    from armservo.scenarios import REGISTRY

    assert sorted(ARM_SCENARIOS) == sorted(n for n, s in REGISTRY.items() if s.kind == "arm")


# arm-occluded is arm-eye-to-hand's task filmed in 3-D: the resolver sees the same twists
@pytest.mark.parametrize("name", [n for n in ARM_SCENARIOS if n != "arm-occluded"])
def test_every_arm_scenario_runs_on_the_mink_backend(run_once, name: str) -> None:
    """Two seconds of each on the UR5 through mink: it runs, says so, holds the limits,
    and its pixel error is the pinocchio backend's to within a small fraction (without
    the dynamics limits; with them, ``tests/robot/test_mink_backend.py`` holds mink's
    command to the resolver's)."""
    s = run_once(name, robot="ur5", resolver="mink", duration=2.0,
                 dynamics_limits=False).summary
    p = run_once(name, robot="ur5", duration=2.0, dynamics_limits=False).summary
    assert s["status"] in ("finished", "converged"), s["status"]
    assert s["resolver"] == "mink" and p["resolver"] == "pinocchio"
    assert s["max_joint_limit_violation_rad"] == 0.0
    assert s["final_pixel_error_px"] == pytest.approx(p["final_pixel_error_px"], rel=0.05,
                                                      abs=0.05)


def test_arm_obstacle_keeps_d_min_with_the_dynamics_limits(run_once) -> None:
    """The default run: the collision rows and the acceleration and jerk bounds together."""
    for robot in ("panda", "ur5"):
        s = run_once("arm-obstacle", robot=robot).summary
        assert s["min_collision_distance_m"] >= D_MIN, robot
        assert s["max_joint_acceleration_ratio"] <= 1 + 1e-9
        assert s["max_joint_jerk_ratio"] <= 1 + 1e-9
        assert s["max_joint_limit_violation_rad"] == 0.0
    assert s["status"] != "converged"  # the UR5 gives up twist, as without the limits


def test_the_mink_backend_holds_the_dynamics_limits(run_once) -> None:
    s = run_once("arm-tracking", robot="ur5", resolver="mink").summary
    assert s["status"] == "converged" and s["final_pixel_error_px"] < 0.05, s["status"]
    assert 0 < s["max_joint_acceleration_ratio"] <= 1 + 1e-9
    assert 0 < s["max_joint_jerk_ratio"] <= 1 + 1e-9
