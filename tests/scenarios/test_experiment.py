"""Section 3.6 in simulation: the test bed (a camera filming the screen through G_cs), the
desired trajectory from a video, and the two experiment scenarios.

Bounds (our choices, from runs at dt = 0.01 s; see armservo/scenarios/experiment.py):

- tracking, shortened to 10 s (the window is 5-10 s, still the end of the transient of
  the printed gains): true pixel errors below 8 px per axis, ``|q~_v|`` below 0.01, the
  desired video tracked within 0.3 px of the exact projections;
- regulation at its full 30 s: the final true pixel error below 0.5 px (the scenario's
  ``converge_px``), the last 5 s below 0.5 px.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from armservo.errors import FeasibilityError
from armservo.scenarios import REGISTRY, ScenarioOptions
from armservo.scenarios import experiment as X
from armservo.sim.scene import look_at
from armservo.sim.screen import FilmedScreenCamera, TestBed, apply_homography, camera_noise
from armservo.vision import CornerDetector, Target

TRACKING = dict(duration=10.0, dt=0.01)
REGULATION = dict(dt=0.01)


# --- the test bed ------------------------------------------------------------------------------
def test_printed_numbers() -> None:
    assert X.G_CS.tolist() == [[0.9141, 0.0039, -90.9065], [-0.0375, 0.9358, -50.7003],
                               [0.0, 0.0, 1.0]]
    assert X.A_3_6.tolist() == [[1545.1, 0.0, 640.0], [0.0, 1545.1, 512.0], [0.0, 0.0, 1.0]]
    assert X.GAINS_TRACKING.K_w.tolist() == [0.1, 0.1, 1.5]  # diagonal K_w accepted
    assert X.GAINS_TRACKING.K_v.tolist() == [0.5, 0.5, 0.5]
    assert X.GAINS_REGULATION.K_w.tolist() == [0.4, 0.4, 0.9]
    assert X.GAINS_REGULATION.K_v.tolist() == [0.5, 0.25, 0.25]
    assert X.GAINS_TRACKING.gamma == X.GAINS_REGULATION.gamma == 0.005
    assert X.FRAME_RATE == 20.0
    for name in ("ch3-experiment", "ch3-experiment-regulation"):
        assert REGISTRY[name].kind == "free-flying"


def test_filmed_screen_camera_is_G_A() -> None:
    bed = X.TESTBED
    cam = bed.detector_camera()
    X_c = np.array([[0.1, -0.05, 1.5], [-0.2, 0.1, 2.0]])
    p_screen = bed.virtual_camera.project(X_c)
    assert np.allclose(cam.project(X_c), apply_homography(X.G_CS, p_screen), atol=1e-9)
    assert np.allclose(bed.to_screen(bed.to_camera(p_screen)), p_screen, atol=1e-9)
    rays = cam.normalize(cam.project(X_c))
    assert np.allclose(rays, X_c / X_c[:, 2:], atol=1e-12)
    assert isinstance(cam, FilmedScreenCamera)


def test_visible_window() -> None:
    """The camera films the screen from (99, 58) to the screen's right edge; the centre
    of the screen is inside, its top-left corner is not."""
    bed = X.TESTBED
    assert bed.visible_margin(np.array([[640.0, 512.0]])) > 300
    assert bed.visible_margin(np.array([[20.0, 20.0]])) < 0
    assert bed.visible_margin(np.array([[640.0, 1000.0]])) < 0  # below the camera image


def test_filmed_frame_gives_the_screen_pixels() -> None:
    """A rendered, shown, filmed, noisy frame: the corners detected in the camera image
    and mapped back by G_cs^-1 lie within 0.3 px of the exact virtual projections."""
    bed = X.TESTBED
    target = Target.square_patch(X.HALF_SIDE)
    T = look_at([0.05, -0.04, 1.5], [0.0, -0.1, 0.0], up=(0.0, 1.0, 0.0), roll=0.3)
    frame = bed.frame(T.inverse(), target, np.random.default_rng(1))
    assert frame.shape == (768, 1280) and frame.dtype == np.uint8
    uv = CornerDetector(target, bed.detector_camera()).detect(frame)
    exact = bed.virtual_camera.project(target.points @ T.rotation - T.translation @ T.rotation)
    assert np.abs(bed.to_screen(uv) - exact).max() < 0.3
    assert frame[:, 1270:].mean() < 30  # beyond the screen's right edge: dark


def test_camera_noise_is_unit_and_uncorrelated() -> None:
    rng = np.random.default_rng(0)
    a, b = camera_noise((768, 1280), rng), camera_noise((768, 1280), rng)
    assert a.std() == pytest.approx(1.0, abs=0.01)
    assert abs(np.corrcoef(a.ravel(), b.ravel())[0, 1]) < 0.01


def test_calibration_error_is_kept_apart() -> None:
    G = X.G_CS.copy()
    G[0, 2] += 2.0
    bed = TestBed(X.A_3_6, G_cal=G)
    p = np.array([[600.0, 500.0]])
    assert np.allclose(bed.to_camera(p) - apply_homography(X.G_CS, p), [[2.0, 0.0]])


# --- the desired video ---------------------------------------------------------------------------
def test_desired_trajectory_comes_from_the_video() -> None:
    built = REGISTRY["ch3-experiment"].build(ScenarioOptions(duration=1.0, dt=0.01))
    teach = built.teaching
    exact = teach.info["exact"]
    assert teach.images.shape == exact["images"].shape == (31, 4, 2)  # 1.5 s at 20 fps
    d = np.abs(teach.images - exact["images"])
    assert 0.0 < d.max() < 0.3  # tracked in noisy frames: close, never identical
    tracked = teach.info["tracked"]  # before the smoothing
    assert np.array_equal(teach.p_star, tracked[0])  # the first image is the reference
    assert 0.0 < np.abs(teach.images - tracked).max() < 0.3  # smoothed, not moved
    assert 0.0 < np.abs(teach.p0 - exact["p0"]).max() < 0.3
    video = built.extra_summary["desired_video"]
    assert video["container"] == ".avi" and video["frames"] == 31
    assert video["smoothing_frames"] == X.SMOOTHING_FRAMES
    assert video["normal"]["choice"] == "shared" and video["normal"]["error_deg"] < 5.0


def test_regulation_normal_from_the_prior() -> None:
    """One informative view: the visible candidate closest to the prior is the true n*."""
    rig, _ = X.rig_3_6(True)
    cam = rig.view.camera

    def image(T: pin.SE3) -> np.ndarray:
        return cam.project(rig.world_points @ T.rotation - T.translation @ T.rotation)

    n, how = X.reference_normal(X.A_3_6, image(rig.reference), image(rig.start),
                                image(rig.reference)[None])
    n_true = -(rig.reference.rotation.T @ np.array([0.0, 0.0, 1.0]))
    assert how == "prior"
    assert math.degrees(math.acos(min(1.0, n @ n_true))) < 1e-3


def test_desired_features_outside_what_the_camera_films_are_infeasible() -> None:
    built = REGISTRY["ch3-experiment-regulation"].build(ScenarioOptions(duration=0.1, dt=0.01))
    teach = built.teaching
    teach.images = teach.images + np.array([0.0, 400.0])  # below the camera image
    with pytest.raises(FeasibilityError, match="what the camera films"):
        X.track_desired_video(teach)


# --- the scenarios --------------------------------------------------------------------------------
def _steady(summary: dict) -> dict:
    ss = summary["steady_state"]
    for kind in ("true", "measured"):
        assert set(ss[kind]) == {"pixel_error_px", "e", "rotation_error"}
        assert len(ss[kind]["pixel_error_px"]["max_abs"]) == 2
        assert len(ss[kind]["e"]["mean_abs"]) == 3
    assert ss["printed_e"] == [15.0, 10.0, 0.01]
    return ss


def test_tracking_runs_with_bounded_steady_state(run_once) -> None:
    s = run_once("ch3-experiment", **TRACKING).summary
    assert s["status"] in ("finished", "converged"), s["status"]
    assert s["features"] == "klt" and s["fps"] == 20.0 and s["latency_s"] == 0.05
    assert s["frames"] == 201 and s["detections"] == 1  # detected once, then tracked
    assert s["measurement_rms_px"] < 0.3
    assert s["desired_video"]["frames"] == 211 and s["desired_video"]["max_px"] < 0.3
    ss = _steady(s)
    assert ss["window_s"] == pytest.approx([5.0, 10.0])
    assert max(ss["true"]["pixel_error_px"]["max_abs"]) < 8.0
    assert max(ss["measured"]["pixel_error_px"]["max_abs"]) < 8.0
    assert ss["true"]["rotation_error"]["max"] < 0.01
    assert ss["true"]["e"]["max_abs"][2] < 0.01  # ln(z / z_d)


def test_regulation_converges(run_once) -> None:
    s = run_once("ch3-experiment-regulation", **REGULATION).summary
    assert s["status"] == "converged", s["status"]  # final true error <= 0.5 px
    assert s["final_pixel_error_px"] < 0.5
    assert s["max_pixel_error_px"] > 10.0  # it started far away
    ss = _steady(s)
    assert max(ss["true"]["pixel_error_px"]["max_abs"]) < 0.5
    assert ss["true"]["rotation_error"]["max"] < 0.002
    assert s["desired_video"]["frames"] == 1 and s["desired_video"]["normal"]["choice"] == \
        "prior"
