"""FrankyDriver on franky-sim (MuJoCo, loopback only): the arm-regulation task converges
through the Servo in robot time within the FR3's acceleration and jerk limits, a SIGINT
brings the arm to a controlled stop, a killed server is a typed DriverError, and the
model comes from the served URDF.

franky-sim runs at 0.3-1.0x real time here, so every time below is robot time
(``robot.state.time``) unless it says wall. The servers run franky-sim's own velocity
gains except joint 7's (see ``KV``); franky-sim raises no reflex, so the limits are
checked on the commands franky sent (``FrankyDriver(record=True)``).
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

franky = pytest.importorskip("franky", reason="franky (franky-control) is not installed")
pytest.importorskip("franky_sim", reason="franky-sim is not installed")

from armservo.drivers.base import Driver, DriverError  # noqa: E402
from armservo.drivers.franky_driver import (  # noqa: E402
    FR3_ACCELERATION_LIMIT,
    FR3_HOME,
    FR3_JERK_LIMIT,
    FrankyDriver,
    fr3_robot_from_urdf,
)
from armservo.geometry.camera import PinholeCamera  # noqa: E402
from armservo.geometry.rotations import rot_x  # noqa: E402
from armservo.robot import Robot  # noqa: E402
from armservo.robot.ik import reach_pose  # noqa: E402
from armservo.scenarios.arms import IN_HAND  # noqa: E402
from armservo.servo import Command, Servo  # noqa: E402
from armservo.sim.scene import points_in_frame, square_patch  # noqa: E402

SERVER = Path(__file__).with_name("franky_sim_server.py")
HOST = "127.0.0.1"  # the module's server
KILL_HOST = "127.0.0.2"  # the server the kill test kills (ports 1337/1338 are fixed)
READY_TIMEOUT = 300.0  # wall s for a server to start (MuJoCo build, imports, a cold cache)
LIMIT_TOL = 1.01  # 1 % over the limits for the finite differences of the sent commands
CONVERGE_PX = 0.4  # the regulation's final pixel error bound, px (measured ~0.23)
HORIZON = 9.0  # robot s of regulation
# franky-sim's joint velocity gains with joint 7's lowered from 200 to 60 N m s/rad: at
# 200 its explicit D controller is unstable on joint 7's small inertia (a +-0.08 rad/s
# limit cycle that keeps the camera's roll from converging)
KV = "450,450,350,350,200,200,60"
STOP_TIME = 0.5  # robot s from the SIGINT to |dq| < REST_SPEED (measured ~0.08)
REST_SPEED = 0.1  # rad/s: room for joint 7's +-0.08 rad/s chatter at franky-sim's gain
AT_REST = 0.02  # rad/s, every joint once driver.stop() returned (measured ~0.001)


# --- the simulator ---------------------------------------------------------------------
def _start_server(host: str, log: Path) -> subprocess.Popen:
    """``franky_sim_server.py host``, once it printed READY (its output goes to ``log``)."""
    out = log.open("w")
    proc = subprocess.Popen([sys.executable, str(SERVER), host, "--kv", KV], stdout=out,
                            stderr=subprocess.STDOUT, text=True)
    out.close()
    deadline = time.monotonic() + READY_TIMEOUT
    while time.monotonic() < deadline:
        text = log.read_text()
        if f"READY {host}" in text:
            return proc
        if proc.poll() is not None:
            break
        time.sleep(0.1)
    _end(proc)
    pytest.fail(f"franky-sim server on {host} did not start:\n{log.read_text()[-3000:]}")


def _end(proc: subprocess.Popen) -> None:
    """Terminate the server this test started (then kill it)."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5.0)


@pytest.fixture(scope="module")
def server(tmp_path_factory) -> Iterator[subprocess.Popen]:
    proc = _start_server(HOST, tmp_path_factory.mktemp("franky") / "server.log")
    yield proc
    _end(proc)


@pytest.fixture(scope="module")
def driver(server) -> FrankyDriver:
    return FrankyDriver(HOST, record=True)


# --- the task: arm-regulation's target and start offset on the FR3 ---------------------
@dataclass
class Task:
    """The target (test ground truth: it only synthesizes the measured pixels), the
    desired image, a taught view and the start configuration."""

    truth: Robot  # its own model: the servo's robot data is not touched
    camera: PinholeCamera
    points: np.ndarray  # (4, 3) target corners in the base frame, m
    desired: np.ndarray  # (4, 2) px at home
    view: np.ndarray  # (4, 2) px at a taught pose (the normal n* is estimated from it)
    q_start: np.ndarray

    def pixels(self, q: np.ndarray) -> np.ndarray:
        """The camera's pixels of the target at ``q``."""
        self.truth.forward(q)
        T = self.truth.frame_pose(self.truth.camera_frame_id)
        return self.camera.project(points_in_frame(T.inverse(), self.points))


def _offset(values: tuple, ut: float, beta: float) -> pin.SE3:
    """A displacement in arm-regulation's units (half view widths, distances, half
    fields of view, rad), in the home camera's axes."""
    w = IN_HAND
    k = np.array([ut, ut, w.distance, beta, beta, 1.0])
    return pin.exp6(pin.Motion(np.array(values) * k))


def make_task(urdf: str) -> Task:
    """arm-regulation's target and start on the FR3 of ``urdf``."""
    truth = fr3_robot_from_urdf(urdf)
    spec = truth.config.camera
    camera = PinholeCamera(spec.A, spec.resolution)
    fid = truth.camera_frame_id
    truth.forward(FR3_HOME)
    T_home = truth.frame_pose(fid)
    # camera_in_hand_rig: the tilted target faces the home camera `distance` away
    w = IN_HAND
    beta = min(camera.view_half_angle(), math.radians(35.0))
    ut = w.distance * math.tan(beta)
    T_target = T_home * pin.SE3(rot_x(math.pi + w.tilt), np.array([0.0, 0.0, w.distance]))
    points = (square_patch(w.patch_fraction * ut).points @ T_target.rotation.T
              + T_target.translation)
    q_start, et, er = reach_pose(truth, fid, FR3_HOME, T_home * _offset(w.start, ut, beta))
    q_view, et2, er2 = reach_pose(truth, fid, FR3_HOME, T_home * _offset(w.mid, ut, beta))
    assert max(et, et2) < 1e-6 and max(er, er2) < 1e-6
    t = Task(truth, camera, points, np.zeros((4, 2)), np.zeros((4, 2)), q_start)
    t.desired, t.view = t.pixels(FR3_HOME), t.pixels(q_view)
    # compile the law's kernels now: the first step takes ~0.3 s, the robot would not wait
    Servo(truth, t.desired, views=[t.view]).step(q_start, t.pixels(q_start), 0.0)
    return t


@pytest.fixture(scope="module")
def task(driver) -> Task:
    return make_task(driver.urdf)


def _servo(driver: FrankyDriver, task: Task) -> Servo:
    return Servo(driver.robot, task.desired, views=[task.view], dt=driver.dt)


@dataclass
class Run:
    """One loop's log: robot time, measured q and dq, the commands."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    commands: list[Command]
    interrupted_at: float | None = None


def _loop(driver: FrankyDriver, task: Task, servo: Servo, horizon: float,
          sigint_after: float | None = None) -> Run:
    """``read_state -> pixels -> servo.step -> command`` for ``horizon`` robot s (or until
    the servo stopped); a SIGINT ``sigint_after`` robot s in turns into ``servo.stop``
    and the stop's commands until ``Command.stopped``."""
    ts, qs, dqs, cmds = [], [], [], []

    def keep(t: float, q: np.ndarray, dq: np.ndarray) -> None:
        ts.append(t)
        qs.append(q)
        dqs.append(dq)

    interrupted_at = None
    t0 = driver.read_state()[0]
    fired = False
    # Python's own SIGINT handler (KeyboardInterrupt): a process started in the
    # background by a non-interactive shell inherits SIGINT ignored, and keeps it so
    old_handler = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        while True:
            t, q, dq = driver.read_state()
            keep(t, q, dq)
            if sigint_after is not None and not fired and t - t0 >= sigint_after:
                fired = True
                os.kill(os.getpid(), signal.SIGINT)
            cmd = servo.step(q, task.pixels(q), t)
            cmds.append(cmd)
            driver.command(cmd.qd)
            if cmd.stopped or t - t0 >= horizon:
                break
    except KeyboardInterrupt:
        t, q, dq = driver.read_state()
        interrupted_at = t
        cmd = servo.stop(q, t, "SIGINT")
        while True:
            keep(t, q, dq)
            cmds.append(cmd)
            driver.command(cmd.qd)
            if cmd.stopped:
                break
            t, q, dq = driver.read_state()
            cmd = servo.step(q, None, t)
    finally:
        signal.signal(signal.SIGINT, old_handler)
    driver.stop()
    keep(*driver.read_state())
    return Run(np.array(ts), np.array(qs), np.array(dqs), cmds, interrupted_at)


def _sent_limits(driver: FrankyDriver) -> tuple[float, float]:
    """The largest finite-difference acceleration and jerk of the recorded commands over
    their limits (FR3 datasheet, capped by franky's maxima)."""
    t = np.array([s[0] for s in driver.sent])
    v = np.array([s[1] for s in driver.sent])
    assert len(t) > 100 and np.all(np.diff(t) > 0), (len(t), np.diff(t).min())
    a = np.diff(v, axis=0) / np.diff(t)[:, None]
    j = np.diff(a, axis=0) / np.diff(t)[1:, None]
    assert np.all(driver.acceleration_limit <= FR3_ACCELERATION_LIMIT)
    assert np.all(driver.jerk_limit <= FR3_JERK_LIMIT)
    return (float(np.max(np.abs(a) / driver.acceleration_limit)),
            float(np.max(np.abs(j) / driver.jerk_limit)))


def _within_position_limits(robot: Robot, q: np.ndarray) -> bool:
    return bool(np.all(q >= robot.q_min - 1e-9) and np.all(q <= robot.q_max + 1e-9))


# --- the tests ---------------------------------------------------------------------------
def test_regulation_converges_within_the_limits(driver, task):
    assert isinstance(driver, Driver)
    driver.move_to(task.q_start)
    p0 = task.pixels(driver.read_state()[1])
    start_px = float(np.max(np.linalg.norm(p0 - task.desired, axis=1)))
    driver.sent.clear()
    wall = time.monotonic()
    run = _loop(driver, task, _servo(driver, task), horizon=HORIZON)
    wall = time.monotonic() - wall
    final = float(np.max(np.linalg.norm(task.pixels(run.q[-1]) - task.desired, axis=1)))
    acc, jerk = _sent_limits(driver)
    print(f"\nregulation: {start_px:.1f} px -> {final:.3f} px in {run.t[-1] - run.t[0]:.3f}"
          f" robot s ({wall:.1f} wall s), {len(run.commands)} ticks; max |a|/a_max"
          f" {acc:.3f}, |j|/j_max {jerk:.3f}")
    assert start_px > 50.0  # a real start offset
    assert run.t[-1] - run.t[0] >= HORIZON  # robot time advanced (not wall time)
    other = sorted({c.status for c in run.commands} - {"servoing"})
    assert not other, other
    assert final < CONVERGE_PX, final
    assert acc <= LIMIT_TOL and jerk <= LIMIT_TOL, (acc, jerk)
    assert all(_within_position_limits(driver.robot, q) for q in run.q)


def test_sigint_stops_the_arm(driver, task):
    driver.move_to(task.q_start)
    driver.sent.clear()
    run = _loop(driver, task, _servo(driver, task), horizon=5.0, sigint_after=0.25)
    assert run.interrupted_at is not None, "the SIGINT did not arrive"
    assert run.commands[-1].stopped and run.commands[-1].status == "stopped: SIGINT"
    k = np.searchsorted(run.t, run.interrupted_at)
    moving = float(np.abs(run.dq[k]).max())
    # robot time from the interrupt until |dq| stays below REST_SPEED
    fast = np.flatnonzero(np.abs(run.dq[k:]).max(axis=1) >= REST_SPEED)
    rest = k + fast[-1] + 1 if len(fast) else k
    stop_time = float(run.t[rest] - run.interrupted_at) if rest < len(run.t) else math.inf
    acc, jerk = _sent_limits(driver)
    print(f"\nSIGINT at {run.interrupted_at - run.t[0]:.3f} robot s, |dq| {moving:.3f} rad/s;"
          f" at rest (< {REST_SPEED} rad/s) {stop_time:.3f} robot s later, final |dq|"
          f" {np.abs(run.dq[-1]).max():.3f}; max |a|/a_max {acc:.3f}, |j|/j_max {jerk:.3f}")
    assert moving > 0.05  # mid-motion
    assert stop_time <= STOP_TIME
    assert np.abs(run.dq[-1]).max() < AT_REST
    assert acc <= LIMIT_TOL and jerk <= LIMIT_TOL
    assert all(_within_position_limits(driver.robot, q) for q in run.q)


def test_killed_server_is_a_driver_error(tmp_path):
    proc = _start_server(KILL_HOST, tmp_path / "server.log")
    try:
        d = FrankyDriver(KILL_HOST)
        qd = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.05])
        t0 = d.read_state()[0]
        while d.read_state()[0] - t0 < 0.3:
            d.command(qd)
        proc.kill()
        proc.wait(timeout=5.0)
        wall = time.monotonic()
        with pytest.raises(DriverError, match="lost the connection") as info:
            while time.monotonic() - wall < 30.0:
                d.command(qd)
                d.read_state()
        wall = time.monotonic() - wall
        print(f"\nkilled server: {info.value} after {wall:.2f} wall s")  # shown, not asserted
        for call in (d.read_state, lambda: d.command(qd), d.stop):  # dead: a new driver
            with pytest.raises(DriverError, match="lost the connection"):
                call()
    finally:
        _end(proc)


def test_model_from_the_served_urdf(driver):
    robot = fr3_robot_from_urdf(driver.urdf)
    assert robot.nq == robot.nv == 7
    joints = [j for j in ET.fromstring(driver.urdf).iter("joint")
              if j.get("type") in ("revolute", "prismatic", "continuous")]
    assert len(joints) == 7
    names = [j.get("name") for j in joints]
    assert list(robot.model.names[1:]) == names
    lim = [j.find("limit") for j in joints]
    np.testing.assert_array_equal(robot.q_min, [float(x.get("lower")) for x in lim])
    np.testing.assert_array_equal(robot.q_max, [float(x.get("upper")) for x in lim])
    np.testing.assert_array_equal(robot.v_max, [float(x.get("velocity")) for x in lim])
    np.testing.assert_array_equal(robot.a_max, FR3_ACCELERATION_LIMIT)
    np.testing.assert_array_equal(robot.j_max, FR3_JERK_LIMIT)
    # the driver's model: half franky's limits (franky's generator follows with room)
    assert driver.robot.nv == 7
    np.testing.assert_array_equal(driver.robot.q_min, robot.q_min)
    np.testing.assert_array_equal(driver.robot.q_max, robot.q_max)
    np.testing.assert_allclose(driver.robot.a_max, 0.5 * driver.acceleration_limit)
    np.testing.assert_allclose(driver.robot.j_max, 0.5 * driver.jerk_limit)
    # franky's maxima cap the datasheet's on joint 2 only (7.5 rad/s^2, 3750 rad/s^3)
    np.testing.assert_array_equal(driver.acceleration_limit, [10, 7.5, 10, 10, 10, 10, 10])
    np.testing.assert_array_equal(driver.jerk_limit, [5e3, 3750, 5e3, 5e3, 5e3, 5e3, 5e3])


SERVO_HOST = "127.0.0.3"  # the server of the command-line test


def test_the_servo_command_on_franky(tmp_path):
    """``armservo servo --driver franky``: the loop on the robot's clock, fed by a camera
    file (the FR3 camera's view of the target, rendered), stops at --duration with every
    command within the limits and leaves the arm at rest."""
    from armservo.cli import main
    from armservo.drivers.franky_driver import FR3_CAMERA
    from armservo.servo_run import TARGET_HALF_SIDE
    from armservo.vision import Target, render, write_video

    cam = PinholeCamera(FR3_CAMERA.A, FR3_CAMERA.resolution)
    target = Target.square_patch(TARGET_HALF_SIDE)

    def view(t: float) -> pin.SE3:  # the patch 0.4 m ahead, turning and closing in
        s = min(t, 1.0)
        R = pin.exp3(np.array([0.0, 0.1 * s, 0.05 * s])) @ rot_x(math.pi)
        return pin.SE3(R, np.array([0.01 * s, 0.0, 0.42 - 0.04 * s]))

    fps = 30.0
    desired = write_video(tmp_path / "desired.avi",
                          [render(cam, view(k / fps), target) for k in range(31)], fps)
    offset = pin.exp6(np.array([0.01, -0.01, 0.0, 0.02, -0.02, 0.04]))
    clip = write_video(tmp_path / "clip.avi",
                       [render(cam, view(k / fps) * offset, target) for k in range(60)], fps)
    proc = _start_server(SERVO_HOST, tmp_path / "server.log")
    try:
        out = tmp_path / "run"
        code = main(["servo", "--driver", "franky", "--host", SERVO_HOST, "--camera",
                     f"file:{clip}", "--desired-video", str(desired), "--out", str(out),
                     "--duration", "1.0", "--no-video", "--no-plots", "--no-realtime"])
        s = json.loads((out / "summary.json").read_text())
        assert code == 0, s["status"]
        assert s["status"] == "finished" and s["driver"] == "franky"
        assert s["robot"] == "fr3" or s["robot"].startswith("fr3")
        assert "duration reached" in s["stops"][-1]["reason"]
        assert 1.0 <= s["duration_s"] < 1.5  # robot time
        # the clip plays on the robot's clock, which runs on while the loop computes: a
        # frame passed by during a slow tick is dropped, and counted
        assert s["frames_delivered"] >= 15
        assert s["frames_read"] - 1 <= s["frames_delivered"] + s["frames_dropped"] \
            <= s["frames_read"]
        assert s["commands_within_limits"] and s["max_joint_velocity_ratio"] > 1e-4, \
            {k: v for k, v in s.items() if k.endswith("_ratio")}
        a = np.load(out / "signals" / "commands.npz")
        assert a["status"][-1] == 2 and np.abs(a["qd"][-1]).max() == 0.0
        d = FrankyDriver(SERVO_HOST)  # a new connection: the arm is at rest
        assert np.abs(d.read_state()[2]).max() < AT_REST
    finally:
        _end(proc)
