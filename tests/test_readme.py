"""The README's worked robot example runs as written."""

import re
from pathlib import Path

import numpy as np

from armservo.robot import example_robot_data_share, load_robot
from armservo.runner import run_scenario

README = Path(__file__).resolve().parents[1] / "README.md"


def test_the_worked_urdf_example_loads_and_converges(tmp_path):
    text = README.read_text()
    section = text[text.index("Worked example: a UR3"):]
    toml = re.search(r"```toml\n(.*?)```", section, re.S).group(1)
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    path = tmp_path / "my_ur3.toml"
    path.write_text(toml.replace("<share>", str(example_robot_data_share())))
    robot = load_robot(path)
    robot.forward(robot.q_home)
    assert robot.camera_pose().rotation[2, 2] < -0.999  # looking straight down
    sigma = np.linalg.svd(robot.body_jacobian(robot.camera_frame_id), compute_uv=False)
    assert sigma.min() > 0.1
    exec(code.replace('"my_ur3.toml"', repr(str(path))), {})  # the check snippet runs
    s = run_scenario("arm-tracking", robot=str(path), out=tmp_path / "run",
                     replay=False, progress=False)
    assert s["status"] == "converged" and s["final_pixel_error_px"] < 0.01


def test_the_real_robot_loop_runs_and_converges():
    """The "On a real robot" loop, as written: it converges on the MuJoCo plant within
    the limits and ends at rest."""
    text = README.read_text()
    section = text[text.index("## On a real robot"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    assert len(code.strip().splitlines()) <= 20
    ns: dict = {}
    exec(code, ns)
    cmd, last, driver, camera = ns["cmd"], ns["last"], ns["driver"], ns["camera"]
    assert cmd.status == "servoing" and cmd.pixel_error_px < 0.1
    t, q, qd = driver.read_state()
    assert t >= 8.0 - 1e-9  # robot time
    want = camera.pixels(driver.robot.q_home)
    assert np.linalg.norm(camera.pixels(q) - want, axis=1).max() < 0.1  # true error
    assert last.stopped and np.abs(qd).max() < 1e-2  # at rest


def test_the_board_snippet_makes_frames_that_calibrate(tmp_path, monkeypatch):
    """The "Cameras" section's board frames, as written, calibrate back to their A."""
    from armservo.vision.calibration import Board, calibrate
    from armservo.vision.video import read_video

    text = README.read_text()
    section = text[text.index("No board to hand?"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    exec(code, {})
    res = calibrate(read_video(tmp_path / "board.avi"), Board.parse("chessboard:9x6:0.025"))
    assert res.views_used >= 10
    assert abs(res.A[0, 0] / 800.0 - 1) < 0.005 and abs(res.A[1, 1] / 800.0 - 1) < 0.005
    assert np.abs(res.A[:2, 2] - [320.0, 240.0]).max() < 1.0
    assert res.rms_px < 0.2
