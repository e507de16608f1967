"""The camera as a sensor in the loop (issue 11): rendered frames, detection and KLT
tracking, frame rate, latency and noise, end to end on the UR5."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pinocchio as pin
import pytest

from armservo.errors import ConfigError
from armservo.geometry.camera import PinholeCamera
from armservo.sim.sensor import Sensor, SensorOptions


def _cam() -> PinholeCamera:
    return PinholeCamera(np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]]), (640, 480))


def test_hold_and_latency() -> None:
    """At 20 fps with 66 ms latency the controller gets the frame exposed at the last
    multiple of 50 ms that is at least 66 ms old (the t = 0 frame before that)."""
    s = Sensor(_cam(), SensorOptions(fps=20.0, latency=0.066), 1e-3)
    T = pin.SE3.Identity()
    got = []
    for k in range(300):
        t = k * 1e-3
        p_true = np.array([[float(k), 0.0]])  # the tick's index as a pixel
        m, sig = s(t, T, T, p_true)
        got.append((t, m[0, 0], sig["measurement_age"]))
    for t, m, age in got:
        expect = 0.0 if t < 0.066 else 50.0 * math.floor((t - 0.066) / 0.05 + 1e-9)
        assert m == pytest.approx(expect), t
        assert age == pytest.approx(t - expect * 1e-3)
    assert s.summary()["frames"] == 6  # 0, 50, ..., 250 ms


def test_pixel_noise_rms() -> None:
    s = Sensor(_cam(), SensorOptions(pixel_noise=0.5, seed=3), 1e-3)
    T = pin.SE3.Identity()
    for k in range(2000):
        s(k * 1e-3, T, T, np.zeros((4, 2)))
    rms = s.summary()["measurement_rms_px"]
    assert rms == pytest.approx(0.5 * math.sqrt(2), rel=0.05)  # 2-D noise of 0.5 per axis


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"features": "sift"}, "features"), ({"fps": 0.0}, "fps"), ({"latency": -1e-3}, "latency"),
    ({"pixel_noise": math.nan}, "pixel_noise"), ({"image_noise": -1.0}, "image_noise")])
def test_bad_options(kwargs, match) -> None:
    with pytest.raises(ConfigError, match=match):
        SensorOptions(**kwargs)


def test_rendered_features_need_a_planar_patch() -> None:
    with pytest.raises(ConfigError, match="planar patch"):
        Sensor(_cam(), SensorOptions(features="detect"), 1e-3, None)


def test_vanishing_points_cannot_be_rendered(tmp_path) -> None:
    from armservo.runner import run_scenario

    with pytest.raises(ConfigError, match="planar patch"):
        run_scenario("arm-calibration-error", robot="ur5", out=tmp_path / "r",
                     progress=False, replay=False, sensor=SensorOptions(features="detect"))


def test_detect_noise_free_measures_to_a_tenth_of_a_pixel(run_once) -> None:
    s = run_once("arm-tracking", robot="ur5", duration=3.0,
                 sensor=SensorOptions(features="detect", fps=30.0)).summary
    assert s["features"] == "detect" and s["frames"] == 91
    assert s["measurement_rms_px"] <= 0.1
    assert s["max_joint_limit_violation_rad"] == 0.0


def test_detect_30fps_half_pixel_noise_converges(run_once) -> None:
    """The issue's first closed loop: detected corners at 30 fps, 0.5 px noise."""
    r = run_once("arm-tracking", robot="ur5",
                 sensor=SensorOptions(features="detect", fps=30.0, pixel_noise=0.5))
    s = r.summary
    assert s["final_pixel_error_px"] <= 1.5  # true pixels (p_true), not the measured
    assert s["max_joint_limit_violation_rad"] == 0.0
    assert s["frames"] == 301
    # the log keeps both: the measured (what the controller used) and the true pixels
    err = np.linalg.norm(r.log["p"] - r.log["p_true"], axis=2)
    assert 0.3 < float(np.sqrt(np.mean(err ** 2))) < 3.0


def test_klt_with_latency_stays_within_3px(run_once) -> None:
    s = run_once("arm-tracking", robot="ur5",
                 sensor=SensorOptions(features="klt", fps=30.0, latency=0.033,
                                      pixel_noise=0.5)).summary
    assert s["final_pixel_error_px"] <= 3.0
    assert s["max_joint_limit_violation_rad"] == 0.0
    assert s["detections"] >= 1 and s["latency_s"] == 0.033


def test_desired_video_round_trip(run_once) -> None:
    """With rendered features the teaching phase films its desired images (desired.avi,
    lossless) and measures them back: within 0.2 px of the exact projections. The same
    file given as --desired-video gives the same desired sequence to 0.2 px."""
    filmed = run_once("arm-tracking", robot="ur5", duration=3.0,
                      sensor=SensorOptions(features="detect", fps=30.0))
    s = filmed.summary
    assert s["files"]["desired_video"] == "desired.avi"
    assert s["files"]["camera_video"] == "camera.mp4"
    assert (filmed.out / "camera.mp4").stat().st_size > 10_000
    assert s["desired_video_residual_px"] <= 0.2
    video = str(filmed.out / "desired.avi")
    shown = run_once("arm-tracking", robot="ur5", duration=3.0, desired_video=video)
    assert shown.summary["desired_video"] == video
    # frames at exactly k / 30 s, stored as 30/1 fps: the same desired sequence (before,
    # 33 ms frames stored as 30.303 fps differed by up to 0.2 px)
    gap = np.linalg.norm(shown.log["p_d"] - filmed.log["p_d"], axis=2)
    assert gap.max() <= 1e-6


def _decoded(path):
    import av

    with av.open(str(path)) as c:
        st = c.streams.video[0]
        info = (st.codec_context.name, st.codec_context.pix_fmt, st.average_rate)
        return info, [f.to_ndarray(format="bgr24") for f in c.decode(video=0)]


def test_desired_video_is_stored_at_the_camera_rate(run_once) -> None:
    import cv2

    r = run_once("arm-tracking", robot="ur5", duration=3.0,
                 sensor=SensorOptions(features="detect", fps=30.0))
    (codec, _, rate), frames = _decoded(r.out / "desired.avi")
    assert codec == "ffv1" and rate == Fraction(30, 1)
    cap = cv2.VideoCapture(str(r.out / "desired.avi"))
    assert cap.get(cv2.CAP_PROP_FPS) == 30.0
    cap.release()
    assert len(frames) > 90 and frames[0].shape == (480, 640, 3)


def test_camera_video_is_h264_with_the_desired_marks_from_frame_0(run_once) -> None:
    """Browsers play H.264 (yuv420p); frame 0 shows the desired (red) marks too."""
    r = run_once("arm-tracking", robot="ur5", duration=3.0,
                 sensor=SensorOptions(features="detect", fps=30.0))
    (codec, pix, rate), frames = _decoded(r.out / "camera.mp4")
    assert (codec, pix, rate) == ("h264", "yuv420p", Fraction(30, 1))
    assert len(frames) == r.summary["frames"] == 91
    assert frames[0].shape == (480, 640, 3)
    red = frames[0][..., 2].astype(int) - frames[0][..., 1]
    for u, v in np.rint(r.log["p_d"][0]).astype(int):  # a red cross at each desired point
        assert red[v - 2:v + 3, u - 2:u + 3].max() > 80, (u, v)
    assert not list(r.out.glob("*.partial"))


def test_a_detect_run_writes_nothing_outside_its_folder(tmp_path, monkeypatch) -> None:
    """No armservo-desired-* folder in the temporary folder (the desired video is filmed
    in memory and saved in the run folder)."""
    import tempfile

    from armservo.runner import run_scenario

    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    out = tmp_path / "r"
    s = run_scenario("arm-tracking", robot="ur5", duration=0.1, out=out, progress=False,
                     replay=False, plots=False, sensor=SensorOptions(features="detect",
                                                                     fps=30.0))
    assert s["files"]["desired_video"] == "desired.avi"
    assert list(tmp.iterdir()) == []
    assert {p.name for p in out.iterdir()} >= {"desired.avi", "camera.mp4", "summary.json"}
    assert not list(out.glob("*.partial"))


def _patch():
    pts = np.array([[0.05, 0.05, 0.0], [-0.05, 0.05, 0.0], [-0.05, -0.05, 0.0],
                    [0.05, -0.05, 0.0]])
    return pts, lambda t, T_body: T_body


@pytest.mark.parametrize("size", [(200_000, 200_000), (4097, 480), (640, 5000)])
def test_rendered_features_refuse_a_huge_image_before_allocating(size) -> None:
    """200000 x 200000 px tried to allocate 149 GiB; the limit is 4096 x 4096 px (the
    renderer supersamples 4x)."""
    from armservo.errors import WorkLimitError
    from armservo.vision.render import render
    from armservo.vision.target import Target

    A = np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]])
    cam = PinholeCamera(A, size)
    with pytest.raises(WorkLimitError, match="4096x4096"):
        Sensor(cam, SensorOptions(features="detect"), 1e-3, _patch())
    with pytest.raises(WorkLimitError, match="4096x4096"):
        render(cam, _facing(0.5), Target(_patch()[0]))
    assert Sensor(PinholeCamera(A, (4096, 480)), SensorOptions(features="detect"), 1e-3,
                  _patch()).target is not None


def _facing(z: float) -> np.ndarray:
    T = np.eye(4)
    T[2, 3] = z
    return T


def test_missing_desired_video_is_a_typed_error(tmp_path) -> None:
    from armservo.runner import run_scenario
    from armservo.vision.errors import VideoIOError

    with pytest.raises(VideoIOError):
        run_scenario("arm-tracking", robot="ur5", out=tmp_path / "r", progress=False,
                     replay=False, desired_video=str(tmp_path / "none.avi"))


def test_live_view_shows_the_camera_image() -> None:
    """A live Meshcat server gets the current rendered frame on a plane in the camera's
    frustum (a child of the camera node), as a PNG texture."""
    from armservo.scenarios import REGISTRY, ScenarioOptions
    from armservo.sim.loop import run_closed_loop
    from armservo.viewer.session import ViewerSession

    b = REGISTRY["arm-tracking"].build(ScenarioOptions(
        robot="ur5", duration=0.3, sensor=SensorOptions(features="detect", fps=30.0)))
    v = ViewerSession(b, live=True)
    try:
        r = run_closed_loop(b.plant, b.camera, b.controller, 0.3, 1e-3, on_tick=v.on_tick,
                            progress=False, sensor=b.sensor)
        assert r.status == "finished"
        html = v.scene.vis.static_html()
        assert html.count("data:image/png") == 1  # the current frame, replaced in place
        assert v._next_image > 0.25  # refreshed at IMAGE_RATE_HZ during the run
    finally:
        v.close()


def test_a_run_stopped_at_tick_0_still_writes_its_summary(tmp_path) -> None:
    """30 px of noise makes Chapter 6's vanishing-point and feature homographies
    inconsistent on the first tick. The run stops with the reason, and the folder says so
    (no plots to draw, no traceback)."""
    import json

    from armservo.runner import run_scenario

    out = tmp_path / "r"
    s = run_scenario("arm-calibration-error", robot="ur5", out=out, progress=False,
                     sensor=SensorOptions(pixel_noise=30.0))
    assert s["status"].startswith("stopped: DecompositionError"), s["status"]
    assert s["ticks"] == 0 and s["plots"] == []
    assert json.loads((out / "summary.json").read_text())["status"] == s["status"]
