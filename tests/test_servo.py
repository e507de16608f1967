"""armservo.Servo in a user's loop: it converges on a driver, every command within the
joint position, velocity, acceleration and jerk limits; every fault is a controlled stop
that leaves the law's state as it was; bad input is a typed error."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import armservo
from armservo.drivers import KinematicDriver, MujocoDriver
from armservo.errors import (
    ConfigError,
    InvalidMeasurementError,
    InvalidRobotInputError,
    UnknownFrameError,
)
from armservo.robot import load_robot
from armservo.sim.synthetic_camera import SyntheticCamera

DT = 1e-3
OFFSET = np.array([0.04, -0.03, 0.035, 0.03, -0.025, 0.04, -0.025])  # start - home, rad


class Scene:
    """A square target 0.5 m in front of the camera at home; ``pixels(q)`` is the
    camera's view of it (the ground truth that makes the measurements)."""

    def __init__(self, name: str):
        self.robot = load_robot(name)  # the servo's model
        self.camera = SyntheticCamera.facing(self.robot, self.robot.q_home, depth=0.5)
        self.truth = self.camera.robot  # its own model
        self.home = self.robot.q_home.copy()
        self.start = self.home + OFFSET[:self.robot.nv]
        self.desired = self.pixels(self.home)

    def pixels(self, q: np.ndarray) -> np.ndarray:
        return self.camera.pixels(q)

    def servo(self, **kw) -> armservo.Servo:
        kw.setdefault("normal", [0.0, 0.0, 1.0])  # n* of the plane in the reference frame
        return armservo.Servo(self.robot, self.desired, **kw)


@pytest.fixture(scope="module", params=["ur5", "panda"])
def scene(request):
    return Scene(request.param)


def _loop(scene, servo, driver, seconds, measure=None):
    """The user's loop; the commands (ticks, nv) and the last Command."""
    measure = measure or (lambda k, q: scene.pixels(q))
    sent = []
    cmd = None
    for k in range(round(seconds / DT)):
        t, q, _ = driver.read_state()
        cmd = servo.step(q, measure(k, q), t)
        driver.command(cmd.qd)
        sent.append(cmd.qd)
    return np.array(sent), cmd


def _assert_within_limits(robot, qd):
    """Commands (ticks, nv) from rest: velocity, acceleration and jerk within the limits
    (1e-9 relative: the QP's bounds are exact)."""
    v = np.vstack([np.zeros(robot.nv), qd])
    acc = np.diff(v, axis=0) / DT
    jerk = np.diff(np.vstack([np.zeros(robot.nv), acc]), axis=0) / DT
    assert np.all(np.abs(qd) <= robot.v_max * (1 + 1e-9))
    assert np.all(np.abs(acc) <= robot.a_max * (1 + 1e-9))
    assert np.all(np.abs(jerk) <= robot.j_max * (1 + 1e-9))


def _converges(scene, servo, cam, seconds: float, tol: float, law: str, n: int = 4):
    """``servo`` in the user's loop on ``cam``'s pixels from the start: the first ``n``
    features reach the desired ones within ``tol`` px, every command within the limits,
    the law ``law`` (class name), no stop."""
    desired = cam.pixels(scene.home)
    driver = KinematicDriver(scene.robot, scene.start, DT)
    qd, cmd = _loop(scene, servo, driver, seconds, lambda k, q: cam.pixels(q))
    _, q, _ = driver.read_state()
    err = np.max(np.linalg.norm(cam.pixels(q)[:n] - desired[:n], axis=1))
    assert err < tol, (law, err)
    assert cmd.status == "servoing" and cmd.pixel_error_px < max(tol, 0.01)
    assert type(servo.law).__name__ == law and cmd.p_d.shape == (n, 2)
    _assert_within_limits(scene.robot, qd)
    assert scene.robot.limit_violation(q) == 0.0 and servo.stops == []


def test_servo_is_public():
    assert armservo.Servo.__module__ == "armservo.servo"
    assert "Servo" in armservo.__all__ and "Command" in armservo.__all__


def test_regulation_converges_within_the_limits(scene):
    servo = scene.servo()
    driver = KinematicDriver(scene.robot, scene.start, DT)
    assert np.max(np.linalg.norm(scene.pixels(scene.start) - scene.desired, axis=1)) > 20
    qd, cmd = _loop(scene, servo, driver, 8.0)
    _, q, _ = driver.read_state()
    err = np.max(np.linalg.norm(scene.pixels(q) - scene.desired, axis=1))
    assert err < 0.05, err  # true pixel error
    assert cmd.status == "servoing" and cmd.pixel_error_px < 0.05
    assert np.all(np.isfinite(qd))
    _assert_within_limits(scene.robot, qd)
    assert np.abs(qd[0]).max() <= scene.robot.a_max.max() * DT * (1 + 1e-9)  # ramp-in
    assert scene.robot.limit_violation(q) == 0.0
    assert servo.stops == []


@pytest.mark.parametrize("law", ["ibvs", "2.5d", "pbvs"])
def test_the_baselines_converge_within_the_limits(scene, law):
    """IBVS, 2.5-D VS (fixed depth prior) and PBVS (the known patch) in the same loop."""
    kw = {"target": scene.camera.points} if law == "pbvs" else {}
    servo = scene.servo(law=law, **kw)
    driver = KinematicDriver(scene.robot, scene.start, DT)
    qd, cmd = _loop(scene, servo, driver, 10.0)  # lambda = 1.5: slower than Hu's law
    _, q, _ = driver.read_state()
    err = np.max(np.linalg.norm(scene.pixels(q) - scene.desired, axis=1))
    assert err < 0.05, (law, err)
    assert cmd.status == "servoing" and type(servo.law).__name__ == \
        {"ibvs": "IBVSController", "2.5d": "Servo25D", "pbvs": "PBVSController"}[law]
    _assert_within_limits(scene.robot, qd)
    assert scene.robot.limit_violation(q) == 0.0


def test_baseline_options_are_checked(scene):
    with pytest.raises(ConfigError, match="needs target="):
        scene.servo(law="pbvs")
    with pytest.raises(ConfigError, match=r"target must be \(4, 3\)"):
        scene.servo(law="pbvs", target=np.zeros((3, 3)))
    with pytest.raises(ConfigError, match="does not use it"):
        scene.servo(law="ibvs", target=scene.camera.points)
    with pytest.raises(ConfigError, match="a dict of"):
        scene.servo(law="ibvs", gains={"lam_v": 1.0})
    with pytest.raises(ConfigError, match="TrackingGains"):
        scene.servo(gains={"lam": 1.0})
    with pytest.raises(ConfigError, match="unknown law"):
        scene.servo(law="hu2")
    assert scene.servo(law="2.5d", gains={"lam_w": 0.5}).gains == {"lam_v": 1.5, "lam_w": 0.5}


def test_section_3_4_a_fixed_camera_watches_the_hand(scene):
    """Camera to hand: a fixed camera films a patch on the end effector; the law's twist
    is the patch frame's, which the resolver controls (R* from the set-up, as known a
    priori)."""
    from armservo.servo_setups import FixedCamera

    frame = scene.robot.model.frames[scene.robot.ee_frame_id].name
    cam = SyntheticCamera.watching(scene.robot, scene.home, frame, depth=0.5)
    desired = cam.pixels(scene.home)
    assert np.max(np.linalg.norm(cam.pixels(scene.start) - desired, axis=1)) > 20
    hand = FixedCamera(frame, cam.rotation_to(scene.home))
    servo = armservo.Servo(scene.robot, desired, law="camera-to-hand", hand=hand,
                           normal=[0.0, 0.0, 1.0])
    assert servo.resolver.frame_id == scene.robot.ee_frame_id
    _converges(scene, servo, cam, 8.0, 0.01, "CameraToHandTracker")
    with pytest.raises(ConfigError, match="needs hand=FixedCamera"):
        scene.servo(law="camera-to-hand")
    with pytest.raises(ConfigError, match="does not use it"):
        scene.servo(hand=hand)
    with pytest.raises(UnknownFrameError, match="no_such_frame"):
        scene.servo(law="camera-to-hand", hand=FixedCamera("no_such_frame", np.eye(3)))
    with pytest.raises(ConfigError, match="R\\* is not a rotation matrix"):  # up front
        FixedCamera(frame, 2.0 * np.eye(3))
    with pytest.raises(ConfigError, match="a robot frame's name"):
        FixedCamera(3, np.eye(3))
    with pytest.raises(ConfigError, match="s_hat0"):
        FixedCamera(frame, np.eye(3), s_hat0=(0.0, np.nan, 0.0))


class DaisyScene:
    """``arm-daisy-chain``'s set-up: the arm carries pi, a drone camera I on its own
    path films it and the stationary pi*, and the fixed I_R recorded the desired images
    of pi. ``pixels(t, q)`` is the ground truth that makes the measurements (its own
    kinematics data), ``true_error`` checks the result against the taught poses."""

    def __init__(self, name: str):
        import pinocchio as pin

        from armservo.scenarios.registry import REGISTRY
        from armservo.scenarios.scenario import ScenarioOptions

        built = REGISTRY["arm-daisy-chain"].build(ScenarioOptions(robot=name, duration=8.0))
        self.teach, self.rig = built.teaching, built.teaching.rig
        self.robot, self.fid = self.rig.arm.robot, self.rig.arm.frame_id
        self.start = built.plant.body.q.copy()
        self.data = self.robot.model.createData()
        self._pin = pin
        T_ref = self.rig.teaching_view.mount.pose(0.0, self.rig.reference)
        self.chain = armservo.DaisyChain(  # R_r*: F* relative to I_R, known a priori
            self.robot.model.frames[self.fid].name, self.rig.teaching_view.camera.A,
            (T_ref.inverse() * self.rig.reference).rotation, self.rig.body_points)

    def servo(self, **kw) -> armservo.Servo:
        kw.setdefault("reference", self.teach.p_star)
        kw.setdefault("chain", self.chain)
        return armservo.Servo(self.robot, self.teach.images, times=self.teach.times,
                              law="daisy-chain", camera=self.rig.view.camera,
                              z_star_hat0=1.0, **kw)

    def _in_I(self, t: float, X: np.ndarray) -> np.ndarray:
        from armservo.sim.truth import project_pinhole

        T = self.rig.view.mount.pose(t, None)  # the drone's
        return project_pinhole(self.rig.view.camera.A, (X - T.translation) @ T.rotation)

    def patch(self, q: np.ndarray) -> np.ndarray:
        self._pin.framesForwardKinematics(self.robot.model, self.data, q)
        T = self.data.oMf[self.fid]
        return self.rig.body_points @ T.rotation.T + T.translation

    def pixels(self, t: float, q: np.ndarray) -> np.ndarray:
        """pi, then pi*, in camera I at ``t``."""
        return self._in_I(t, np.vstack((self.patch(q), self.rig.world_points)))

    def true_error(self, t: float, q: np.ndarray, dt: float) -> float:
        """Largest pixel distance in I between pi and pi at its taught pose F_d(t)."""
        from armservo.sim.truth import Poses

        poses = self.teach.desired_poses
        F_d = Poses(poses[min(round(t / dt), len(poses) - 1)][None])
        X_d = self.rig.body_points @ F_d.R[0].T + F_d.x[0]
        return float(np.max(np.linalg.norm(self._in_I(t, self.patch(q))
                                           - self._in_I(t, X_d), axis=1)))


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_chapter_4_a_moving_camera_films_the_hand_and_a_stationary_patch(name):
    """Chapter 4's daisy chain in the user's loop: the measurements are pi then pi* in
    the drone camera; the desired images are I_R's. Measured on both arms: 36 px at the
    start, 2.2 px at 4 s, 0.0046 px at 8 s (true error in I against the taught pose)."""
    from armservo.errors import CameraParameterError, DegenerateFeaturesError

    ds = DaisyScene(name)
    servo = ds.servo()
    assert servo.n_rows == 8 and servo.resolver.frame_id == ds.fid
    assert servo.gains.K_v.tolist() == [3.0, 3.0, 3.0]  # arm-daisy-chain's
    driver = KinematicDriver(ds.robot, ds.start, DT)
    assert ds.true_error(0.0, ds.start, DT) > 20
    sent, cmd = [], None
    for _ in range(8000):
        t, q, _ = driver.read_state()
        cmd = servo.step(q, ds.pixels(t, q), t)
        driver.command(cmd.qd)
        sent.append(cmd.qd)
    t, q, _ = driver.read_state()
    assert type(servo.law).__name__ == "DaisyChainTracker"
    assert cmd.status == "servoing" and cmd.pixel_error_px < 0.01 and cmd.p_d.shape == (4, 2)
    assert ds.true_error(t, q, DT) < 0.01, ds.true_error(t, q, DT)
    _assert_within_limits(ds.robot, np.array(sent))
    assert ds.robot.limit_violation(q) == 0.0 and servo.stops == []
    # pi alone (4 rows, not 8) is a controlled stop, the law's state unchanged
    state = servo.law.state.copy()
    cmd = servo.step(q, ds.pixels(t, q)[:4], t + DT)
    assert cmd.status.startswith("stopping: InvalidMeasurementError")
    assert np.array_equal(servo.law.state, state)
    # the set-up is checked up front
    frame = ds.chain.frame
    with pytest.raises(ConfigError, match="needs chain=DaisyChain"):
        ds.servo(chain=None)
    with pytest.raises(ConfigError, match="needs reference= p_r\\*"):
        ds.servo(reference=None)
    with pytest.raises(ConfigError, match="does not use normal= or views="):
        ds.servo(normal=[0.0, 0.0, 1.0])
    with pytest.raises(ConfigError, match="chain= is Chapter 4's set-up"):
        armservo.Servo(ds.robot, ds.teach.images[0], normal=[0.0, 0.0, 1.0], chain=ds.chain)
    with pytest.raises(UnknownFrameError, match="no_such_frame"):
        ds.servo(chain=armservo.DaisyChain("no_such_frame", ds.chain.A2, ds.chain.R_r_star,
                                           ds.chain.s))
    with pytest.raises(ConfigError, match="R_r\\* is not a rotation matrix"):
        armservo.DaisyChain(frame, ds.chain.A2, 2.0 * np.eye(3), ds.chain.s)
    with pytest.raises(ConfigError, match="N >= 4"):
        armservo.DaisyChain(frame, ds.chain.A2, np.eye(3), ds.chain.s[:3])
    with pytest.raises(CameraParameterError):
        armservo.DaisyChain(frame, np.ones((3, 3)), np.eye(3), ds.chain.s)
    s = ds.chain.s
    bent = s.copy()
    bent[3, 2] += 0.01  # pi is planar
    with pytest.raises(ConfigError, match="must span a plane"):
        armservo.DaisyChain(frame, ds.chain.A2, np.eye(3), bent)
    line = s.copy()
    line[2] = 0.5 * (s[0] + s[1])
    with pytest.raises(ConfigError, match="no 4 points in general position"):
        armservo.DaisyChain(frame, ds.chain.A2, np.eye(3), line)
    five = np.vstack((s, 0.5 * (s[0] + s[2]) + 0.1 * (s[1] - s[0])))  # in the plane
    with pytest.raises(ConfigError, match="has 5 points, the desired images 4"):
        ds.servo(chain=armservo.DaisyChain(frame, ds.chain.A2, ds.chain.R_r_star, five))
    p_r = ds.teach.p_star.copy()
    p_r[1] = p_r[0]
    with pytest.raises(DegenerateFeaturesError, match="^reference: points 1 and 2"):
        ds.servo(reference=p_r)


def test_chapter_5_tracks_through_a_catadioptric_camera(scene):
    """Chapter 5's law in the same loop: the wrist camera is a central catadioptric one
    (xi = 0.8), the pixels its projection (5-17)."""
    from armservo.geometry.catadioptric import CatadioptricCamera

    spec = scene.robot.config.camera
    cata = CatadioptricCamera(spec.A, 0.8, spec.resolution)
    cam = SyntheticCamera.facing(scene.robot, scene.home, depth=0.5, sensor=cata)
    desired = cam.pixels(scene.home)
    pinhole = scene.pixels(scene.home)
    assert np.max(np.abs(desired - pinhole)) > 20  # not the pinhole's image
    servo = armservo.Servo(scene.robot, desired, law="catadioptric", camera=cata,
                           normal=[0.0, 0.0, 1.0])
    _converges(scene, servo, cam, 8.0, 0.01, "CatadioptricTracker")


def test_the_camera_model_must_fit_the_law(scene):
    from armservo.geometry.camera import PinholeCamera
    from armservo.geometry.catadioptric import CatadioptricCamera

    spec = scene.robot.config.camera
    cata = CatadioptricCamera(spec.A, 0.8, spec.resolution)
    with pytest.raises(ConfigError, match="needs a pinhole camera"):
        scene.servo(camera=cata)
    with pytest.raises(ConfigError, match="needs a CatadioptricCamera"):
        scene.servo(law="catadioptric")
    with pytest.raises(ConfigError, match="has its own"):
        scene.servo(law="catadioptric", camera=cata, resolution=(640, 480))
    with pytest.raises(ConfigError, match="3x3 intrinsic matrix or a camera"):
        scene.servo(camera="webcam")
    servo = scene.servo(camera=PinholeCamera(spec.A, spec.resolution))
    assert servo.lens is None and np.array_equal(servo.A, spec.A)

# vanishing directions in the home camera frame; the first one's point is off the image
DIRECTIONS = np.array([[1.5, 0.3, 1.0], [0.3, -0.3, 1.0], [-0.3, 0.3, 1.0], [-0.3, -0.3, 1.0]])


@pytest.fixture(scope="module")
def vanishing_camera(scene):
    return SyntheticCamera.facing(scene.robot, scene.home, depth=0.5, directions=DIRECTIONS)


@pytest.mark.parametrize("law", ["calibration-error", "uncalibrated"])
def test_chapters_6_and_7_regulate_with_a_wrong_camera(scene, vanishing_camera, law):
    """Chapter 6 knows a wrong A_hat, Chapter 7 only bounds around that wrong nominal A
    (the true one is within them): both converge from the features and four vanishing
    points, one of them outside the image, within every limit."""
    from armservo.scenarios.registry import wrong_intrinsics

    cam = vanishing_camera
    desired = cam.pixels(scene.home)
    w, h = scene.robot.config.camera.resolution
    assert desired.shape == (8, 2) and not 0 <= desired[4, 0] <= w
    servo = armservo.Servo(scene.robot, desired, law=law, vanishing_points=4,
                           camera=wrong_intrinsics(scene.robot.config.camera.A))
    assert servo.n_features == 4 and servo.n_rows == 8
    seconds, tol, name = {"calibration-error": (8.0, 1e-3, "CalibrationErrorController"),
                          "uncalibrated": (12.0, 0.01, "UncalibratedServo")}[law]
    _converges(scene, servo, cam, seconds, tol, name)


def test_vanishing_point_options_are_checked(scene, vanishing_camera):
    desired = vanishing_camera.pixels(scene.home)
    robot = scene.robot
    with pytest.raises(ConfigError, match="needs vanishing_points >= 4"):
        armservo.Servo(robot, desired, law="uncalibrated")
    with pytest.raises(ConfigError, match="uses no vanishing points"):
        armservo.Servo(robot, desired, law="hu", vanishing_points=4, normal=[0, 0, 1])
    with pytest.raises(ConfigError, match="an integer >= 0"):
        armservo.Servo(robot, desired, law="uncalibrated", vanishing_points=4.0)
    with pytest.raises(ConfigError, match="regulates to one desired image"):
        armservo.Servo(robot, np.stack([desired, desired]), times=[0.0, 1.0],
                       law="calibration-error", vanishing_points=4)
    for kw in ({"normal": [0, 0, 1]}, {"reference": desired}, {"views": [desired]}):
        with pytest.raises(ConfigError, match="does not use it"):
            armservo.Servo(robot, desired, law="calibration-error", vanishing_points=4, **kw)
    with pytest.raises(InvalidMeasurementError, match=r"\(N \+ 4, 2\)"):
        armservo.Servo(robot, desired[:7], law="calibration-error", vanishing_points=4)
    with pytest.raises(ConfigError, match="CalibrationErrorGains"):
        armservo.Servo(robot, desired, law="calibration-error", vanishing_points=4,
                       gains={"K_w": 1.0})
    with pytest.raises(ConfigError, match="a dict of"):
        armservo.Servo(robot, desired, law="uncalibrated", vanishing_points=4,
                       gains={"lam": 1.0})
    servo = armservo.Servo(robot, desired, law="uncalibrated", vanishing_points=4,
                           gains={"focal_margin": 0.3})
    assert servo.gains["focal_margin"] == 0.3 and servo.gains["K_w"] == (2.2, 1.5, 1600.0)
    # a measurement without its vanishing points stops the servo (at rest), the law unbuilt
    cmd = servo.step(scene.start, desired[:4], 0.0)
    assert cmd.status.startswith("stopped: InvalidMeasurementError: pixels must be (8, 2)")
    assert servo.law is None

def test_tracks_a_desired_image_sequence(scene):
    """A recorded desired sequence (the camera moving about home) is tracked."""
    times = np.arange(0.0, 8.0 + 1e-9, 0.02)
    wave = np.zeros(scene.truth.nv)
    wave[0], wave[-1] = 0.1, 0.15
    images = np.array([scene.pixels(scene.home + wave * np.sin(0.5 * t)) for t in times])
    servo = armservo.Servo(scene.robot, images, times=times, reference=scene.desired,
                           normal=[0.0, 0.0, 1.0])
    driver = KinematicDriver(scene.robot, scene.home, DT)
    qd, _ = _loop(scene, servo, driver, 8.0)
    t, q, _ = driver.read_state()
    want = scene.pixels(scene.home + wave * np.sin(0.5 * t))
    err = np.max(np.linalg.norm(scene.pixels(q) - want, axis=1))
    assert err < 0.5, err
    _assert_within_limits(scene.robot, qd)


@pytest.mark.parametrize("fault", ["nan", "lost", "out of image"])
def test_a_bad_measurement_is_a_controlled_stop(scene, fault):
    servo = scene.servo()
    driver = KinematicDriver(scene.robot, scene.start, DT)
    k_fault = 300  # mid-motion

    def measure(k, q):
        p = scene.pixels(q)
        if k >= k_fault:
            if fault == "nan":
                p[2] = np.nan
            elif fault == "lost":
                p = p[:3]
            else:
                p[1] = [-5.0, 10.0]
        return p

    sent, before = _loop(scene, servo, driver, k_fault * DT)
    state = servo.law.state.copy()
    qd, cmd = _loop(scene, servo, driver, 1.0, lambda k, q: measure(k + k_fault, q))
    assert np.abs(before.qd).max() > 0.05  # it was moving
    np.testing.assert_array_equal(servo.law.state, state)  # the law's state unchanged
    kind = {"nan": "InvalidMeasurementError", "lost": "InvalidMeasurementError",
            "out of image": "FeaturesOutOfViewError"}[fault]
    assert cmd.stopped and kind in cmd.status
    assert len(servo.stops) == 1 and kind in servo.stops[0]["reason"]
    rest = np.flatnonzero(~np.abs(qd).any(axis=1))
    assert rest.size and rest[0] * DT < 1.0  # at rest within 1 s
    _assert_within_limits(scene.robot, np.vstack([sent, qd]))
    assert not driver.read_state()[2].any()


def test_a_still_desired_sequence_without_a_normal_says_how_to_give_it(scene):
    """Two identical desired images and a first view at the same pose leave n*
    ambiguous: a controlled stop whose reason names the option."""
    still = np.stack([scene.desired, scene.desired])
    servo = armservo.Servo(scene.robot, still, times=[0.0, 1.0])
    cmd = servo.step(scene.home, scene.desired, 0.0)
    assert cmd.status.startswith("stopped: DecompositionError"), cmd.status  # at rest
    assert "normal= n* (armservo servo --normal NX,NY,NZ) or views=" in cmd.status
    assert servo.law is None


def test_watchdog_stops_a_stale_camera(scene):
    """Frames at 30 /s, then none: the stop begins 5 frame periods after the last one."""
    fp = 1.0 / 30.0
    servo = scene.servo(frame_period=fp, watchdog_periods=5)
    driver = KinematicDriver(scene.robot, scene.start, DT)
    stall = 1.0  # s: the camera stalls
    last = {"t": None}

    def measure(k, q):
        t = k * DT
        if t < stall and (last["t"] is None or t - last["t"] >= fp - 1e-12):
            last["t"] = t
            return scene.pixels(q)
        return None

    qd, cmd = _loop(scene, servo, driver, 2.5, measure)
    assert cmd.stopped and "StaleMeasurement" in cmd.status
    stop = servo.stops[0]
    assert stop["t"] - last["t"] == pytest.approx(5 * fp, abs=1.5 * DT)
    assert stop["at_rest_t"] - stop["t"] < 1.0
    k0 = round(stop["t"] / DT)
    assert np.abs(qd[k0 - 1]).max() > 0.01  # it was moving when the camera stalled
    _assert_within_limits(scene.robot, qd)


def test_the_limits_hold_in_robot_time_when_ticks_are_missed(scene):
    """A loop that misses ticks (the robot holds a command for 1 to 12 periods): the sent
    commands, differenced over the robot time between them, stay within the acceleration
    and jerk limits, through the servo and its stop (which runs at the acceleration
    limit). Counted per period instead, a late tick would read as a jerk step."""
    servo = scene.servo()
    driver = KinematicDriver(scene.robot, scene.start, DT)
    held = np.random.default_rng(7).choice([1, 1, 1, 1, 2, 3, 12], size=4000)  # 12: a stall
    sent, cmd = [(-DT, np.zeros(scene.robot.nv))], None
    for m in held:
        t, q, _ = driver.read_state()
        cmd = servo.step(q, scene.pixels(q), t) if t < 1.2 else \
            servo.stop(q, t, "test stop") if not servo.stopping else servo.step(q, None, t)
        sent.append((t, cmd.qd))
        for _ in range(m):  # the robot holds it until the next one comes
            driver.command(cmd.qd)
        if cmd.stopped:
            break
    assert cmd.stopped, cmd.status
    t = np.array([s[0] for s in sent])
    v = np.array([s[1] for s in sent])
    a = np.diff(v, axis=0) / np.diff(t)[:, None]
    j = np.diff(np.vstack([np.zeros(scene.robot.nv), a]), axis=0) / np.diff(t)[:, None]
    assert np.max(np.abs(a) / scene.robot.a_max) > 0.9  # the stop: at the limit
    assert np.all(np.abs(a) <= scene.robot.a_max * (1 + 1e-9))
    assert np.all(np.abs(j) <= scene.robot.j_max * (1 + 1e-9))


def test_stop_on_request(scene):
    servo = scene.servo()
    driver = KinematicDriver(scene.robot, scene.start, DT)
    sent, _ = _loop(scene, servo, driver, 0.3)
    t, q, _ = driver.read_state()
    cmd = servo.stop(q, t, "SIGINT")
    assert cmd.status == "stopping: SIGINT"
    out = [sent, cmd.qd[None]]
    driver.command(cmd.qd)
    while not cmd.stopped:
        t, q, _ = driver.read_state()
        cmd = servo.step(q, scene.pixels(q), t)  # measurements are ignored while stopping
        driver.command(cmd.qd)
        out.append(cmd.qd[None])
        assert t < 1.3
    qd = np.vstack(out)
    _assert_within_limits(scene.robot, qd)
    assert servo.stops[0]["at_rest_t"] - servo.stops[0]["t"] < 1.0


def test_bad_q_or_t_is_refused_and_changes_nothing(scene):
    a, b = scene.servo(), scene.servo()
    q = scene.start.copy()
    for k in range(5):
        a.step(q, scene.pixels(q), k * DT)
        b.step(q, scene.pixels(q), k * DT)
    with pytest.raises(InvalidRobotInputError):
        a.step(np.full(scene.robot.nq, np.nan), scene.pixels(q), 5 * DT)
    with pytest.raises(InvalidRobotInputError):
        a.step(q[:-1], scene.pixels(q), 5 * DT)
    with pytest.raises(InvalidRobotInputError):
        a.step(q, scene.pixels(q), float("nan"))
    with pytest.raises(InvalidRobotInputError):
        a.step(q, scene.pixels(q), 2 * DT)  # back in time
    ca, cb = a.step(q, scene.pixels(q), 5 * DT), b.step(q, scene.pixels(q), 5 * DT)
    np.testing.assert_array_equal(ca.qd, cb.qd)
    assert not a.stopping


def test_config_errors(scene):
    with pytest.raises(ConfigError, match="unknown law"):
        scene.servo(law="ibvs-magic")
    with pytest.raises(ConfigError, match="dt"):
        scene.servo(dt=0.0)
    with pytest.raises(ConfigError, match="normal"):
        armservo.Servo(scene.robot, scene.desired)  # regulation: n* or views needed
    with pytest.raises(ConfigError, match="watchdog"):
        scene.servo(watchdog_periods=0)
    with pytest.raises(ConfigError, match="unknown resolver backend 'ikfast'"):
        scene.servo(resolver="ikfast")
    with pytest.raises(ConfigError, match="unknown secondary objective 'elbow-up'"):
        scene.servo(secondary="elbow-up")
    with pytest.raises(InvalidMeasurementError):
        armservo.Servo(scene.robot, scene.desired[:3], normal=[0, 0, 1])  # 3 points
    with pytest.raises(InvalidMeasurementError):
        armservo.Servo(scene.robot, np.stack([scene.desired] * 3), times=[0.0, 1.0, 0.5],
                       normal=[0, 0, 1])
    with pytest.raises(ConfigError, match="no such"):
        armservo.Servo(scene.robot, "/nonexistent/ref.avi", normal=[0, 0, 1])
    with pytest.raises(ConfigError, match="not pixels, an .npz, a video file"):
        armservo.Servo(scene.robot, __file__, normal=[0, 0, 1])  # a .py file
    with pytest.raises(ConfigError, match="detector"):
        armservo.Servo(scene.robot, Path(__file__).parent, normal=[0, 0, 1])  # frames


@pytest.mark.parametrize("law", ["hu", "ibvs", "pbvs", "2.5d"])
def test_degenerate_desired_images_are_refused_up_front(scene, law):
    """Coincident or collinear desired features, in any image of a sequence, in the
    reference or in a view: refused when the servo is made, the argument named."""
    from armservo.errors import DegenerateFeaturesError

    one = scene.desired.copy()
    one[1] = one[0]
    with pytest.raises(DegenerateFeaturesError, match=r"^desired: points 1 and 2 coincide"):
        armservo.Servo(scene.robot, one, law=law, normal=[0, 0, 1])
    seq = np.stack([scene.desired] * 5)
    seq[3, 2] = seq[3, 0] + 0.25 * (seq[3, 1] - seq[3, 0])  # on the line of 1 and 2
    with pytest.raises(DegenerateFeaturesError, match=r"^desired\[3\]: no 4 points"):
        armservo.Servo(scene.robot, seq, times=np.arange(5) * 0.1, law=law, normal=[0, 0, 1])
    if law == "hu":
        with pytest.raises(DegenerateFeaturesError, match="^reference: points 1 and 2"):
            armservo.Servo(scene.robot, seq[:3], times=[0.0, 0.1, 0.2], reference=one)
        with pytest.raises(DegenerateFeaturesError, match=r"^views\[1\]: points 1 and 2"):
            armservo.Servo(scene.robot, scene.desired, views=[scene.desired, one])
        nan = scene.desired.copy()
        nan[2, 0] = np.nan
        with pytest.raises(InvalidMeasurementError, match="^reference .*NaN/inf in image 0"):
            armservo.Servo(scene.robot, seq[:3], times=[0.0, 0.1, 0.2], reference=nan)
    kw = {"target": scene.camera.points} if law == "pbvs" else {}
    assert len(armservo.Servo(scene.robot, seq[:3], times=[0.0, 0.1, 0.2], law=law,
                              normal=[0, 0, 1], **kw).images) == 3  # the good ones pass


def test_converges_on_the_mujoco_plant(scene):
    """The same loop on the dynamic plant: measured q, physics at 1 kHz."""
    servo = scene.servo()
    driver = MujocoDriver(scene.robot, scene.start, DT)
    qd, _ = _loop(scene, servo, driver, 8.0)
    _, q, _ = driver.read_state()
    err = np.max(np.linalg.norm(scene.pixels(q) - scene.desired, axis=1))
    assert err < 0.1, err
    _assert_within_limits(scene.robot, qd)
    assert scene.robot.limit_violation(q) == 0.0


def test_stop_refuses_a_bad_time(scene):
    servo = scene.servo()
    q = scene.start.copy()
    servo.step(q, scene.pixels(q), 0.5)
    for t in (float("nan"), 0.1, "1"):
        with pytest.raises(InvalidRobotInputError):
            servo.stop(q, t)
    assert not servo.stopping and servo.stops == []


def test_numpy_times_and_unreadable_files(scene, tmp_path):
    servo = scene.servo(dt=np.float32(1e-3))
    q = scene.start.copy()
    assert servo.step(q, scene.pixels(q), np.float32(0.0)).status == "servoing"
    assert servo.step(q, scene.pixels(q), np.int64(1)).status == "servoing"
    bad = tmp_path / "junk.npz"
    bad.write_text("not a zip")
    (tmp_path / "dir.npz").mkdir()
    for path in (bad, tmp_path / "dir.npz"):
        with pytest.raises(ConfigError, match="npz"):
            armservo.Servo(scene.robot, path, normal=[0, 0, 1])
    cmd = servo.step(q, [["a", "b"]] * 4, 1.001)  # not numbers: a controlled stop
    assert cmd.status.startswith("stopping: InvalidMeasurementError")


def test_the_law_is_compiled_before_the_first_step():
    """A first compile takes seconds, which a robot's clock does not wait for (a cold
    cache once made ``armservo servo`` on franky-sim miss its file's frames): the Servo
    loads its law's kernel, the stop's and its resolver's posture stage (7 joints) when
    made. In a fresh process, so nothing else loaded them."""
    import subprocess
    import sys

    code = """
import numpy as np, armservo
from armservo.control.quaternion_tracking import step_3_3
from armservo.robot.null_space import stage2_line
from armservo.robot.qp_kernels import stop_command
from armservo.sim.synthetic_camera import SyntheticCamera
for name in ("ur5", "panda"):  # the Panda's: its posture stage's too
    robot = armservo.load_robot(name)
    cam = SyntheticCamera.facing(robot, robot.q_home, depth=0.5)
    assert not step_3_3.signatures or name != "ur5"
    assert not stage2_line.signatures
    servo = armservo.Servo(robot, cam.pixels(robot.q_home), normal=[0.0, 0.0, 1.0])
print(len(step_3_3.signatures), len(stop_command.signatures), len(stage2_line.signatures),
      servo.law is None)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["1", "1", "1", "True"], r.stdout
