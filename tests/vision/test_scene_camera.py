"""The 3-D rendered camera (MuJoCo offscreen): its projection is the PinholeCamera's, the
detector finds the rendered X-corners where ``camera.project`` puts them, and the robot's
links (and obstacles) really hide the target."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from armservo.errors import (
    CameraParameterError,
    ConfigError,
    FeaturesOutOfViewError,
    InvalidMeasurementError,
    InvalidRobotInputError,
)
from armservo.geometry.camera.lens import Lens
from armservo.geometry.camera.pinhole import PinholeCamera
from armservo.robot import load_robot
from armservo.robot.obstacles import Obstacle, Scene
from armservo.vision.errors import FeatureLostError
from armservo.vision.features import CornerDetector
from armservo.vision.scene_camera import SceneCamera
from armservo.vision.target import Target

# fx != fy, the principal point off the image centre (160, 120)
A = np.array([[300.0, 0.0, 170.3], [0.0, 280.0, 110.6], [0.0, 0.0, 1.0]])
RES = (320, 240)
PROJECTION_TOL = 0.05  # px: MuJoCo's camera vs camera.project (measured ~1e-5)
DETECTION_RMS = 0.1  # px: detected corners vs camera.project, close views (measured <= 0.071)
FAR_RMS = 0.25  # px: the smaller corners of the occlusion scenes (measured 0.07-0.12)


def lookat(eye, at, up=(0.0, 0.0, 1.0)) -> pin.SE3:
    """The camera pose (z forward, y down) at ``eye`` looking at ``at``."""
    eye, at = np.asarray(eye, float), np.asarray(at, float)
    z = (at - eye) / np.linalg.norm(at - eye)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    return pin.SE3(np.column_stack([x, np.cross(z, x), z]), eye)


def in_camera(T_world_camera: pin.SE3, P_world: np.ndarray) -> np.ndarray:
    return (P_world - T_world_camera.translation) @ T_world_camera.rotation


def rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(((a - b) ** 2).sum(axis=1).mean()))


@pytest.fixture(scope="module")
def target() -> Target:
    return Target.square_patch(0.05)


@pytest.fixture(scope="module")
def camera() -> PinholeCamera:
    return PinholeCamera(A, RES)


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


@pytest.fixture(scope="module")
def ur5_view(ur5, camera, target):
    with SceneCamera(ur5, camera, target) as sc:
        yield sc


def close_poses():
    """(T_world_camera, T_world_patch): the patch 0.3-0.45 m in front, tilted."""
    out = []
    for rpy, off, dist in [((0.2, -0.3, 0.4), (0.02, 0.01, 0.0), 0.35),
                           ((-0.5, 0.1, 1.2), (-0.03, 0.02, 0.01), 0.45),
                           ((0.0, 0.6, -0.7), (0.0, -0.02, 0.0), 0.3)]:
        Tp = pin.SE3(pin.rpy.rpyToMatrix(*rpy), np.array([0.6, 0.5, 0.4]))
        off = np.asarray(off)
        out.append((lookat(Tp.translation + dist * Tp.rotation[:, 2] + off,
                           Tp.translation + 0.5 * off), Tp))
    return out


def through_link(robot, q, a: str, b: str):
    """Camera and patch on either side of the segment between frames ``a`` and ``b``:
    the camera 0.35 m before its midpoint, the patch 0.2 m behind it, facing the camera."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    pa, pb = (data.oMf[robot.model.getFrameId(n)].translation for n in (a, b))
    mid, ax = 0.5 * (pa + pb), (pb - pa) / np.linalg.norm(pb - pa)
    n = np.cross(ax, [0.0, 0.0, 1.0])
    n /= np.linalg.norm(n)
    Tp = pin.SE3(np.column_stack([ax, np.cross(n, ax), n]), mid - 0.2 * n)
    return lookat(mid + 0.35 * n, mid), Tp


# -- the projection --------------------------------------------------------------------
def test_mujoco_camera_projects_like_the_pinhole(ur5_view, ur5, camera):
    """MuJoCo's own camera (the renderer scene's OpenGL camera: pose and frustum) puts
    3-D points on camera.project's pixels, all over the image."""
    worst = 0.0
    rng = np.random.default_rng(3)
    for Tc, Tp in close_poses():
        ur5_view.render(ur5.q_home, Tc, Tp)
        uv = np.column_stack([rng.uniform(0, RES[0], 50), rng.uniform(0, RES[1], 50)])
        depth = rng.uniform(0.2, 3.0, 50)
        Xc = np.column_stack([camera.normalize(uv)[:, :2], np.ones(50)]) * depth[:, None]
        Pw = Xc @ Tc.rotation.T + Tc.translation
        worst = max(worst, float(np.abs(ur5_view.pixels(Pw) - camera.project(Xc)).max()))
    assert worst <= PROJECTION_TOL, worst


def test_compiled_intrinsics(ur5_view):
    """The compiled camera: focal lengths in pixels (sensor size = resolution) and the
    principal point's offsets from the image centre, OpenCV's half pixel included."""
    m, c = ur5_view.model, ur5_view.cam_id
    k = ur5_view.supersample
    assert tuple(m.cam_resolution[c]) == (k * RES[0], k * RES[1])
    fx, fy, px, py = m.cam_intrinsic[c]
    assert (fx, fy) == pytest.approx((k * A[0, 0], k * A[1, 1]), rel=1e-6)
    cx, cy = k * A[0, 2] + (k - 1) / 2, k * A[1, 2] + (k - 1) / 2
    assert (px, py) == pytest.approx((k * RES[0] / 2 - 0.5 - cx, k * RES[1] / 2 - 0.5 - cy),
                                     abs=1e-4)


@pytest.mark.parametrize("pose", range(3))
def test_detected_corners_match_the_projection(ur5_view, ur5, camera, target, pose):
    Tc, Tp = close_poses()[pose]
    frame = ur5_view.render(ur5.q_home, Tc, Tp)
    assert frame.shape == (RES[1], RES[0]) and frame.dtype == np.uint8
    truth = camera.project(in_camera(Tc, target.points @ Tp.rotation.T + Tp.translation))
    found = CornerDetector(target, camera).detect(frame)
    assert rms(found, truth) <= DETECTION_RMS
    assert np.abs(found - truth).max() <= 2 * DETECTION_RMS


def test_skewed_camera(ur5, target):
    """MuJoCo cannot skew: the zero-skew view, warped."""
    As = A.copy()
    As[0, 1] = 4.0
    cam = PinholeCamera(As, RES)
    Tc, Tp = close_poses()[0]
    with SceneCamera(ur5, cam, target) as sc:
        assert sc.view_A[0, 1] == 0.0 and sc.view_resolution[0] > RES[0]
        frame = sc.render(ur5.q_home, Tc, Tp)
    truth = cam.project(in_camera(Tc, target.points @ Tp.rotation.T + Tp.translation))
    assert rms(CornerDetector(target, cam).detect(frame), truth) <= 1.5 * DETECTION_RMS


def test_camera_with_a_lens(ur5, target):
    """The pinhole view at the lens's ideal size, remapped: the corners sit at the
    distorted projections."""
    cam = PinholeCamera(A, RES, lens=Lens((-0.3, 0.05, 0.0, 0.0, 0.0)))
    _, Tp = close_poses()[1]
    # the patch off the image centre, where the lens moves it by pixels
    Tc = lookat(Tp.translation + 0.4 * Tp.rotation[:, 2],
                Tp.translation + 0.12 * Tp.rotation[:, 0] - 0.05 * Tp.rotation[:, 1])
    with SceneCamera(ur5, cam, target) as sc:
        frame = sc.render(ur5.q_home, Tc, Tp)
    assert frame.shape == (RES[1], RES[0])
    p = cam.project(in_camera(Tc, target.points @ Tp.rotation.T + Tp.translation))
    found = CornerDetector(target, cam).detect(frame)
    assert rms(found, cam.lens.distort(p, cam.A)) <= 1.5 * DETECTION_RMS
    assert rms(found, p) > 1.0  # the lens did move them


# -- occlusion -------------------------------------------------------------------------
@pytest.mark.parametrize("name, a, b, hider, free", [
    ("ur5", "forearm_link", "wrist_1_link", {"forearm_link"}, (2, -0.9)),
    ("panda", "panda_link4", "panda_link5", {"panda_link4", "panda_link5"}, (3, 1.0)),
])
def test_links_hide_the_target(request, camera, target, name, a, b, hider, free):
    robot = request.getfixturevalue(name)
    q = robot.q_home.copy()
    Tc, Tp = through_link(robot, q, a, b)
    Pw = target.points @ Tp.rotation.T + Tp.translation
    with SceneCamera(robot, camera, target) as sc:
        assert sc.visual_meshes
        hidden = sc.occluders(q, Tc, Pw)
        assert any(h is not None for h in hidden), hidden
        assert {h for h in hidden if h is not None} <= hider, hidden
        with pytest.raises((FeatureLostError, FeaturesOutOfViewError)):
            CornerDetector(target, camera).detect(sc.render(q, Tc, Tp))
        q_free = q.copy()  # the link moved out of the line of sight
        q_free[free[0]] += free[1]
        assert sc.occluders(q_free, Tc, Pw) == [None] * target.n
        found = CornerDetector(target, camera).detect(sc.render(q_free, Tc, Tp))
    assert rms(found, camera.project(in_camera(Tc, Pw))) <= FAR_RMS


def test_obstacle_hides_the_target(ur5, camera, target):
    Tc, Tp = close_poses()[0]
    mid = 0.5 * (Tc.translation + Tp.translation)
    post = Obstacle("post", "cylinder", (0.03, 0.5), pin.SE3(np.eye(3), mid))
    Pw = target.points @ Tp.rotation.T + Tp.translation
    with SceneCamera(ur5, camera, target, scene=Scene((post,))) as sc:
        assert sc.obstacle_geoms == ("post",)
        hidden = sc.occluders(ur5.q_home, Tc, Pw)
        assert "post" in hidden and set(hidden) <= {"post", None}
        with pytest.raises((FeatureLostError, FeaturesOutOfViewError)):
            CornerDetector(target, camera).detect(sc.render(ur5.q_home, Tc, Tp))


# -- bad input ---------------------------------------------------------------------------
def test_bad_construction(ur5, camera, target):
    with pytest.raises(CameraParameterError):
        SceneCamera(ur5, object(), target)
    with pytest.raises(ConfigError):
        SceneCamera(ur5, camera, "patch")
    with pytest.raises(ConfigError):
        SceneCamera("ur5", camera, target)
    with pytest.raises(ConfigError):
        SceneCamera(ur5, camera, target, supersample=0)
    with pytest.raises(ConfigError):
        SceneCamera(ur5, camera, target, scene=[1, 2])


def test_bad_state(ur5_view, ur5):
    Tc, Tp = close_poses()[0]
    with pytest.raises(InvalidRobotInputError):
        ur5_view.render(ur5.q_home[:3], Tc, Tp)
    with pytest.raises(InvalidRobotInputError):
        ur5_view.render(np.full(ur5.nq, np.nan), Tc, Tp)
    with pytest.raises(InvalidMeasurementError):
        ur5_view.render(ur5.q_home, np.eye(3), Tp)
    bad = np.eye(4)
    bad[:3, :3] *= 2.0  # not a rotation
    with pytest.raises(InvalidMeasurementError):
        ur5_view.render(ur5.q_home, Tc, bad)
    with pytest.raises(InvalidMeasurementError):
        ur5_view.occluders(ur5.q_home, Tc, np.zeros((3, 2)))


def test_close(ur5, camera, target):
    sc = SceneCamera(ur5, camera, target, supersample=1)
    Tc, Tp = close_poses()[0]
    assert sc.render(ur5.q_home, Tc, Tp).shape == (RES[1], RES[0])
    sc.close()
    sc.close()  # idempotent
    with pytest.raises(RuntimeError):
        sc.render(ur5.q_home, Tc, Tp)


def test_shadows_from_the_options_to_the_light(ur5, camera, target):
    """``--shadows`` reaches the 3-D camera's light, and darkens the floor beside the
    arm (the arm stands between the light and the floor); without the 3-D camera it is
    refused."""
    from armservo.cli import build_parser
    from armservo.errors import ConfigError
    from armservo.run_parser import run_options
    from armservo.sim.sensor import Sensor, SensorOptions

    argv = ["run", "arm-regulation", "--features", "detect", "--camera-model", "mujoco",
            "--shadows"]
    opts = run_options(build_parser().parse_args(argv))["sensor"]
    assert opts.shadows is True and SensorOptions("detect").shadows is False
    with pytest.raises(ConfigError, match="--camera-model mujoco"):
        SensorOptions("detect", shadows=True)
    frames = []
    for o in (SensorOptions("detect", camera_model="mujoco"), opts):
        s = Sensor(camera, o, 1e-3, patch=(target.points, lambda t, T: T),
                   world=(ur5, None, 0.0))
        assert bool(s.scene_camera.model.light_castshadow.any()) is o.shadows
        Tc = lookat(np.array([1.2, 0.9, 1.1]), np.array([0.0, 0.0, 0.4]))
        Tp = pin.SE3(np.eye(3), np.array([5.0, 5.0, 0.0]))  # the patch out of view
        frames.append(s.scene_camera.render(ur5.q_home, Tc, Tp).astype(float))
        s.scene_camera.close()
    darker = frames[0] - frames[1]  # grey levels
    assert np.count_nonzero(darker > 10) > 1000  # measured 3766 px, up to 126 darker
    assert darker.min() > -20  # nothing lit more
