"""The lens: OpenCV's distortion model, its inverse, the distorted render and its features.

The model is checked against ``cv2.projectPoints`` and a plain transcription; the rendered
frame's X-corners against ``lens.distort(camera.project(points))``; the measured features,
undistorted, against the pinhole projection.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pinocchio as pin
import pytest

from armservo.errors import CameraParameterError, ConfigError
from armservo.geometry.camera import PinholeCamera
from armservo.geometry.camera.lens import Lens
from armservo.robot.specs import CameraSpec
from armservo.vision import CornerDetector, Target, render

A = np.array([[800.0, 0.0, 320.0], [0.0, 780.0, 238.0], [0.0, 0.0, 1.0]])
A_SKEW = np.array([[800.0, 3.0, 320.0], [0.0, 780.0, 238.0], [0.0, 0.0, 1.0]])
RES = (640, 480)
BARREL = Lens((-0.25, 0.0, 0.0, 0.0, 0.0))
FULL = Lens((-0.21, 0.05, 0.0012, -0.0008, 0.01, 0.02, 0.0, 0.001))


def transcription(lens: Lens, m: np.ndarray) -> np.ndarray:
    """OpenCV's model written out point by point."""
    k1, k2, p1, p2, k3, k4, k5, k6 = lens.dist
    out = []
    for x, y in m:
        r2 = x * x + y * y
        c = (1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3) / (1 + k4 * r2 + k5 * r2 ** 2
                                                          + k6 * r2 ** 3)
        out.append((x * c + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                    y * c + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y))
    return np.array(out)


@pytest.mark.parametrize("lens", [BARREL, FULL])
def test_distortion_is_opencvs(lens):
    rng = np.random.default_rng(3)
    uv = rng.uniform([0, 0], RES, size=(50, 2))
    m = np.c_[np.linalg.solve(A, np.c_[uv, np.ones(50)].T).T[:, :2], np.ones(50)]
    ref, _ = cv2.projectPoints(m, np.zeros(3), np.zeros(3), A, lens.dist)
    assert np.abs(lens.distort(uv, A) - ref.reshape(-1, 2)).max() < 1e-9
    assert np.abs(lens.distort_normalized(m[:, :2]) - transcription(lens, m[:, :2])).max() \
        < 1e-15


@pytest.mark.parametrize("K", [A, A_SKEW])
@pytest.mark.parametrize("lens", [BARREL, FULL])
def test_undistort_inverts_distort_over_the_image(lens, K):
    u, v = np.meshgrid(np.linspace(0, RES[0], 17), np.linspace(0, RES[1], 13))
    uv = np.c_[u.ravel(), v.ravel()]
    assert np.abs(lens.distort(lens.undistort(uv, K), K) - uv).max() < 1e-8
    ideal = lens.undistort(uv, K)
    # barrel distortion: the corners of the frame see beyond the pinhole's
    if lens is BARREL:
        assert ideal[:, 0].min() < -15 and ideal[:, 0].max() > RES[0] + 15


def test_image_map_and_ideal_view():
    mu, mv = BARREL.image_map(A, RES)
    assert mu.shape == (RES[1], RES[0]) and mu.dtype == np.float32
    assert not mu.flags.writeable
    ref = BARREL.undistort(np.array([[0.0, 0.0], [639.0, 479.0], [320.0, 238.0]]), A)
    got = np.array([[mu[0, 0], mv[0, 0]], [mu[479, 639], mv[479, 639]],
                    [mu[238, 320], mv[238, 320]]])
    assert np.abs(got - ref).max() < 1e-3
    Ai, (w, h), mu2, mv2 = BARREL.ideal_view(A, RES)
    assert mu2.min() >= 0 and mv2.min() >= 0 and mu2.max() < w - 1 and mv2.max() < h - 1
    assert np.allclose(mu2 - mu, Ai[0, 2] - A[0, 2]) and Ai[0, 0] == A[0, 0]


@pytest.mark.parametrize("bad", [(), (0.1, 0.2, 0.3), (0.1,) * 6, (math.nan, 0, 0, 0),
                                 "k1", (True, 0, 0, 0), None])
def test_bad_coefficients_are_refused(bad):
    with pytest.raises(CameraParameterError, match="distortion"):
        Lens(bad)


def test_a_lens_that_folds_over_is_refused():
    with pytest.raises(CameraParameterError, match="not invertible over the 640x480"):
        PinholeCamera(A, RES, lens=Lens((-1.5, 0.0, 0.0, 0.0)))
    with pytest.raises(CameraParameterError, match="not invertible"):
        CameraSpec("pinhole", A, RES, distortion=(-1.5, 0.0, 0.0, 0.0))
    with pytest.raises(CameraParameterError, match="pinhole's lens"):
        CameraSpec("catadioptric", A, RES, xi=0.8, distortion=(-0.1, 0.0, 0.0, 0.0))
    assert PinholeCamera(A, RES, lens=Lens((0.0, 0.0, 0.0, 0.0))).lens is None


def facing(distance: float, tilt: float, azimuth: float) -> pin.SE3:
    axis = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])
    R = pin.exp3(axis * tilt) @ pin.utils.rotate("x", math.pi)
    return pin.SE3(R, np.array([0.02, -0.01, distance]))


@pytest.mark.parametrize("pose", [(0.30, 0.0, 0.0), (0.36, 0.35, 0.7), (0.34, 0.5, 2.0)])
def test_distorted_frame_shows_the_corners_where_the_lens_puts_them(pose):
    """The X-corners of the rendered distorted frame lie at ``lens.distort`` of the
    pinhole projection; undistorted, at the projection: within 0.02 px RMS of what the
    same detector achieves on the pinhole's frame (noise free, <= 0.05 px there)."""
    target = Target.square_patch(0.08)
    T = facing(*pose)
    X = target.points @ T.rotation.T + T.translation
    pinhole = PinholeCamera(A, RES)
    p = pinhole.project(X)
    rms_pinhole = rms(CornerDetector(target, pinhole).detect(render(pinhole, T, target)), p)
    cam = PinholeCamera(A, RES, lens=BARREL)
    frame = render(cam, T, target)
    assert frame.shape == (RES[1], RES[0]) and frame.dtype == np.uint8
    uv = CornerDetector(target, cam).detect(frame)
    shown = BARREL.distort(p, A)
    assert np.abs(shown - p).max() > 9.0  # the lens moves them visibly
    assert rms_pinhole < 0.05
    assert rms(uv, shown) < rms_pinhole + 0.02
    assert rms(BARREL.undistort(uv, A), p) < rms_pinhole + 0.02


def rms(uv: np.ndarray, ref: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((uv - ref) ** 2, axis=1))))


def test_a_lens_refuses_an_image_background():
    cam = PinholeCamera(A, RES, lens=BARREL)
    with pytest.raises(ConfigError, match="lens"):
        render(cam, facing(0.3, 0.0, 0.0), Target.square_patch(0.08),
               background=np.zeros((RES[1], RES[0])))


def lens_config(tmp_path, distortion: str) -> str:
    """The shipped UR5 config with a lens in its [camera] table."""
    from armservo.robot import shipped_robot_configs

    text = shipped_robot_configs()["ur5"].read_text()
    marker = "resolution = [640, 480]"
    assert text.count(marker) == 1
    path = tmp_path / "ur5_lens.toml"
    path.write_text(text.replace(marker, f"{marker}\ndistortion = {distortion}"))
    return str(path)


def test_closed_loop_with_a_distorted_lens(tmp_path):
    """``arm-regulation`` with rendered, detected features at 30 fps through a lens of
    k1 = -0.25: undistorted, within 2x the pinhole run's final error; handed to the law
    distorted, far from it (measured: pinhole 0.41 px, undistorted 0.69 px, distorted
    2.64 px after the 10 s)."""
    import armservo

    config = lens_config(tmp_path, "[-0.25, 0.0, 0.0, 0.0, 0.0]")
    sensor = {"features": "detect", "fps": 30.0}
    runs = {}
    for name, robot, undistort in (("pinhole", "ur5", True), ("undistorted", config, True),
                                   ("distorted", config, False)):
        runs[name] = armservo.run("arm-regulation", robot=robot, out=tmp_path / name,
                                  sensor={**sensor, "undistort": undistort}, replay=False,
                                  plots=False, progress=False).summary
    pin_px = runs["pinhole"]["final_pixel_error_px"]
    assert runs["pinhole"]["lens"] is None
    assert runs["undistorted"]["lens"] == [-0.25, 0.0, 0.0, 0.0, 0.0]
    assert runs["undistorted"]["undistort"] is True and runs["distorted"]["undistort"] is False
    assert pin_px < 0.6
    assert runs["undistorted"]["final_pixel_error_px"] <= 2.0 * pin_px
    assert runs["undistorted"]["measurement_rms_px"] < 0.1
    assert runs["distorted"]["final_pixel_error_px"] > 4.0 * pin_px
    assert runs["distorted"]["measurement_rms_px"] > 1.0


def test_config_distortion_is_parsed_and_checked(tmp_path):
    from armservo.robot import load_robot_config

    cfg = load_robot_config(lens_config(tmp_path, "[-0.25, 0.08, 0.001, -0.0005]"))
    assert cfg.camera.lens == Lens((-0.25, 0.08, 0.001, -0.0005))
    for bad, words in (('"barrel"', "expected a list"), ("[-0.25, 0.0]", "4, 5 or 8"),
                       ("[-1.5, 0.0, 0.0, 0.0]", "not invertible")):
        with pytest.raises(ConfigError, match=words):  # CameraParameterError is one
            load_robot_config(lens_config(tmp_path, bad))
