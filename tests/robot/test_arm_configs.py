"""The shipped arm configs: homes, continuous joints, ambiguous frames, velocity defaults,
under-actuated robots."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from types import SimpleNamespace

import example_robot_data
import numpy as np
import pinocchio
import pytest

import armservo.robot.loading as loading_mod
from armservo.errors import (
    AmbiguousFrameError,
    ConfigError,
    JointLimitError,
    UnderactuatedRobotError,
    UnknownFrameError,
)
from armservo.robot import Robot, load_robot, load_robot_config, shipped_robot_configs

ARMS = ["ur3", "ur5", "ur10", "panda", "xarm7", "z1", "kinova", "bravo7", "so101"]
FULL_TWIST_ARMS = [a for a in ARMS if a != "so101"]
# measured at home: sigma_min of the 6 x nv camera-frame body Jacobian, the smallest distance
# of a bounded joint to its limits (rad) and the camera height above the base (m)
HOME = {
    "ur3": (0.1141, 1.492, 0.336),
    "ur5": (0.2260, 1.571, 0.402),
    "ur10": (0.3610, 1.192, 0.421),
    "panda": (0.2214, 0.716, 0.550),
    "xarm7": (0.1832, 1.342, 0.402),
    "z1": (0.1556, 0.698, 0.141),
    "kinova": (0.2078, 0.968, 0.384),
    "bravo7": (0.1232, 0.800, -0.208),
    "so101": (0.0815, 0.487, 0.075),
}


@pytest.fixture(scope="module")
def arms() -> dict[str, Robot]:
    """Every shipped arm, loaded once through the real loader."""
    return {name: load_robot(name) for name in ARMS}


# --- a fast loader for variants of the shipped configs ---------------------------------
_RAW: dict[str, pinocchio.RobotWrapper] = {}


def _cached_wrapper(cfg):
    """example_robot_data.load once per robot (the meshes take ~1 s), then fresh copies."""
    if cfg.erd_name not in _RAW:
        _RAW[cfg.erd_name] = example_robot_data.load(cfg.erd_name)
    rw = _RAW[cfg.erd_name]
    return SimpleNamespace(model=pinocchio.Model(rw.model), visual_model=rw.visual_model.copy(),
                           collision_model=rw.collision_model.copy())


@pytest.fixture
def variant(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """``variant(name, (old, new), ...)``: the shipped TOML with text replaced, as a file."""
    monkeypatch.setattr(loading_mod, "_load_wrapper", _cached_wrapper)

    def make(name: str, *edits: tuple[str, str]) -> Path:
        text = shipped_robot_configs()[name].read_text()
        for old, new in edits:
            assert old in text, old
            text = text.replace(old, new, 1)
        p = tmp_path / f"{name}_variant.toml"
        p.write_text(text)
        return p

    return make


def home_line(robot: Robot) -> str:
    return "home = " + repr([float(x) for x in robot.config.home])


def sigma_min(robot: Robot, frame_id: int, q: np.ndarray) -> float:
    robot.forward(q)
    return float(np.linalg.svd(robot.body_jacobian(frame_id), compute_uv=False).min())


def joint_margin(robot: Robot, q: np.ndarray) -> float:
    x = q[robot.bounded_q_idx]
    return float(np.min(np.minimum(x - robot.q_min[robot.bounded_q_idx],
                                   robot.q_max[robot.bounded_q_idx] - x)))


def continuous_pairs(robot: Robot) -> list[tuple[str, int]]:
    m = robot.model
    return [(m.names[j], m.joints[j].idx_q) for j in range(1, m.njoints)
            if m.joints[j].nq == 2 and m.joints[j].nv == 1]


# --- every shipped arm -------------------------------------------------------------------
def test_every_arm_is_shipped() -> None:
    assert set(ARMS) <= set(shipped_robot_configs())


@pytest.mark.parametrize("name", ARMS)
def test_shipped_arm_loads_with_its_home(name: str, arms: dict[str, Robot]) -> None:
    robot = arms[name]
    s_expected, margin_expected, height = HOME[name]
    assert robot.config.name == name
    assert robot.dof == robot.nv == len(robot.v_names) == robot.v_max.size
    assert robot.q_home.shape == (robot.nq,)
    # home within the limits, every bounded joint >= 0.4 rad from them
    assert robot.limit_violation(robot.q_home) == 0.0
    assert joint_margin(robot, robot.q_home) == pytest.approx(margin_expected, abs=2e-3)
    assert joint_margin(robot, robot.q_home) >= 0.4
    assert sigma_min(robot, robot.camera_frame_id, robot.q_home) == pytest.approx(
        s_expected, abs=1e-3)
    # the camera looks straight down, image "up" away from the robot (x_cam = -y, y_cam = -x)
    cam = robot.camera_pose()
    tol = 1e-4 if name == "so101" else 1e-9  # so101: its URDF axes are 9e-6 rad apart
    np.testing.assert_allclose(cam.rotation, [[0, -1, 0], [-1, 0, 0], [0, 0, -1]], atol=tol)
    assert cam.translation[2] == pytest.approx(height, abs=2e-3)
    assert cam.translation[0] > 0.14  # in front of the base
    assert np.all(robot.v_max > 0.0) and np.all(np.isfinite(robot.v_max))


@pytest.mark.parametrize("name", FULL_TWIST_ARMS)
def test_full_twist_arms_are_well_conditioned_at_home(name: str, arms: dict[str, Robot]) -> None:
    robot = arms[name]
    robot.require_full_twist()  # nv >= 6: no error
    assert robot.nv >= 6
    assert sigma_min(robot, robot.camera_frame_id, robot.q_home) >= 0.1
    assert sigma_min(robot, robot.ee_frame_id, robot.q_home) >= 0.1


@pytest.mark.parametrize("name", FULL_TWIST_ARMS)
def test_camera_moves_5cm_and_0p2rad_from_home(name: str, arms: dict[str, Robot]) -> None:
    """Camera twists of 5 cm / 0.2 rad along each axis (both signs), integrated through the
    pseudo-inverse of the body Jacobian, stay non-singular and inside the limits."""
    robot = arms[name]
    worst_s, worst_m, worst_err = math.inf, math.inf, 0.0
    for k in range(6):
        for sign in (1.0, -1.0):
            xi = np.zeros(6)
            xi[k] = sign * (0.05 if k < 3 else 0.2)
            q = robot.q_home.copy()
            for _ in range(10):
                robot.forward(q)
                J = robot.body_jacobian(robot.camera_frame_id)
                worst_s = min(worst_s, float(np.linalg.svd(J, compute_uv=False).min()))
                worst_m = min(worst_m, joint_margin(robot, q))
                q = pinocchio.integrate(robot.model, q, np.linalg.pinv(J) @ (xi / 10))
            worst_m = min(worst_m, joint_margin(robot, q))
            # it got there, up to the first-order steps
            robot.forward(robot.q_home)
            target = robot.camera_pose() * pinocchio.exp6(pinocchio.Motion(xi))
            robot.forward(q)
            err = pinocchio.log6(robot.camera_pose().actInv(target)).vector
            worst_err = max(worst_err, float(np.linalg.norm(err)))
    assert worst_s >= 0.07
    assert worst_m >= 0.25
    assert worst_err < 1e-2


# --- continuous joints: per-joint angles or a full q --------------------------------------
@pytest.mark.parametrize("name", ["kinova", "bravo7"])
def test_continuous_joint_home_pairs_are_unit(name: str, arms: dict[str, Robot]) -> None:
    robot = arms[name]
    assert (robot.nq, robot.nv, len(robot.joint_names)) == (9, 6, 6)
    pairs = continuous_pairs(robot)
    assert len(pairs) == 3
    for _, i in pairs:
        assert abs(math.hypot(robot.q_home[i], robot.q_home[i + 1]) - 1.0) <= 1e-12
    # the config gives one angle per joint; angles -> q -> angles round-trips
    assert len(robot.config.home) == 6
    np.testing.assert_allclose(
        np.cos(robot.joint_angles(robot.q_home) - robot.config.home), 1.0, atol=1e-15)
    np.testing.assert_array_equal(robot.q_from_angles(robot.config.home), robot.q_home)


@pytest.mark.parametrize("name", ["kinova", "bravo7"])
def test_per_joint_home_equals_full_q_home(name: str, arms: dict[str, Robot], variant) -> None:
    robot = arms[name]
    full = "home = " + repr([float(x) for x in robot.q_home])
    other = load_robot(variant(name, (home_line(robot), full)))
    assert len(other.config.home) == 9
    np.testing.assert_allclose(other.q_home, robot.q_home, rtol=0.0, atol=1e-15)


def test_bad_pair_norm_names_the_joint(arms: dict[str, Robot], variant) -> None:
    robot = arms["kinova"]
    q = robot.q_home.copy()
    q[4:6] *= 1.01  # j2s6s200_joint_4's (cos, sin)
    with pytest.raises(JointLimitError, match="j2s6s200_joint_4") as exc:
        load_robot(variant("kinova", (home_line(robot), "home = " + repr(q.tolist()))))
    assert "norm 1.01" in str(exc.value) and "model.home" in str(exc.value)
    # within 1e-6 of 1: normalized
    q = robot.q_home.copy()
    q[0:2] *= 1.0 + 5e-7
    other = load_robot(variant("kinova", (home_line(robot), "home = " + repr(q.tolist()))))
    assert math.hypot(other.q_home[0], other.q_home[1]) == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(other.q_home, robot.q_home, atol=1e-15)


def test_home_of_neither_length_is_refused(arms: dict[str, Robot], variant) -> None:
    robot = arms["kinova"]
    with pytest.raises(JointLimitError, match=r"7 values.*\(6\).*nq = 9"):
        load_robot(variant("kinova", (home_line(robot), "home = [0.0, 3.25, 1.3, 0.0, 1.95,"
                                      " 0.0, 0.0]")))


def test_per_joint_home_keeps_the_limit_check(arms: dict[str, Robot], variant) -> None:
    robot = arms["kinova"]
    home = [float(x) for x in robot.config.home]
    home[1] = 6.0  # joint 2: [0.82, 5.46]
    with pytest.raises(JointLimitError, match="j2s6s200_joint_2"):
        load_robot(variant("kinova", (home_line(robot), "home = " + repr(home))))


# --- frames of the same name ---------------------------------------------------------------
def test_z1_ambiguous_frame_lists_candidates_and_key(variant) -> None:
    with pytest.raises(AmbiguousFrameError) as exc:
        load_robot(variant("z1", ('end_effector_frame_type = "BODY"\n', "")))
    msg = str(exc.value)
    assert isinstance(exc.value, UnknownFrameError)
    assert "model.end_effector_frame" in msg and "'gripperStator'" in msg and "2 frames" in msg
    assert "FIXED_JOINT" in msg and "BODY" in msg and "'joint6'" in msg
    assert "set model.end_effector_frame_type to one of ['BODY', 'FIXED_JOINT']" in msg
    with pytest.raises(AmbiguousFrameError, match="camera_mount.parent_frame_type"):
        load_robot(variant("z1", ('parent_frame_type = "BODY"\n', "")))


def test_z1_frame_type_resolves_the_ambiguity(arms: dict[str, Robot], variant) -> None:
    z1 = arms["z1"]
    assert (z1.nq, z1.nv) == (6, 6) and "jointGripper" not in z1.joint_names
    assert z1.config.end_effector_frame_type == "BODY"
    assert z1.config.camera_mount.parent_frame_type == "BODY"
    assert z1.model.frames[z1.ee_frame_id].type == pinocchio.FrameType.BODY
    body = z1.frame_id("gripperStator", "BODY")
    fixed = z1.frame_id("gripperStator", pinocchio.FrameType.FIXED_JOINT)
    assert body == z1.ee_frame_id and fixed != body
    assert z1.model.frames[fixed].type == pinocchio.FrameType.FIXED_JOINT
    with pytest.raises(AmbiguousFrameError, match=r"frame_type.*\['BODY', 'FIXED_JOINT'\]"):
        z1.frame_id("gripperStator")
    with pytest.raises(UnknownFrameError, match="OP_FRAME") as exc:
        z1.frame_id("gripperStator", "OP_FRAME")
    assert not isinstance(exc.value, AmbiguousFrameError)
    # the fixed-joint frame works as well: same placement
    other = load_robot(variant("z1", ('end_effector_frame_type = "BODY"',
                                      'end_effector_frame_type = "fixed_joint"')))
    assert other.config.end_effector_frame_type == "FIXED_JOINT"
    assert other.model.frames[other.ee_frame_id].type == pinocchio.FrameType.FIXED_JOINT
    other.forward(other.q_home)
    z1.forward(z1.q_home)
    np.testing.assert_allclose(other.frame_pose(other.ee_frame_id).homogeneous,
                               z1.frame_pose(z1.ee_frame_id).homogeneous, atol=1e-12)


def test_unknown_frame_type_is_a_config_error_naming_the_key(variant) -> None:
    with pytest.raises(ConfigError, match="camera_mount.parent_frame_type.*LINK"):
        load_robot_config(variant("z1", ('parent_frame_type = "BODY"',
                                         'parent_frame_type = "LINK"')))


# --- velocity limits that are not finite --------------------------------------------------
def test_bravo7_gets_the_default_velocity_limit(arms: dict[str, Robot], variant) -> None:
    bravo = arms["bravo7"]
    assert bravo.default_velocity_joints == ["joint1", "joint4", "joint6"]
    assert bravo.config.default_velocity_limit == 0.5
    np.testing.assert_array_equal(bravo.v_max, [0.5] * 6)  # 0.5 from the URDF on 2, 3, 5
    # without the key: 1.0 rad/s, scaled like the URDF limits
    line = "default_velocity_limit = 0.5\n"
    other = load_robot(variant("bravo7", (line, "")))
    assert other.config.default_velocity_limit == 1.0
    np.testing.assert_array_equal(other.v_max, [1.0, 0.5, 0.5, 1.0, 0.5, 1.0])
    other = load_robot(variant("bravo7", (line, "velocity_limit_scale = 0.5\n")))
    np.testing.assert_array_equal(other.v_max, [0.5, 0.25, 0.25, 0.5, 0.25, 0.5])
    with pytest.raises(ConfigError, match="model.default_velocity_limit"):
        load_robot_config(variant("bravo7", (line, "default_velocity_limit = 0.0\n")))
    # no default at all (Python API only): the joints are named
    cfg = dataclasses.replace(bravo.config, default_velocity_limit=None)
    with pytest.raises(ConfigError, match="'joint1'.*default_velocity_limit"):
        Robot.from_config(cfg)


def test_finite_urdf_limits_get_no_default(arms: dict[str, Robot]) -> None:
    for name in FULL_TWIST_ARMS:
        if name != "bravo7":
            assert arms[name].default_velocity_joints == [], name
    np.testing.assert_allclose(arms["kinova"].v_max, [0.6283] * 3 + [0.8378] * 3, atol=1e-4)


# --- fewer than 6 joints -------------------------------------------------------------------
def test_so101_cannot_realize_a_full_twist(arms: dict[str, Robot]) -> None:
    so = arms["so101"]
    assert (so.nq, so.nv, so.dof) == (5, 5, 5)
    assert so.joint_names == ["shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex",
                              "wrist_roll"]
    with pytest.raises(UnderactuatedRobotError) as exc:
        so.require_full_twist()
    msg = str(exc.value)
    assert isinstance(exc.value, ConfigError)
    assert "'so101'" in msg and "nv = 5" in msg and "at least 6 joints" in msg
    assert "wrist_roll" in msg
