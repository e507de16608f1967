"""The 3-D rendered camera in closed loop (``--camera-model mujoco``): convergence on the
UR5 and the Panda, and ``arm-occluded``, which must stop where its own geometry says the
forearm hides the target."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

import armservo
from armservo.errors import ConfigError
from armservo.scenarios.arms import OCCLUDED_PATCH_OFFSET
from armservo.sim.sensor import SensorOptions, checker_samples

SENSOR = {"features": "detect", "fps": 30.0, "camera_model": "mujoco"}


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_tracking_converges_with_the_3d_camera(robot, tmp_path):
    """Measured (10 s): UR5 0.050 px final, 0.044 px measurement RMS; Panda 0.060 and
    0.044. At 8 s: 0.051 and 0.078 px."""
    s = armservo.run("arm-tracking", robot=robot, duration=8.0, out=tmp_path / robot,
                     sensor=SENSOR, replay=False, plots=False, progress=False).summary
    assert s["camera_model"] == "mujoco" and s["frames"] == 241
    assert s["status"] == "converged", s["status"]
    assert s["final_pixel_error_px"] <= 0.2
    assert s["measurement_rms_px"] <= 0.15
    assert s["occluded_frames"] == 0 and s["occluders"] == {}
    assert (tmp_path / robot / "camera.mp4").is_file()


def test_the_3d_camera_on_the_dynamic_plant_with_klt_latency_and_noise(tmp_path):
    """The rendered camera with every sensor option, on the MuJoCo plant: KLT at 30 fps,
    20 ms latency, 0.3 px noise. Measured (UR5, 8 s): 64 px to 1.14 px (0.71 px at
    7.9 s), measurement 0.43 px RMS, measurement age 0.020-0.053 s."""
    sensor = {**SENSOR, "features": "klt", "latency": 0.02, "pixel_noise": 0.3}
    run = armservo.run("arm-regulation", duration=8.0, out=tmp_path / "r", sensor=sensor,
                       plant="mujoco", replay=False, plots=False, progress=False)
    s, sig = run.summary, run.signals
    assert s["camera_model"] == "mujoco" and s["plant"] == "mujoco" and s["frames"] == 241
    assert s["status"] in ("finished", "converged"), s["status"]
    assert s["final_pixel_error_px"] <= 1.5 and 0.3 <= s["measurement_rms_px"] <= 0.6
    age = sig["measurement_age"][100:]  # latency, plus the frame held up to a period
    assert age.min() >= 0.02 - 1e-9 and age.max() <= 0.02 + 1 / 30 + s["dt_s"] + 1e-9
    assert np.abs(sig["qd_measured"] - sig["qd"]).max() > 1e-3  # a dynamic plant lags
    assert s["max_joint_acceleration_ratio"] <= 1.0 and s["max_joint_jerk_ratio"] <= 1.0


def test_arm_occluded_stops_where_its_geometry_says(tmp_path):
    """The run stops with FeatureLostError naming the forearm, at the first frame whose
    rays from the camera to a feature's X-corner samples (the detector's) hit the arm,
    computed here again from the run's logged configurations."""
    from armservo.geometry.camera import PinholeCamera
    from armservo.robot import integrate, load_robot
    from armservo.scenarios.arms import EYE_TO_HAND, add_patch_frame
    from armservo.vision import CornerDetector, Target
    from armservo.vision.scene_camera import SceneCamera

    run = armservo.run("arm-occluded", out=tmp_path / "occ", replay=False, plots=False,
                       progress=False)
    s = run.summary
    assert s["status"].startswith("stopped: FeatureLostError"), s["status"]
    assert "forearm_link" in s["status"] and s["occluders"] == {"forearm_link": 1}
    assert s["camera_model"] == "mujoco"
    t_stop = s["first_occlusion_t_s"]
    assert 3.0 < t_stop < 7.0  # mid-run: not a view blocked from the start
    sig = run.signals
    # the prediction: every frame exposure k / 30 up to the stop, from the logged q
    robot = load_robot("ur5")
    fid = add_patch_frame(robot, OCCLUDED_PATCH_OFFSET)
    T_wc = pin.XYZQUATToSE3(sig["camera_pose"][0])  # the fixed camera
    spec = robot.config.camera
    cam = PinholeCamera(spec.A, spec.resolution)
    w = EYE_TO_HAND  # the eye-to-hand patch: a square of half side f w tan(beta)
    beta = min(cam.view_half_angle(), np.radians(35.0))
    target = Target.square_patch(w.patch_fraction * w.distance * np.tan(beta))
    samples = checker_samples(CornerDetector(target, cam))
    local = np.vstack([target.points, (target.points[:, None] + samples[None]).reshape(-1, 3)])
    dt = s["dt_s"]
    t_fail = sig["t"][-1] + dt  # the tick that exposed the frame which lost the target
    first = None
    with SceneCamera(robot, cam, target, floor_height=None) as sc:
        for k in range(int(t_fail * 30) + 1):
            i = math.ceil(k / 30 / dt - 1e-9)  # exposed at the first tick at or after k/30
            q = sig["q"][i] if i < len(sig["t"]) else \
                integrate(robot, sig["q"][-1], sig["qd"][-1], dt)  # the failing tick's
            robot.forward(q)
            T_wp = robot.frame_pose(fid)
            hidden = sc.occluders(q, T_wc, local @ T_wp.rotation.T + T_wp.translation)
            if any(h is not None for h in hidden):
                first = (i * dt, {h for h in hidden if h is not None})
                break
    assert first is not None, "the geometry predicts no occlusion"
    assert first[1] == {"forearm_link"}
    assert first[0] == pytest.approx(t_fail, abs=1e-9)  # the same tick
    assert t_stop == pytest.approx(t_fail, abs=1e-9)


def test_the_3d_camera_needs_rendered_features_and_an_arm():
    with pytest.raises(ConfigError, match="--features detect or klt"):
        SensorOptions(camera_model="mujoco")
    with pytest.raises(ConfigError, match="camera_model must be one of"):
        SensorOptions("detect", camera_model="povray")
    with pytest.raises(ConfigError, match="arm scenario only"):
        armservo.run("ch3-tracking", duration=0.1, sensor=SENSOR, replay=False,
                     progress=False)
