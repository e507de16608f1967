"""The robot layer's public calls refuse bad input with a typed error, before touching
any state (issue 17, section 2b); a singular home and unreadable configs are refused at
load (sections 2 and 4)."""

from __future__ import annotations

import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from armservo.errors import (
    ConfigError,
    FeasibilityError,
    InfeasibleQPError,
    InvalidRobotInputError,
    ResolverError,
    SingularConfigurationError,
    UnknownFrameError,
)
from armservo.robot import Robot, VelocityResolver, integrate, load_robot
from armservo.stress.resolver import fuzz_robot_inputs

UR5_TOML = Path(__file__).resolve().parents[2] / "robots" / "ur5.toml"


def ur5_variant(tmp_path: Path, *subs: tuple[str, str], name: str = "r.toml") -> Path:
    text = UR5_TOML.read_text()
    for old, new in subs:
        text, n = re.subn(old, new, text, count=1, flags=re.M)
        assert n == 1, old
    p = tmp_path / name
    p.write_text(text)
    return p


# --- fuzzing ---------------------------------------------------------------------------
@pytest.mark.parametrize(("robot", "solver"), [("ur5", "daqp"), ("ur5", "osqp"),
                                               ("panda", "osqp")])
def test_fuzzed_public_calls_give_typed_errors_only(robot: str, solver: str) -> None:
    """Before: ur5 osqp 1,500 calls gave 555 untyped errors, 62 NaN outputs, 903 poisoned
    follow-ups."""
    r = fuzz_robot_inputs(robot, solver, 1000, seed=11)
    assert r["cases"] == 1000 and r["rejected"] > 500, r
    for key in ("untyped_errors", "nan_outputs", "poisoned"):
        assert r[key] == 0, (key, r["examples"])
    assert fuzz_robot_inputs(robot, solver, 50, seed=2) == fuzz_robot_inputs(robot, solver,
                                                                             50, seed=2)


# --- the resolver ------------------------------------------------------------------------
@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_rejected_tick_leaves_data_and_warm_start(solver: str) -> None:
    robot, twin_robot = load_robot("ur5"), load_robot("ur5")
    res = VelocityResolver(robot, robot.camera_frame_id, 1e-3, solver=solver)
    twin = VelocityResolver(twin_robot, twin_robot.camera_frame_id, 1e-3, solver=solver)
    q, tw = robot.q_home.copy(), np.array([0.02, -0.01, 0.03, 0.1, -0.2, 0.05])
    res.solve(q, tw), twin.solve(q, tw)
    J, oMf = np.array(robot.data.J), np.array([M.homogeneous for M in robot.data.oMf])
    q_far = q + 0.3
    bad = [(q, "abc"), (q, None), (q[:5], tw), (q, tw[:5]), (q, np.full(6, np.nan)),
           (q, np.full(6, 1e200)), (np.where(np.arange(6) == 2, np.inf, q), tw),
           (q + 10.0, tw), (q, tw + 0j), (q, [tw.tolist(), 1])]
    for qq, tt in bad:
        with pytest.raises((InvalidRobotInputError, InfeasibleQPError)) as exc:
            res.solve(qq, tt)
        assert isinstance(exc.value, ResolverError)  # as before, for the callers
        np.testing.assert_array_equal(robot.data.J, J)
        np.testing.assert_array_equal([M.homogeneous for M in robot.data.oMf], oMf)
    with pytest.raises(InvalidRobotInputError, match="out must be"):
        res.solve(q, tw, out=np.zeros(29))
    for _ in range(3):  # the next ticks are bit-identical to the twin's
        a, b = res.solve(q_far * 0 + q, tw), twin.solve(q, tw)
        np.testing.assert_array_equal(a.R, b.R)
        q = q + 1e-3 * a.qd


def test_bounds_rejects_before_writing(ur5: Robot) -> None:
    res = VelocityResolver(ur5, ur5.ee_frame_id, 1e-3)
    res.solve(ur5.q_home, np.full(6, 0.01))
    P = res.P.copy()
    for q in ("q", [1.0, 2.0], np.full(6, np.nan)):
        with pytest.raises(InvalidRobotInputError, match="q must"):
            res.bounds(q)
    with pytest.raises(InfeasibleQPError, match="infeasible"):
        res.bounds(ur5.q_home + 10.0)
    np.testing.assert_array_equal(res.P, P)


# --- integrate and the Robot's calls ---------------------------------------------------------
def test_integrate_refuses_bad_input_and_overflow(ur5: Robot) -> None:
    q = ur5.q_home.copy()
    out = q.copy()
    for args, match in [((q, np.full(6, 1e100), 1e100), "finite configuration"),
                        ((q, "fast", 1e-3), "qd must"), ((q, np.zeros(5), 1e-3), r"\(6,\)"),
                        ((q, np.zeros(6), float("nan")), "dt must"),
                        ((q, np.zeros(6), -1e-3), "dt must"), ((q, np.zeros(6), "1"), "dt"),
                        ((q, np.zeros(6), True), "dt must"),
                        ((np.full(6, np.inf), np.zeros(6), 1e-3), "q must")]:
        with pytest.raises(InvalidRobotInputError, match=match):
            integrate(ur5, *args, out=out)
        np.testing.assert_array_equal(out, q)  # untouched
    with pytest.raises(InvalidRobotInputError, match="out must"):
        integrate(ur5, q, np.zeros(6), 1e-3, out=np.zeros(6, dtype=np.float32))
    # lists still work, and give the same numbers
    np.testing.assert_array_equal(integrate(ur5, list(q), [0.1] * 6, 1e-3),
                                  integrate(ur5, q, np.full(6, 0.1), 1e-3))


def test_robot_calls_refuse_bad_input(ur5: Robot) -> None:
    J = np.array(ur5.data.J)
    for fn in (ur5.forward, ur5.limit_violation, ur5.joint_angles):
        for q in ("abc", None, np.zeros(5), np.full(6, np.nan), np.zeros((1, 6))):
            with pytest.raises(InvalidRobotInputError):
                fn(q)
    np.testing.assert_array_equal(ur5.data.J, J)
    with pytest.raises(InvalidRobotInputError):
        ur5.q_from_angles("zero")
    with pytest.raises(InvalidRobotInputError):
        ur5.q_from_angles([np.nan] * 6)
    for fid in ("tool0", -1, 10 ** 6, 1.5, True):
        with pytest.raises(UnknownFrameError):
            ur5.frame_pose(fid)
        with pytest.raises(UnknownFrameError):
            ur5.body_jacobian(fid)


# --- a singular home ---------------------------------------------------------------------------
def test_singular_ur5_home_is_refused_at_load(tmp_path: Path) -> None:
    p = ur5_variant(tmp_path, (r"^home = .*$", "home = [0.5, 0.0, -1.2, 0.0, 0.0, 0.0]"))
    with pytest.raises(SingularConfigurationError) as exc:
        load_robot(p)
    e = exc.value
    assert e.sigma_min < 1e-9 and e.threshold == 0.02
    assert {"wrist_1_joint", "wrist_3_joint"} <= set(e.joints)
    assert "model.home" in str(e) and "\n" not in str(e) and str(p) in str(e)
    # the check can be turned off (for a study of the singularity itself)
    assert load_robot(p, singularity_threshold=0.0).q_home[0] == 0.5


def test_talos_arm_q0_home_is_refused(tmp_path: Path) -> None:
    import example_robot_data

    q0 = example_robot_data.load("talos_arm").q0
    p = tmp_path / "talos.toml"
    p.write_text(f"""name = "talos_arm"
[model]
source = "example-robot-data"
name = "talos_arm"
locked_joints = ["gripper_left_joint"]
end_effector_frame = "arm_left_7_link"
home = {[float(x) for x in q0[:6]]}
[camera_mount]
parent_frame = "arm_left_7_link"
[camera]
fx = 500.0
fy = 500.0
cx = 320.0
cy = 240.0
resolution = [640, 480]
""")
    with pytest.raises(SingularConfigurationError) as exc:
        load_robot(p)
    assert exc.value.sigma_min < 0.02 and exc.value.joints


def test_teaching_error_reports_sigma_min_along_the_path(ur5: Robot) -> None:
    from armservo.scenarios.builder import _with_sigma

    q_sing = np.array([0.5, 0.0, -1.2, 0.0, 0.0, 0.0])
    qs = np.array([ur5.q_home, 0.5 * (ur5.q_home + q_sing), q_sing])
    arm = SimpleNamespace(robot=ur5, frame_id=ur5.camera_frame_id)
    err = _with_sigma(FeasibilityError("teaching", 5.7, "the arm strays 46.55 mm", "x"), arm,
                      qs, 0.5, "taught path")
    assert err.sigma_min < 1e-9 and err.sigma_min_time_s == 1.0
    assert "smallest sigma_min(J) along the taught path" in err.quantity
    assert err.remedy.startswith("another home configuration") and "wrist" in err.remedy
    ok = _with_sigma(FeasibilityError("teaching", 1.0, "q", "x"), arm, qs[:1], 0.5, "path")
    assert ok.sigma_min == pytest.approx(0.226, abs=1e-3) and ok.remedy == "x"


# --- config and parse errors -----------------------------------------------------------------
def test_binary_files_are_config_errors(tmp_path: Path) -> None:
    from armservo.robot.obstacles import load_scene

    p = tmp_path / "bin.toml"
    p.write_bytes(bytes(range(256)) * 4)
    for load in (load_robot, load_scene):
        with pytest.raises(ConfigError, match="not a TOML text file") as exc:
            load(p)
        assert "\n" not in str(exc.value)


def test_urdf_parse_error_is_one_line(tmp_path: Path, capfd: pytest.CaptureFixture) -> None:
    (tmp_path / "bad.urdf").write_text('<robot name="x"><link name="a"')
    p = ur5_variant(tmp_path, (r'^source = "example-robot-data".*$', 'source = "urdf"'),
                    (r'^name = "ur5" +# example.*$', 'urdf = "bad.urdf"'))
    capfd.readouterr()
    with pytest.raises(ConfigError) as exc:
        load_robot(p)
    msg = str(exc.value)
    assert "\n" not in msg and "bad.urdf" in msg and "XML_ERROR" in msg, msg
    assert capfd.readouterr().err == ""  # urdfdom's lines no longer reach the terminal


def test_mujoco_errors_are_one_line_and_write_no_log(tmp_path: Path, ur5: Robot,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    import dataclasses

    import mujoco

    from armservo.robot.mjcf import build_mujoco

    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.xml").write_text("<mujoco><worldbody><body name='a'>\n<geom size='-1'/>"
                                      "</body></worldbody></mujoco")
    bad = dataclasses.replace(ur5.config, mjcf=tmp_path / "bad.xml")
    robot = Robot.from_config(bad)
    with pytest.raises(ConfigError, match="MuJoCo cannot read") as exc:
        build_mujoco(robot)
    assert "\n" not in str(exc.value)
    model = build_mujoco(ur5).model  # a warning: NaN in qpos
    data = mujoco.MjData(model)
    data.qpos[:] = np.nan
    mujoco.mj_step(model, data)
    assert data.warning[mujoco.mjtWarning.mjWARN_BADQPOS].number >= 1
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


@pytest.mark.parametrize(("subs", "error", "match"), [
    ((r"^\[camera\]$", "[kamera]"), ConfigError, "camera"),
    ((r"^home = .*$", 'home = "zero"'), ConfigError, "model.home"),
    ((r'^parent_frame = "tool0"', 'parent_frame = "no_such_frame"'), UnknownFrameError,
     "no_such_frame"),
    ((r'^source = "example-robot-data".*$', 'source = "urdf"\nurdf = "missing.urdf"'),
     ConfigError, "file not found"),
])
def test_config_errors_are_typed_at_load(tmp_path: Path, subs, error, match) -> None:
    p = ur5_variant(tmp_path, subs)
    if "urdf" in subs[1]:
        p.write_text(re.sub(r'^name = "ur5" +# example.*$', "", p.read_text(), flags=re.M))
    with pytest.raises(error, match=match) as exc:
        load_robot(p)
    assert "\n" not in str(exc.value)
