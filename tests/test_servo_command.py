"""``armservo servo``: a dry run from a video file, camera sources, and its faults.

The videos are rendered by the project (the UR5 config's camera, the default printed
target): a desired sequence, and a camera clip that starts off it and converges onto it.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from armservo.cli import main
from armservo.errors import ConfigError, OutputError
from armservo.geometry.camera import PinholeCamera
from armservo.robot import load_robot_config
from armservo.servo_run import TARGET_HALF_SIDE, run_servo
from armservo.vision import Target, render, write_video
from armservo.vision.errors import VideoIOError
from armservo.vision.sources import CaptureSource, FileSource, open_source

ROOT = Path(__file__).resolve().parents[1]
FPS = 30.0


def facing(d: float, x: float, y: float, tilt: float) -> pin.SE3:
    R = pin.exp3(np.array([0.0, 1.0, 0.0]) * tilt) @ pin.utils.rotate("x", math.pi)
    return pin.SE3(R, np.array([x, y, d]))


def desired_pose(t: float) -> pin.SE3:
    s = min(t, 2.0) / 2.0
    return facing(0.45 - 0.05 * s, 0.01 * s, -0.01 * s, 0.1 * s)


def clip_pose(t: float) -> pin.SE3:
    k = math.exp(-2.0 * t)  # the view converging onto the desired one
    return desired_pose(t) * pin.exp6(k * np.array([0.02, -0.015, 0.01, 0.05, -0.04, 0.08]))


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    spec = load_robot_config("ur5").camera
    cam = PinholeCamera(spec.A, spec.resolution)
    target = Target.square_patch(TARGET_HALF_SIDE)
    root = tmp_path_factory.mktemp("servo_videos")
    t_des = np.arange(int(2.0 * FPS) + 1) / FPS
    t_clip = np.arange(int(3.0 * FPS)) / FPS
    desired = write_video(root / "desired.avi", (render(cam, desired_pose(t), target)
                                                 for t in t_des), FPS)
    clip = write_video(root / "clip.avi", (render(cam, clip_pose(t), target)
                                           for t in t_clip), FPS)
    exact = np.array([cam.project(target.points @ clip_pose(t).rotation.T
                                  + clip_pose(t).translation) for t in t_clip])
    want = np.array([cam.project(target.points @ desired_pose(t).rotation.T
                                 + desired_pose(t).translation) for t in t_clip])
    return {"desired": desired, "clip": clip, "n_clip": len(t_clip),
            "error": np.linalg.norm(exact - want, axis=2).max(axis=1)}


def test_dry_run_from_a_video_file(videos, tmp_path):
    out = tmp_path / "dry"
    s = run_servo(camera=f"file:{videos['clip']}", desired_video=videos["desired"], out=out,
                  verbose=False)
    assert s["status"] == "finished", s["status"]
    assert s["driver"] == "none" and s["robot"] == "ur5"
    # every frame of the clip, at its own rate on the robot's clock
    assert s["frames_read"] == s["frames_delivered"] == videos["n_clip"]
    assert s["frames_dropped"] == 0 and s["frames_late"] == 0
    assert s["camera_fps"] == pytest.approx(FPS)
    assert s["duration_s"] >= (videos["n_clip"] - 1) / FPS
    # the pixel errors the servo measured are the clip's true ones (to detection accuracy)
    a = np.load(out / "signals" / "commands.npz")
    first = a["pixel_error_px"][0]
    assert first == pytest.approx(videos["error"][0], abs=0.3)
    assert first > 10.0
    assert s["final_pixel_error_px"] == pytest.approx(videos["error"][-1], abs=0.3)
    # the commands it would have sent: within every limit, and then a stop to rest
    assert s["commands_within_limits"] is True
    assert s["max_joint_acceleration_ratio"] <= 1.0 and s["max_joint_jerk_ratio"] <= 1.0
    assert s["max_joint_velocity_ratio"] > 0.001  # it did command motion
    assert np.abs(a["qd"][-1]).max() == 0.0 and a["status"][-1] == 2
    assert s["stops"] and "file ended" in s["stops"][-1]["reason"]
    assert a["status"][0] == 0 and (a["status"] == 0).sum() == s["servoing_ticks"]
    for f in ("summary.json", "camera.mp4", "pixel_error.png", "joint_velocity.png"):
        assert (out / f).is_file(), f
    assert json.loads((out / "summary.json").read_text())["status"] == "finished"


def test_the_command_line_dry_run_and_its_exit_status(videos, tmp_path, capsys):
    out = tmp_path / "cli"
    code = main(["servo", "--camera", f"file:{videos['clip']}", "--desired-video",
                 str(videos["desired"]), "--out", str(out), "--json", "--no-video",
                 "--no-plots", "--duration", "1.0"])
    s = json.loads(capsys.readouterr().out)
    assert code == 0 and s["status"] == "finished"
    assert "duration reached" in s["stops"][-1]["reason"]
    assert 1.0 <= s["duration_s"] < 1.2
    assert s["frames_delivered"] == 31  # frames 0 .. 30 by t = 1 s
    assert not (out / "camera.mp4").exists()
    # an existing run is refused without --overwrite, and left as it was
    before = (out / "summary.json").read_bytes()
    code = main(["servo", "--camera", f"file:{videos['clip']}", "--desired-video",
                 str(videos["desired"]), "--out", str(out)])
    assert code == 2 and "not empty" in capsys.readouterr().err
    assert (out / "summary.json").read_bytes() == before


def test_the_resolver_is_armservo_runs(videos, tmp_path, capsys):
    """--resolver and --secondary as armservo run's; the summary says which ran."""
    code = main(["servo", "--camera", f"file:{videos['clip']}", "--desired-video",
                 str(videos["desired"]), "--out", str(tmp_path / "mink"), "--json",
                 "--no-video", "--no-plots", "--duration", "0.5", "--resolver", "mink",
                 "--secondary", "none"])
    s = json.loads(capsys.readouterr().out)
    assert code == 0 and s["status"] == "finished"
    assert s["resolver"] == "mink" and s["secondary_objective"] == "none"
    assert s["commands_within_limits"] is True
    with pytest.raises(SystemExit) as exit_info:  # argparse: not a choice
        main(["servo", "--camera", "file:x.mp4", "--desired-video", "d.mp4",
              "--secondary", "elbow-up"])
    assert exit_info.value.code == 2 and "--secondary" in capsys.readouterr().err


@pytest.mark.parametrize("args, error, words", [
    (["--camera", "webcam"], ConfigError, "expected one of"),
    (["--camera", "file:/nonexistent/clip.avi"], VideoIOError, "no such file"),
    (["--driver", "franky"], ConfigError, "--host"),
    (["--host", "10.0.0.2"], ConfigError, "drives no robot"),
    (["--dt", "0"], ConfigError, "--dt"),
    (["--target-half-side", "-1"], ConfigError, "target-half-side"),
    (["--duration", "nan"], ConfigError, "--duration"),
    (["--law", "hu3"], ConfigError, "--law"),
    (["--law", "uncalibrated"], ConfigError, "finds no vanishing points"),
    (["--resolver", "ikfast"], ConfigError, "unknown resolver backend 'ikfast'"),
    (["--secondary", "elbow-up"], ConfigError, "unknown secondary objective 'elbow-up'"),
])
def test_bad_input_is_refused_before_anything_is_written(videos, tmp_path, args, error,
                                                         words):
    kw = {"camera": f"file:{videos['clip']}", "desired_video": videos["desired"],
          "out": tmp_path / "never", "verbose": False}
    names = {"--camera": "camera", "--driver": "driver", "--host": "host", "--dt": "dt",
             "--target-half-side": "target_half_side", "--duration": "duration",
             "--law": "law", "--resolver": "resolver", "--secondary": "secondary"}
    for flag, value in zip(args[::2], args[1::2], strict=True):
        kw[names[flag]] = float(value) if flag in ("--dt", "--target-half-side",
                                                   "--duration") else value
    with pytest.raises(error, match=words):
        run_servo(**kw)
    assert not (tmp_path / "never").exists()


@pytest.mark.parametrize("law", ["ibvs", "pbvs"])
def test_a_baseline_law_dry_run(videos, tmp_path, law):
    """The baselines measure the same clip: the same first error, commands in limits."""
    s = run_servo(camera=f"file:{videos['clip']}", desired_video=videos["desired"],
                  out=tmp_path / law, law=law, duration=1.0, video=False, plots=False,
                  verbose=False)
    assert s["status"] == "finished" and s["law"] == law
    a = np.load(tmp_path / law / "signals" / "commands.npz")
    assert a["pixel_error_px"][0] == pytest.approx(videos["error"][0], abs=0.3)
    assert s["commands_within_limits"] is True and s["max_joint_velocity_ratio"] > 0.001


def test_a_desired_video_without_the_target_is_refused(videos, tmp_path):
    blank = write_video(tmp_path / "blank.avi", [np.full((480, 640), 128, np.uint8)] * 3, FPS)
    with pytest.raises(Exception, match="frame 0") as info:
        run_servo(camera=f"file:{videos['clip']}", desired_video=blank,
                  out=tmp_path / "never", verbose=False)
    assert type(info.value).__name__ == "FeatureLostError"
    assert not (tmp_path / "never").exists()
    with pytest.raises(OutputError, match="is a file"):
        run_servo(camera=f"file:{videos['clip']}", desired_video=videos["desired"],
                  out=blank / "x", verbose=False)


def test_a_clip_that_loses_the_target_stops_the_arm(videos, tmp_path):
    spec = load_robot_config("ur5").camera
    cam = PinholeCamera(spec.A, spec.resolution)
    target = Target.square_patch(TARGET_HALF_SIDE)
    frames = [render(cam, clip_pose(k / FPS), target) for k in range(20)]
    frames += [np.full((480, 640), 128, np.uint8)] * 5  # the target gone
    clip = write_video(tmp_path / "lost.avi", frames, FPS)
    s = run_servo(camera=f"file:{clip}", desired_video=videos["desired"],
                  out=tmp_path / "lost", verbose=False, video=False, plots=False)
    assert s["status"].startswith("stopped: FeatureLostError"), s["status"]
    assert s["frames_delivered"] == 21  # the first frame without it ends the servoing
    a = np.load(tmp_path / "lost" / "signals" / "commands.npz")
    t_lost = 20 / FPS
    assert a["t"][a["status"] == 0].max() < t_lost
    assert np.abs(a["qd"][-1]).max() == 0.0 and s["commands_within_limits"]


def test_file_source_plays_at_its_own_rate_and_counts_drops(videos):
    src = open_source(f"file:{videos['clip']}")
    assert isinstance(src, FileSource) and src.fps == pytest.approx(FPS) and not src.live
    assert src.poll(5.0).index == 0  # the clock starts at the first poll
    assert src.poll(5.0) is None  # nothing new yet
    f = src.poll(5.0 + 1.0 / FPS)
    assert f.index == 1 and f.t == pytest.approx(1.0 / FPS)
    f = src.poll(5.0 + 4.5 / FPS)  # a slow loop: frames 2 and 3 overtaken
    assert f.index == 4
    st = src.stats()
    assert st["frames_dropped"] == 2 and st["frames_delivered"] == 3
    assert st["frames_late"] == 0 and st["max_frame_age_s"] == pytest.approx(0.5 / FPS)
    src.close()


def test_capture_source_on_a_stream_that_ends(videos):
    """The threaded device reader (opencv:), fed a file: every frame is read and
    stamped; the newest is delivered, the overtaken ones counted as dropped, and the
    end is seen."""
    src = open_source(f"opencv:{videos['clip']}")
    assert isinstance(src, CaptureSource) and src.live
    seen = []
    t_end = time.monotonic() + 20.0
    while not src.ended and time.monotonic() < t_end:
        f = src.poll(0.0)
        if f is not None:
            seen.append(f.index)
        time.sleep(0.002)
    f = src.poll(0.0)
    if f is not None:
        seen.append(f.index)
    st = src.stats()
    src.close()
    assert src.ended and st["frames_read"] == videos["n_clip"]
    assert seen == sorted(set(seen)) and seen[-1] == videos["n_clip"] - 1
    assert st["frames_delivered"] == len(seen)
    assert st["frames_delivered"] + st["frames_dropped"] == st["frames_read"]
    with pytest.raises(VideoIOError, match="cannot open"):
        open_source("opencv:/nonexistent/video9")


def test_sigint_mid_run_stops_the_arm_and_writes_the_folder(videos, tmp_path):
    spec = load_robot_config("ur5").camera
    cam = PinholeCamera(spec.A, spec.resolution)
    target = Target.square_patch(TARGET_HALF_SIDE)
    slow = 4.0  # a long clip: 40 s at 7.5 fps
    clip = write_video(tmp_path / "long.avi", (render(cam, clip_pose(k / (FPS / slow)), target)
                                               for k in range(300)), FPS / slow)
    out = tmp_path / "sig"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "armservo.cli", "servo", "--camera",
                             f"file:{clip}", "--desired-video", str(videos["desired"]),
                             "--out", str(out), "--no-video", "--no-plots"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    summary = out / "summary.json"
    t_end = time.monotonic() + 240.0
    while time.monotonic() < t_end and proc.poll() is None:
        if summary.is_file() and "running" in summary.read_text():
            break
        time.sleep(0.01)
    time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    s = json.loads(summary.read_text())
    assert proc.returncode == 130, err.decode()
    assert s["status"] == "interrupted" and s["signal"] == "SIGINT"
    assert "interrupted" in s["stops"][-1]["reason"]
    a = np.load(out / "signals" / "commands.npz")
    assert a["status"][-1] == 2 and np.abs(a["qd"][-1]).max() == 0.0
    assert s["commands_within_limits"] and s["duration_s"] < 39.0


def test_a_still_desired_video_needs_the_plane_normal(videos, tmp_path):
    """One desired view (a still video): the normal n* (--normal) fixes the plane; the
    clip converges onto that view."""
    spec = load_robot_config("ur5").camera
    cam = PinholeCamera(spec.A, spec.resolution)
    target = Target.square_patch(TARGET_HALF_SIDE)
    T_d = desired_pose(2.0)
    still = write_video(tmp_path / "still.avi", [render(cam, T_d, target)] * 5, FPS)
    n_star = -T_d.rotation[:, 2]  # the patch's normal, toward the camera: (sin 0.1, 0, cos 0.1)
    s = run_servo(camera=f"file:{videos['clip']}", desired_video=still, normal=n_star,
                  out=tmp_path / "still_run", verbose=False, video=False, plots=False)
    assert s["status"] == "finished", s["status"]
    assert s["final_pixel_error_px"] == pytest.approx(videos["error"][-1], abs=0.3)
    bare = run_servo(camera=f"file:{videos['clip']}", desired_video=still,
                     out=tmp_path / "still_bare", verbose=False, video=False, plots=False)
    assert bare["status"].startswith("stopped: ") and "normal" in bare["status"]
