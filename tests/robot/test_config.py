"""Robot configs (TOML), model loading and the camera frame."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pinocchio
import pytest

from armservo.errors import (
    CameraParameterError,
    ConfigError,
    JointLimitError,
    UnknownFrameError,
    UnknownRobotError,
)
from armservo.robot import (
    CAMERA_FRAME_NAME,
    CameraMount,
    CameraSpec,
    Robot,
    VelocityResolver,
    example_robot_data_share,
    integrate,
    load_robot,
    load_robot_config,
    shipped_robot_configs,
)

# A config template; tests substitute {placeholders}.
TEMPLATE = """
name = "{name}"

[model]
source = "example-robot-data"
name = "{erd}"
locked_joints = {locked}
end_effector_frame = "{ee}"
home = {home}

[camera_mount]
parent_frame = "{parent}"
translation = [0.01, 0.02, 0.03]
rpy = [0.1, -0.2, 0.3]

[camera]
{camera}
resolution = [640, 480]
"""
PINHOLE = "fx = 800.0\nfy = 810.0\ncx = 320.0\ncy = 240.0"
UR_HOME = "[0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]"


def write_config(tmp_path: Path, fname: str = "robot.toml", **kw: str) -> Path:
    """Write TEMPLATE (UR10 defaults) with overrides to tmp_path / fname."""
    fields = dict(
        name="myrobot",
        erd="ur10",
        locked="[]",
        ee="tool0",
        home=UR_HOME,
        parent="tool0",
        camera=PINHOLE,
    )
    fields.update(kw)
    p = tmp_path / fname
    p.write_text(TEMPLATE.format(**fields))
    return p


def min_singular_value(robot: Robot, frame_id: int) -> float:
    robot.forward(robot.q_home)
    return float(np.linalg.svd(robot.body_jacobian(frame_id), compute_uv=False).min())


# --- shipped configs -------------------------------------------------------------------
def test_shipped_configs_are_found() -> None:
    shipped = shipped_robot_configs()
    assert {"ur5", "panda"} <= set(shipped)
    assert shipped["ur5"].name == "ur5.toml"
    cfg = load_robot_config("ur5")
    assert cfg.name == "ur5"
    assert cfg.source == "example-robot-data" and cfg.erd_name == "ur5"
    assert cfg.end_effector_frame == "tool0"
    assert cfg.path == shipped["ur5"]
    assert cfg.camera.model == "pinhole"
    np.testing.assert_array_equal(
        cfg.camera.A, [[800.0, 0.0, 320.0], [0.0, 800.0, 240.0], [0.0, 0.0, 1.0]]
    )
    assert cfg.camera.resolution == (640, 480)
    np.testing.assert_allclose(cfg.camera_mount.placement.translation, [0.0, 0.06, 0.03])
    # the default package dir is example-robot-data's share folder
    assert (example_robot_data_share() / "example-robot-data" / "robots").is_dir()
    assert example_robot_data_share() in cfg.package_dirs


def test_load_by_path_equals_by_name() -> None:
    a = load_robot_config("panda")
    b = load_robot_config(shipped_robot_configs()["panda"])
    assert a.locked_joints == b.locked_joints == ("panda_finger_joint1", "panda_finger_joint2")
    np.testing.assert_array_equal(a.home, b.home)
    np.testing.assert_array_equal(a.camera.A, [[615.0, 0, 320.0], [0, 615.0, 240.0], [0, 0, 1]])


def test_robots_dir_env_var(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    write_config(tmp_path, "my_ur10.toml")
    monkeypatch.setenv("ARMSERVO_ROBOTS_DIR", str(tmp_path))
    shipped = shipped_robot_configs()
    assert shipped["my_ur10"] == (tmp_path / "my_ur10.toml").resolve()
    assert "ur5" in shipped  # the source checkout's robots/ is still searched
    assert load_robot_config("my_ur10").erd_name == "ur10"
    # the listing is kept while the folders hold the same files, and no longer
    shipped["mutated"] = tmp_path
    assert "mutated" not in shipped_robot_configs()
    write_config(tmp_path, "second.toml")
    assert "second" in shipped_robot_configs()
    (tmp_path / "my_ur10.toml").rename(tmp_path / "renamed.toml")
    now = shipped_robot_configs()
    assert "my_ur10" not in now and now["renamed"] == (tmp_path / "renamed.toml").resolve()


def test_ur5_model(ur5: Robot) -> None:
    assert (ur5.nq, ur5.nv) == (6, 6)
    np.testing.assert_array_equal(ur5.bounded_q_idx, np.arange(6))
    np.testing.assert_array_equal(ur5.bounded_v_idx, np.arange(6))
    np.testing.assert_allclose(ur5.q_max, [2 * np.pi] * 2 + [np.pi] + [2 * np.pi] * 3)
    np.testing.assert_allclose(ur5.v_max, [3.15, 3.15, 3.15, 3.2, 3.2, 3.2])
    assert ur5.model.frames[ur5.camera_frame_id].name == CAMERA_FRAME_NAME
    assert ur5.frame_id(CAMERA_FRAME_NAME) == ur5.camera_frame_id
    assert ur5.frame_id("tool0") == ur5.ee_frame_id
    assert ur5.frame_id("tool0", "BODY") == ur5.ee_frame_id
    with pytest.raises(UnknownFrameError, match="type OP_FRAME.*BODY"):
        ur5.frame_id("tool0", "OP_FRAME")
    assert ur5.dof == 6 and ur5.default_velocity_joints == []
    ur5.require_full_twist()  # 6 joints: no error
    assert ur5.limit_violation(ur5.q_home) == 0.0
    assert min_singular_value(ur5, ur5.ee_frame_id) > 0.2  # 0.2247
    assert min_singular_value(ur5, ur5.camera_frame_id) > 0.05


def test_panda_model_is_reduced(panda: Robot) -> None:
    assert (panda.nq, panda.nv) == (7, 7)
    assert "panda_finger_joint1" not in list(panda.model.names)
    assert panda.model.existFrame("panda_hand") and panda.model.existFrame("panda_link8")
    # joint 4 and joint 6 limits (STACK.md)
    np.testing.assert_allclose(panda.q_min[[3, 5]], [-3.0718, -0.0175], atol=1e-4)
    np.testing.assert_allclose(panda.q_max[[3, 5]], [-0.0698, 3.7525], atol=1e-4)
    assert panda.limit_violation(panda.q_home) == 0.0
    assert min_singular_value(panda, panda.ee_frame_id) > 0.2  # 0.2244
    assert min_singular_value(panda, panda.camera_frame_id) > 0.05
    # the geometry models were reduced along: no geometry hangs on a removed joint
    assert all(g.parentJoint < panda.model.njoints for g in panda.visual_model.geometryObjects)
    assert panda.collision_model.ngeoms > 0


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_camera_pose_is_parent_pose_times_mount(name: str, ur5: Robot, panda: Robot) -> None:
    robot = {"ur5": ur5, "panda": panda}[name]
    mount = robot.config.camera_mount
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = robot.q_home + rng.uniform(-0.3, 0.3, robot.nq)
        robot.forward(q)
        expected = robot.frame_pose(robot.frame_id(mount.parent_frame)) * mount.placement
        got = robot.camera_pose()
        np.testing.assert_allclose(got.homogeneous, expected.homogeneous, atol=1e-12)
    # at home the camera looks down (optical axis -z in the world) at the table
    robot.forward(robot.q_home)
    cam = robot.camera_pose()
    np.testing.assert_allclose(cam.rotation[:, 2], [0.0, 0.0, -1.0], atol=1e-6)
    target = cam.translation + 0.5 * cam.rotation[:, 2]
    assert 0.3 < target[0] < 0.7 and -0.2 < target[2] < 0.2  # in front, near base height


def test_frame_pose_is_a_copy(ur5: Robot) -> None:
    ur5.forward(ur5.q_home)
    p = ur5.frame_pose(ur5.ee_frame_id)
    p.translation = np.array([9.0, 9.0, 9.0])
    assert ur5.frame_pose(ur5.ee_frame_id).translation[0] != 9.0


def test_limit_violation_numbers(ur5: Robot) -> None:
    q = ur5.q_home.copy()
    q[2] = np.pi + 0.25
    assert ur5.limit_violation(q) == pytest.approx(0.25, abs=1e-12)
    q[0] = -2 * np.pi - 0.5
    assert ur5.limit_violation(q) == pytest.approx(0.5, abs=1e-12)


# --- robots described by a config file alone -------------------------------------------
def test_third_robot_from_example_robot_data(tmp_path: Path) -> None:
    robot = load_robot(write_config(tmp_path, erd="ur10"))
    assert robot.config.name == "myrobot" and robot.nq == 6
    np.testing.assert_allclose(robot.v_max[:2], [2.16, 2.16])  # UR10, not UR5
    # rpy = [0.1, -0.2, 0.3] is R = Rz(0.3) Ry(-0.2) Rx(0.1)
    R = robot.config.camera_mount.placement.rotation
    Rz = pinocchio.utils.rotate("z", 0.3)
    Ry = pinocchio.utils.rotate("y", -0.2)
    Rx = pinocchio.utils.rotate("x", 0.1)
    np.testing.assert_allclose(R, Rz @ Ry @ Rx, atol=1e-15)
    np.testing.assert_array_equal(
        robot.config.camera.A, [[800.0, 0.0, 320.0], [0.0, 810.0, 240.0], [0.0, 0.0, 1.0]]
    )
    assert min_singular_value(robot, robot.ee_frame_id) > 0.05
    tracks_twist(robot)


def test_third_robot_from_urdf_with_relative_path(tmp_path: Path) -> None:
    urdf = (
        example_robot_data_share() / "example-robot-data/robots/ur_description/urdf/ur3_robot.urdf"
    )
    assert urdf.is_file()
    rel = os.path.relpath(urdf, tmp_path)  # resolved against the TOML's folder
    text = write_config(tmp_path).read_text()
    text = text.replace(
        'source = "example-robot-data"\nname = "ur10"', f'source = "urdf"\nurdf = "{rel}"'
    )
    p = tmp_path / "ur3.toml"
    p.write_text(text)
    cfg = load_robot_config(p)
    assert cfg.source == "urdf" and cfg.urdf == urdf.resolve() and cfg.erd_name is None
    robot = Robot.from_config(cfg)
    assert robot.nq == 6 and robot.visual_model.ngeoms > 0
    robot.forward(robot.q_home)
    # UR3 is smaller than the UR10 at the same joint angles
    assert np.linalg.norm(robot.frame_pose(robot.ee_frame_id).translation) < 0.6
    tracks_twist(robot)


def test_continuous_joints_get_no_position_bound(tmp_path: Path) -> None:
    """Kinova: 3 continuous joints (nq = 9 != nv = 6)."""

    def cs(a: float) -> str:
        return f"{float(np.cos(a))!r}, {float(np.sin(a))!r}"

    home = f"[{cs(0.0)}, 2.9, 1.2, {cs(0.5)}, 3.5, {cs(0.0)}]"
    p = write_config(
        tmp_path, erd="kinova", ee="j2s6s200_end_effector", parent="j2s6s200_link_6", home=home
    )
    robot = load_robot(p)
    assert (robot.nq, robot.nv) == (9, 6)
    np.testing.assert_array_equal(robot.bounded_q_idx, [2, 3, 6])
    np.testing.assert_array_equal(robot.bounded_v_idx, [1, 2, 4])
    res = tracks_twist(robot)
    # integrating keeps the (cos, sin) pairs normalized
    q = integrate(robot, robot.q_home, res.qd * 100.0, 1e-2)
    for i in (0, 4, 7):
        assert np.hypot(q[i], q[i + 1]) == pytest.approx(1.0, abs=1e-12)


def test_new_optional_keys_are_parsed(tmp_path: Path) -> None:
    p = write_config(tmp_path)
    text = p.read_text().replace("home = ", "default_velocity_limit = 2.5\nhome = ")
    text = text.replace('end_effector_frame = "tool0"',
                        'end_effector_frame = "tool0"\nend_effector_frame_type = "body"')
    text = text.replace('parent_frame = "tool0"',
                        'parent_frame = "tool0"\nparent_frame_type = "BODY"')
    p.write_text(text)
    cfg = load_robot_config(p)
    assert cfg.default_velocity_limit == 2.5
    assert cfg.end_effector_frame_type == "BODY"  # case-insensitive, stored upper case
    assert cfg.camera_mount.parent_frame_type == "BODY"
    # defaults
    cfg = load_robot_config(write_config(tmp_path))
    assert cfg.default_velocity_limit == 1.0
    assert cfg.end_effector_frame_type is None and cfg.camera_mount.parent_frame_type is None
    with pytest.raises(ConfigError, match="frame type"):
        CameraMount("tool0", pinocchio.SE3.Identity(), parent_frame_type="LINK")


def test_velocity_limit_scale(tmp_path: Path) -> None:
    p = write_config(tmp_path)
    p.write_text(p.read_text().replace("home = ", "velocity_limit_scale = 0.5\nhome = "))
    robot = load_robot(p)
    np.testing.assert_allclose(robot.v_max, 0.5 * np.array([2.16, 2.16, 3.15, 3.2, 3.2, 3.2]))


def tracks_twist(robot: Robot):
    twist = np.array([0.03, -0.02, 0.01, 0.05, 0.02, -0.04])
    res = VelocityResolver(robot, robot.ee_frame_id, dt=1e-3).solve(robot.q_home, twist)
    assert res.twist_error < 1e-6
    np.testing.assert_allclose(res.achieved_twist, twist, atol=1e-6)
    return res


# --- errors --------------------------------------------------------------------------------
def test_unknown_robot_name() -> None:
    with pytest.raises(UnknownRobotError, match="ur5") as exc:
        load_robot_config("no_such_robot")
    assert "no_such_robot" in str(exc.value) and "panda" in str(exc.value)


def test_unknown_end_effector_frame(tmp_path: Path) -> None:
    with pytest.raises(UnknownFrameError, match="no_such_frame") as exc:
        load_robot(write_config(tmp_path, ee="no_such_frame"))
    assert "tool0" in str(exc.value)  # lists the valid frames


def test_unknown_camera_parent_frame(tmp_path: Path) -> None:
    with pytest.raises(UnknownFrameError, match="camera_mount.parent_frame"):
        load_robot(write_config(tmp_path, parent="flange"))


def test_unknown_locked_joint(tmp_path: Path) -> None:
    with pytest.raises(UnknownFrameError, match="finger") as exc:
        load_robot(write_config(tmp_path, locked='["finger"]'))
    assert "elbow_joint" in str(exc.value)


def test_unknown_frame_id(ur5: Robot) -> None:
    with pytest.raises(UnknownFrameError, match="nope"):
        ur5.frame_id("nope")


def test_unknown_example_robot_data_name(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="iiwa"):
        load_robot(write_config(tmp_path, erd="iiwa"))


@pytest.mark.parametrize(
    ("camera", "match"),
    [
        ("A = [[800.0, 0.0, 320.0], [0.5, 800.0, 240.0], [0.0, 0.0, 1.0]]", "upper triangular"),
        ("A = [[-800.0, 0.0, 320.0], [0.0, 800.0, 240.0], [0.0, 0.0, 1.0]]", "positive"),
        ("A = [[800.0, 0.0, 320.0], [0.0, 800.0, 240.0], [0.0, 0.0, 2.0]]", "A\\[2, 2\\]"),
        ("fx = 800.0\nfy = -1.0\ncx = 320.0\ncy = 240.0", "positive"),
        ('model = "fisheye"\n' + PINHOLE, "fisheye"),
        ('model = "catadioptric"\n' + PINHOLE, "xi"),
        ('model = "catadioptric"\nxi = 1.5\n' + PINHOLE, "xi"),
        ("xi = 0.5\n" + PINHOLE, "xi"),
    ],
)
def test_bad_camera(tmp_path: Path, camera: str, match: str) -> None:
    with pytest.raises(CameraParameterError, match=match):
        load_robot_config(write_config(tmp_path, camera=camera))


def test_catadioptric_camera(tmp_path: Path) -> None:
    cfg = load_robot_config(
        write_config(tmp_path, camera='model = "catadioptric"\nxi = 0.8\n' + PINHOLE)
    )
    assert cfg.camera.model == "catadioptric" and cfg.camera.xi == 0.8


def test_camera_spec_direct() -> None:
    A = np.array([[500.0, 1.0, 100.0], [0.0, 400.0, 90.0], [0.0, 0.0, 1.0]])
    spec = CameraSpec("pinhole", A, (200, 180))
    assert (spec.width, spec.height) == (200, 180)
    assert not spec.A.flags.writeable
    with pytest.raises(CameraParameterError, match="resolution"):
        CameraSpec("pinhole", A, (200, 0))
    with pytest.raises(CameraParameterError, match="3x3"):
        CameraSpec("pinhole", A[:2], (200, 180))
    with pytest.raises(ConfigError):
        CameraMount("tool0", np.eye(4))  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "home",
    [
        "[0.0, -1.5708, 3.5, -1.5708, -1.5708, 0.0]",  # elbow beyond pi
        "[7.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]",  # shoulder beyond 2 pi
        "[0.0, -1.5708, 1.5708, -1.5708, -1.5708]",  # wrong length
    ],
)
def test_home_outside_limits(tmp_path: Path, home: str) -> None:
    with pytest.raises(JointLimitError, match="home"):
        load_robot(write_config(tmp_path, home=home))


def test_missing_key_names_key_and_file(tmp_path: Path) -> None:
    p = write_config(tmp_path)
    p.write_text(p.read_text().replace('end_effector_frame = "tool0"\n', ""))
    with pytest.raises(ConfigError, match="model.end_effector_frame") as exc:
        load_robot_config(p)
    assert str(p) in str(exc.value)
    p = write_config(tmp_path)
    p.write_text(p.read_text().replace("[camera_mount]", "[mount]"))
    with pytest.raises(ConfigError, match="camera_mount"):
        load_robot_config(p)


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ('end_effector_frame = "tool0"', "end_effector_frame = 3", "model.end_effector_frame"),
        ("home = [", 'home = ["a", ', "model.home"),
        ("translation = [0.01, 0.02, 0.03]", "translation = [0.01, 0.02]", "translation"),
        ("resolution = [640, 480]", "resolution = [640.5, 480]", "resolution"),
        ('source = "example-robot-data"', 'source = "mujoco"', "model.source"),
        ("locked_joints = []", "locked_joint = []", "locked_joint"),  # typo: unknown key
        (
            "fx = 800.0",
            "A = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\nfx = 800.0",
            "either",
        ),
        ('name = "myrobot"', "name = = 1", "invalid TOML"),
        (
            'end_effector_frame = "tool0"',
            'end_effector_frame = "tool0"\nend_effector_frame_type = "LINK"',
            "model.end_effector_frame_type",
        ),
        (
            'parent_frame = "tool0"',
            'parent_frame = "tool0"\nparent_frame_type = 3',
            "camera_mount.parent_frame_type",
        ),
        ("home = [", "default_velocity_limit = -1.0\nhome = [", "model.default_velocity_limit"),
        ("home = [", "default_velocity_limit = inf\nhome = [", "model.default_velocity_limit"),
    ],
)
def test_wrong_type_or_unknown_key(tmp_path: Path, old: str, new: str, match: str) -> None:
    p = write_config(tmp_path)
    text = p.read_text()
    assert old in text
    p.write_text(text.replace(old, new, 1))
    with pytest.raises(ConfigError, match=match):
        load_robot_config(p)


def test_a_config_is_parsed_once_per_text_and_its_files_are_checked_again(
        tmp_path: Path) -> None:
    """A worker loads the same config run after run: the same text gives the same
    (immutable) config without parsing again; another text parses; a referenced URDF
    gone since is the same error as a fresh parse gives."""
    urdf_src = (example_robot_data_share()
                / "example-robot-data/robots/ur_description/urdf/ur3_robot.urdf")
    urdf = tmp_path / "ur3.urdf"
    urdf.write_bytes(urdf_src.read_bytes())
    text = write_config(tmp_path).read_text().replace(
        'source = "example-robot-data"\nname = "ur10"', 'source = "urdf"\nurdf = "ur3.urdf"')
    p = tmp_path / "ur3.toml"
    p.write_text(text)
    first = load_robot_config(p)
    assert load_robot_config(p) is first and load_robot_config(str(p)) is first
    p.write_text(text.replace('name = "myrobot"', 'name = "other"'))
    other = load_robot_config(p)
    assert other is not first and other.name == "other" and first.name == "myrobot"
    with pytest.raises(AttributeError):
        first.name = "changed"  # frozen: sharing it cannot leak a change
    assert not first.home.flags.writeable and not first.camera.A.flags.writeable
    urdf.unlink()
    with pytest.raises(ConfigError, match="file not found"):
        load_robot_config(p)
    p.write_text("name = [")  # bad TOML is an error every time, never cached
    for _ in range(2):
        with pytest.raises(ConfigError, match="invalid TOML"):
            load_robot_config(p)
