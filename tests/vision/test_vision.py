"""The vision layer: target, rendering, X-corner detection, KLT tracking, video files.

Every measured pixel is compared with ``camera.project`` of the true points.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pinocchio as pin
import pytest

from armservo.errors import ConfigError, FeaturesOutOfViewError, InvalidMeasurementError
from armservo.geometry.camera import PinholeCamera
from armservo.geometry.catadioptric import CatadioptricCamera
from armservo.vision import (
    CornerDetector,
    FeatureLostError,
    KLTTracker,
    Target,
    VideoIOError,
    VideoWriter,
    default_background,
    overlay,
    read_video,
    render,
    write_video,
)
from armservo.vision.render import _composite_rays, _layers
from armservo.vision.render_homography import _composite_pinhole

HALF_SIDE = 0.35 * 0.45 * math.tan(math.radians(27.0))  # the arm scenarios' patch, ~0.08 m
SUBPIX = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-5)


@pytest.fixture(scope="module")
def target() -> Target:
    return Target.square_patch(HALF_SIDE)


def pinhole(fx: float = 615.0) -> PinholeCamera:
    return PinholeCamera(np.array([[fx, 0.0, 320.0], [0.0, fx, 240.0], [0.0, 0.0, 1.0]]),
                         (640, 480))


def catadioptric() -> CatadioptricCamera:
    return CatadioptricCamera(np.array([[400.0, 0.0, 320.0], [0.0, 400.0, 240.0],
                                        [0.0, 0.0, 1.0]]), 0.8, (640, 480))


def facing(distance: float, tilt: float = 0.0, azimuth: float = 0.0, roll: float = 0.0,
           offset=(0.0, 0.0)) -> pin.SE3:
    """The patch ``distance`` ahead, facing the camera (its +z towards it, as in the arm
    scenarios), tilted by ``tilt`` about an in-plane axis at ``azimuth``, turned by ``roll``
    about its normal."""
    axis = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])
    R = pin.exp3(axis * tilt) @ pin.utils.rotate("x", math.pi) @ pin.utils.rotate("z", roll)
    return pin.SE3(R, np.array([offset[0], offset[1], distance]))


def truth(camera, T: pin.SE3, target: Target) -> np.ndarray:
    return camera.project(target.points @ T.rotation.T + T.translation)


def random_poses(camera, target: Target, n: int, seed: int, margin: float = 25.0) -> list:
    """Poses with tilts up to 30 deg, distances 0.3-0.7 m, any in-plane rotation, all
    points ``margin`` inside the image."""
    rng = np.random.default_rng(seed)
    w, h = camera.resolution
    out = []
    while len(out) < n:
        T = facing(rng.uniform(0.3, 0.7), math.radians(rng.uniform(0.0, 30.0)),
                   rng.uniform(0.0, 2 * math.pi), rng.uniform(-math.pi, math.pi),
                   rng.uniform(-0.02, 0.02, 2))
        uv = camera.project(target.points @ T.rotation.T + T.translation, check_bounds=False)
        if np.all(uv >= margin) and np.all(uv <= [w - 1 - margin, h - 1 - margin]):
            out.append(T)
    return out


def rms(err: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(np.reshape(err, (-1, 2)) ** 2, axis=1))))


# --- target ---------------------------------------------------------------------------
def test_target_layout(target):
    t = target
    assert t.texture.dtype == np.uint8 and t.n == 4
    # each point is an X-corner: ink top-left and bottom-right (seen from the front)
    cr = t.texture_coordinates(t.points)
    a = 0.5 * t.square / t.pixel_size
    for c, r in cr:
        g = [int(t.texture[int(round(r + dr)), int(round(c + dc))])
             for dc, dr in ((-a, -a), (a, a), (a, -a), (-a, a))]
        assert g[:2] == [t.ink, t.ink] and g[2:] == [t.paper, t.paper]
    # the marker is found in the texture itself, where the target says it is
    det = cv2.aruco.ArucoDetector(t.dictionary, cv2.aruco.DetectorParameters())
    small = cv2.resize(t.texture, None, fx=0.25, fy=0.25, interpolation=cv2.INTER_AREA)
    corners, ids, _ = det.detectMarkers(small)
    assert ids is not None and ids.ravel().tolist() == [t.marker_id]
    expected = (t.texture_coordinates(t.marker_corners) + 0.5) / 4 - 0.5
    assert np.abs(corners[0].reshape(4, 2) - expected).max() < 0.5
    # the marker and its quiet zone clear every checker block
    m = t.marker_size / 2 * (1 + 2 / t.marker_cells)
    assert np.all(np.abs(t.points[:, :2]).max(axis=1) - t.square > m)


def test_target_validation():
    s = 0.08
    with pytest.raises(InvalidMeasurementError):
        Target([[0.0, 0.0, 0.1], [s, 0.0, 0.0], [0.0, s, 0.0], [s, s, 0.0]])
    with pytest.raises(InvalidMeasurementError):
        Target([[0.0, np.nan, 0.0]] * 4)
    with pytest.raises(ConfigError):  # blocks overlap
        Target.square_patch(s, square=0.09)
    with pytest.raises(ConfigError):  # no room for the marker
        Target.square_patch(s, marker_size=0.1)
    with pytest.raises(ConfigError):
        Target.square_patch(s, dictionary="DICT_NOPE")
    with pytest.raises(ConfigError):
        Target.square_patch(s, marker_id=50)
    with pytest.raises(ConfigError):
        Target.square_patch(-s)
    general = Target([[0.1, 0.05, 0.0], [0.12, -0.07, 0.0], [-0.09, 0.08, 0.0],
                      [-0.11, -0.06, 0.0], [0.0, 0.11, 0.0]], marker_id=7)
    assert general.n == 5 and general.marker_id == 7


# --- rendering --------------------------------------------------------------------------
@pytest.mark.parametrize("supersample", [4, 3])
def test_rendered_corners_at_projections_pinhole(target, supersample):
    cam = pinhole()
    errs = []
    for T in random_poses(cam, target, 8, seed=1):
        img = render(cam, T, target, supersample=supersample, background=128.0)
        uv = truth(cam, T, target)
        c = cv2.cornerSubPix(img, (uv + 0.4).astype(np.float32).reshape(-1, 1, 2), (8, 8),
                             (-1, -1), SUBPIX).reshape(-1, 2)
        errs.append(c - uv)
    e = np.concatenate(errs)
    assert rms(e) < 0.1
    assert np.abs(e.mean(axis=0)).max() < 0.03  # no half-pixel shift


def test_rendered_corners_at_projections_catadioptric(target):
    cam = catadioptric()
    rng = np.random.default_rng(2)
    errs = []
    for _ in range(6):
        T = facing(rng.uniform(0.25, 0.4), rng.uniform(0.0, 0.4), rng.uniform(0, 6.3),
                   rng.uniform(-3.1, 3.1), rng.uniform(-0.1, 0.1, 2))
        img = render(cam, T, target)
        uv = truth(cam, T, target)
        c = cv2.cornerSubPix(img, (uv + 0.4).astype(np.float32).reshape(-1, 1, 2), (5, 5),
                             (-1, -1), SUBPIX).reshape(-1, 2)
        errs.append(c - uv)
    assert rms(np.concatenate(errs)) < 0.1
    # beyond the mirror's rim the frame is black
    wide = CatadioptricCamera(np.array([[150.0, 0.0, 320.0], [0.0, 150.0, 240.0],
                                        [0.0, 0.0, 1.0]]), 1.0, (640, 480),
                              rim_angle=math.radians(80.0))
    img = render(wide, facing(0.4), target)
    assert img[0, 0] == 0 and img[240, 320] > 0


def test_render_homography_and_ray_casting_agree(target):
    cam = pinhole()
    T = facing(0.5, 0.4, 0.3, 0.7)
    R, t = T.rotation, T.translation
    face = _layers(target)["front"]
    bg = np.full((480, 640), 128.0, np.float32)
    homography, rays = bg.copy(), bg.copy()
    corners = target.extent @ R.T + t
    _composite_pinhole(bg, homography, cam, R, t, corners, target, face, 4, 640, 480)
    _composite_rays(rays, cam, R, t, target, face, 4, 640, 480)
    d = np.abs(homography - rays)
    assert d.mean() < 0.01 and d.max() < 1.0
    assert np.ptp(homography) > 150  # the target is there


def reference_render(camera, T, target, supersample: int = 4, background=128.0):
    """The plain algorithm: the whole block around the projected texture warped on the
    ``k x`` canvas (grey premultiplied by its coverage, and the coverage, two float32
    warps), averaged down by INTER_AREA, composited over the background, rounded."""
    k = supersample
    R, t = T.rotation, T.translation
    w, h = camera.resolution
    img = np.full((h, w), background, np.float32) if np.isscalar(background) else \
        np.array(background, np.float32)
    G = camera.A @ np.c_[R[:, 0], R[:, 1], t] @ target.H_patch_texture
    p = (target.extent @ R.T + t) @ camera.A.T
    p = p[:, :2] / p[:, 2:]
    u0, u1 = max(math.floor(p[:, 0].min()) - 1, 0), min(math.ceil(p[:, 0].max()) + 1, w - 1)
    v0, v1 = max(math.floor(p[:, 1].min()) - 1, 0), min(math.ceil(p[:, 1].max()) + 1, h - 1)
    if u0 <= u1 and v0 <= v1:
        front = float(-(R[:, 2] @ t)) > 0.0
        grey = target.texture.astype(np.float32) if front else \
            np.full(target.shape, 90.0, np.float32)
        S = np.array([[k, 0.0, k * (0.5 - u0) - 0.5], [0.0, k, k * (0.5 - v0) - 0.5],
                      [0.0, 0.0, 1.0]])  # frame -> canvas: block centres on frame pixels
        size = ((u1 - u0 + 1) * k, (v1 - v0 + 1) * k)
        g, c = (cv2.resize(cv2.warpPerspective(layer, S @ G, size, flags=cv2.INTER_LINEAR,
                                               borderMode=cv2.BORDER_CONSTANT, borderValue=0),
                           (u1 - u0 + 1, v1 - v0 + 1), interpolation=cv2.INTER_AREA)
                for layer in (grey, np.ones(target.shape, np.float32)))
        roi = img[v0:v1 + 1, u0:u1 + 1]
        roi *= 1.0 - c
        roi += g
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("supersample", [4, 3, 1])
def test_render_equals_the_plain_supersampled_reference(target, supersample):
    """Only the pixels near an edge are supersampled, and only around the target: the
    frame is the plain algorithm's within a grey level (a frame pixel's samples at the
    same canvas points; a float rounding may tip a level)."""
    cam = pinhole()
    back = facing(0.45) * pin.SE3(pin.utils.rotate("y", math.pi), np.zeros(3))
    poses = [facing(0.45, 0.15, 0.5, 0.2), facing(0.3, 0.6, 1.0, 0.7),
             facing(0.45, offset=(0.17, 0.0)),  # partly out of the frame
             facing(0.5, 0.3, 2.0, 1.0, offset=(-0.12, 0.1)),  # across the frame's corner
             facing(0.9, 0.2, 0.1, 0.3), facing(0.2, 0.2, 0.1, 0.3),
             facing(0.45, 1.2, 0.3, 0.4), back]  # 69 deg of tilt
    for T in poses:
        for background in (128.0, None):
            bg = default_background((640, 480)) if background is None else background
            new = render(cam, T, target, supersample=supersample, background=background)
            ref = reference_render(cam, T, target, supersample, bg)
            d = np.abs(new.astype(int) - ref)
            assert d.max() <= 1 and np.mean(d > 0) < 0.01, (T, background, d.max())


def test_render_options(target):
    cam = pinhole()
    T = facing(0.45)
    base = render(cam, T, target, background=100.0)
    assert base.shape == (480, 640) and base.dtype == np.uint8
    assert base[5, 5] == 100
    noisy1 = render(cam, T, target, background=100.0, noise_sigma=2.0, rng=5)
    noisy2 = render(cam, T, target, background=100.0, noise_sigma=2.0, rng=5)
    assert np.array_equal(noisy1, noisy2)
    assert 1.5 < np.std(noisy1.astype(float) - base) < 2.5
    bright = render(cam, T, target, background=100.0, exposure=1.5)
    assert bright[5, 5] == 150
    blurred = render(cam, T, target, blur_sigma=2.0)
    assert np.abs(np.diff(blurred.astype(float), axis=1)).max() < \
        np.abs(np.diff(render(cam, T, target).astype(float), axis=1)).max()
    # seen from behind: a plain board, no marker
    back = render(cam, facing(0.45) * pin.SE3(pin.utils.rotate("y", math.pi), np.zeros(3)),
                  target, background=128.0)
    assert np.ptp(back[200:280, 280:360]) == 0
    # a plane through the camera (partly behind it) still renders
    assert render(cam, pin.SE3(pin.utils.rotate("y", math.pi / 2), np.array([0, 0, 0.1])),
                  target).shape == (480, 640)


@pytest.mark.parametrize("kwargs", [
    {"supersample": 0}, {"supersample": 2.5}, {"supersample": True}, {"supersample": 64},
    {"noise_sigma": -1.0}, {"noise_sigma": float("nan")}, {"noise_sigma": "2"},
    {"blur_sigma": -0.5}, {"blur_sigma": float("inf")}, {"exposure": 0.0},
    {"exposure": -1.0}, {"background": np.zeros((10, 10))}, {"background": 300.0},
    {"background": "grey"}, {"rng": "seed"},
])
def test_render_arguments_validated(target, kwargs):
    with pytest.raises(ConfigError):
        render(pinhole(), facing(0.45), target, **kwargs)


def test_render_pose_and_target_validated(target):
    cam = pinhole()
    with pytest.raises(InvalidMeasurementError):
        render(cam, np.full((4, 4), np.nan), target)
    with pytest.raises(InvalidMeasurementError):
        render(cam, np.eye(3), target)
    with pytest.raises(InvalidMeasurementError):
        render(cam, np.diag([2.0, 1.0, 1.0, 1.0]), target)
    with pytest.raises(ConfigError):
        render(cam, facing(0.45), target.texture)


# --- detection ------------------------------------------------------------------------
@pytest.mark.parametrize("fx", [615.0, 800.0])
def test_detection_noise_free(target, fx):
    cam = pinhole(fx)
    det = CornerDetector(target, cam)
    errs = [det.detect(render(cam, T, target)) - truth(cam, T, target)
            for T in random_poses(cam, target, 12, seed=int(fx))]
    e = np.concatenate(errs)
    assert rms(e) <= 0.05
    assert np.hypot(*e.T).max() <= 0.1


def test_detection_with_noise(target):
    cam = pinhole()
    det = CornerDetector(target, cam)
    rng = np.random.default_rng(11)
    errs = [det.detect(render(cam, T, target, noise_sigma=2.0, rng=rng))
            - truth(cam, T, target) for T in random_poses(cam, target, 12, seed=3)]
    e = np.concatenate(errs)
    assert rms(e) <= 0.1
    assert np.hypot(*e.T).max() <= 0.3


def test_detection_blur_and_exposure(target):
    cam = pinhole()
    det = CornerDetector(target, cam)
    T = facing(0.5, 0.3, 1.0, 0.6)
    for blur, exposure in ((1.0, 0.6), (2.0, 1.3)):
        img = render(cam, T, target, blur_sigma=blur, exposure=exposure, noise_sigma=2.0,
                     rng=0)
        assert np.abs(det.detect(img) - truth(cam, T, target)).max() < 0.2


def test_order_preserved_under_in_plane_rotation(target):
    cam = pinhole()
    det = CornerDetector(target, cam)
    for roll in np.radians(np.arange(0.0, 360.0, 45.0) + 10.0):
        T = facing(0.45, math.radians(20.0), 0.5, roll)
        assert np.abs(det.detect(render(cam, T, target)) - truth(cam, T, target)).max() < 0.2


def test_detection_catadioptric(target):
    cam = catadioptric()
    det = CornerDetector(target, cam)
    rng = np.random.default_rng(4)
    errs = []
    for _ in range(6):
        T = facing(rng.uniform(0.25, 0.4), rng.uniform(0.0, 0.4), rng.uniform(0, 6.3),
                   rng.uniform(-3.1, 3.1), rng.uniform(-0.1, 0.1, 2))
        errs.append(det.detect(render(cam, T, target)) - truth(cam, T, target))
    assert rms(np.concatenate(errs)) <= 0.1


def test_lost_features_raise_typed_errors(target):
    cam = pinhole()
    det = CornerDetector(target, cam)
    with pytest.raises(FeatureLostError):  # nothing but background
        det.detect(render(cam, facing(0.45, offset=(2.0, 0.0)), target))
    with pytest.raises(FeatureLostError):  # the back of the target
        det.detect(render(cam, facing(0.45) * pin.SE3(pin.utils.rotate("y", math.pi),
                                                      np.zeros(3)), target))
    T = facing(0.45)
    img = render(cam, T, target)
    uv = truth(cam, T, target)
    occluded = img.copy()
    cv2.circle(occluded, (int(uv[1, 0]) + 4, int(uv[1, 1]) - 3), 14, target.paper, -1)
    with pytest.raises(FeatureLostError, match="point 2"):
        det.detect(occluded)
    # a corner out of the frame, the marker in it
    T_out = facing(0.45, offset=(0.17, 0.0))
    assert cam.project(target.points @ T_out.rotation.T + T_out.translation,
                       check_bounds=False)[:, 0].max() > 640
    with pytest.raises(FeaturesOutOfViewError):
        det.detect(render(cam, T_out, target))
    with pytest.raises(InvalidMeasurementError):
        det.detect(img.astype(float))


# --- tracking -------------------------------------------------------------------------
def moving_pose(k: int, n: int) -> pin.SE3:
    a = k / n
    return facing(0.45 + 0.1 * a, 0.3 * math.sin(6 * a), 0.4, 2.0 * a,
                  (0.05 * math.sin(3 * a), 0.03 * a))


def test_klt_sequence(target):
    cam = pinhole()
    tracker = KLTTracker(CornerDetector(target, cam))
    rng = np.random.default_rng(8)
    errs = []
    for k in range(30):
        T = moving_pose(k, 30)
        errs.append(tracker.track(render(cam, T, target, noise_sigma=2.0, rng=rng))
                    - truth(cam, T, target))
    assert tracker.detections == 1  # tracked, never re-detected
    e = np.concatenate(errs)
    assert rms(e) <= 0.1 and np.hypot(*e.T).max() <= 0.3


def test_klt_redetects_and_recovers(target):
    cam = pinhole()
    tracker = KLTTracker(CornerDetector(target, cam))
    T = facing(0.45, 0.2, 0.3, 0.1)
    tracker.track(render(cam, T, target))
    # a quarter turn: every corner now sits where another was, with the checker flipped
    T90 = facing(0.45, 0.2, 0.3, 0.1 + math.pi / 2)
    uv = tracker.track(render(cam, T90, target))
    assert tracker.detections == 2 and tracker.lost is not None
    assert np.abs(uv - truth(cam, T90, target)).max() < 0.2
    # the target gone: the tracker cannot recover and says so, then starts afresh
    with pytest.raises(FeatureLostError):
        tracker.track(render(cam, facing(0.45, offset=(2.0, 0.0)), target))
    assert tracker.points is None
    uv = tracker.track(render(cam, T, target))
    assert np.abs(uv - truth(cam, T, target)).max() < 0.2
    with pytest.raises(InvalidMeasurementError):  # another frame size
        tracker.track(np.zeros((240, 320), np.uint8))


# --- video ----------------------------------------------------------------------------
def test_video_round_trip(target, tmp_path):
    cam = pinhole()
    det = CornerDetector(target, cam)
    rng = np.random.default_rng(9)
    frames = [render(cam, moving_pose(k, 8), target, noise_sigma=2.0, rng=rng)
              for k in range(8)]
    found = [det.detect(f) for f in frames]
    for name, lossless in (("desired.avi", True), ("desired.mkv", True), ("frames", True),
                           ("camera.mp4", False)):
        path = write_video(tmp_path / name, frames, fps=25.0)
        back = list(read_video(path))
        assert len(back) == len(frames) and back[0].shape == (480, 640)
        if lossless:
            assert all(np.array_equal(a, b) for a, b in zip(back, frames, strict=True))
        for img, uv in zip(back, found, strict=True):
            assert np.abs(det.detect(img) - uv).max() <= 0.2


def test_a_video_keeps_its_final_name_free_until_closed(tmp_path):
    """A killed writer leaves ``<name>.partial``, never a half file under the final name;
    H.264 at odd sizes is padded to even ones; the rate is stored exactly."""
    import av

    rng = np.random.default_rng(3)
    path = tmp_path / "camera.mp4"
    w = VideoWriter(path, fps=30.0)
    for _ in range(60):  # past the encoder's lookahead: packets on disk
        w.write(rng.integers(0, 255, (47, 63, 3), dtype=np.uint8))
    assert w.path.name == "camera.mp4.partial" and w.path.stat().st_size > 0
    assert not path.exists()
    w.close()
    assert path.is_file() and not (tmp_path / "camera.mp4.partial").exists()
    with av.open(str(path)) as c:
        st = c.streams.video[0]
        assert (st.codec_context.name, st.codec_context.pix_fmt) == ("h264", "yuv420p")
        assert (st.width, st.height, st.average_rate) == (64, 48, 30)
        assert len(list(c.decode(video=0))) == 60


def test_overlay_and_video_errors(target, tmp_path):
    cam = pinhole()
    T = facing(0.45)
    img = render(cam, T, target)
    uv = truth(cam, T, target)
    bgr = overlay(img, uv, uv + [20.0, 0.0], text="t = 0.00 s")
    assert bgr.shape == (480, 640, 3) and bgr.dtype == np.uint8
    g, d = bgr[..., 1].astype(int) - bgr[..., 2], bgr[..., 2].astype(int) - bgr[..., 1]
    assert (g > 100).sum() > 50 and (d > 100).sum() > 50  # both colours drawn
    assert overlay(img, np.full((4, 2), np.nan), None).shape == (480, 640, 3)
    with pytest.raises(InvalidMeasurementError):
        overlay(img, np.zeros(4))
    with VideoWriter(tmp_path / "camera.mp4", fps=10.0) as w:
        w.write(bgr)
        with pytest.raises(VideoIOError):
            w.write(bgr[:240])
    assert len(list(read_video(w.path, gray=False))) == 1
    with pytest.raises(VideoIOError):
        read_video(tmp_path / "missing.avi")
    with pytest.raises(VideoIOError):
        VideoWriter(tmp_path / "x.gif")
    with pytest.raises(VideoIOError):
        write_video(tmp_path / "empty.avi", [])
