"""The armservo command line, and a run's replay opened in headless Chromium."""

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from armservo.sim.record import load_signals

CHROMIUM = Path("/usr/bin/chromium")
ARGS = ["--headless=new", "--no-sandbox", "--use-angle=swiftshader",
        "--enable-unsafe-swiftshader", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic"]


def _armservo(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "armservo.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


def test_console_script_is_installed():
    assert (Path(sys.executable).parent / "armservo").exists()


def test_lists():
    out = _armservo("scenarios").stdout
    for name in ("ch3-tracking", "ch3-regulation", "arm-tracking", "arm-regulation",
                 "ch3-eye-to-hand", "arm-eye-to-hand"):
        assert name in out
    robots = _armservo("robots").stdout
    assert "ur5" in robots and "panda" in robots


def test_unknown_scenario_and_robot_are_clear_errors(tmp_path):
    r = _armservo("run", "no-such-scenario", "--headless", "--out", str(tmp_path))
    assert r.returncode == 2 and "UnknownScenarioError" in r.stderr
    r = _armservo("run", "arm-tracking", "--robot", "no-such-robot", "--headless")
    assert r.returncode == 2 and "UnknownRobotError" in r.stderr


def test_run_writes_every_artifact(tmp_path):
    r = _armservo("run", "ch3-regulation", "--headless", "--duration", "2", "--out",
                  str(tmp_path), "--quiet")
    assert r.returncode == 0, r.stderr
    assert str(tmp_path.resolve()) in r.stdout and "replay.html" in r.stdout
    s = json.loads((tmp_path / "summary.json").read_text())
    for key in ("scenario", "robot", "status", "duration_s", "final_pixel_error_px",
                "max_pixel_error_px", "final_rotation_error", "final_translation_error",
                "max_joint_limit_violation_rad", "initial_pixels", "lyapunov_max_increase"):
        assert key in s
    assert s["robot"] == "free-flying" and s["duration_s"] == pytest.approx(2.0)
    assert s["final_pixel_error_px"] < 0.1 * s["max_pixel_error_px"]
    for f in ("signals/chunk_000000.npy", "replay.html", "pixels.png", "translation_error.png",
              "rotation_error.png", "linear_velocity.png", "angular_velocity.png",
              "depth_estimate.png"):
        assert (tmp_path / f).stat().st_size > 1000, f
    log = load_signals(tmp_path)
    assert log["p"].shape == (2001, 4, 2)


@pytest.fixture(scope="module")
def arm_replay(tmp_path_factory):
    out = tmp_path_factory.mktemp("arm-run")
    r = _armservo("run", "arm-tracking", "--robot", "ur5", "--headless", "--duration", "1.0",
                  "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    return out


@pytest.mark.skipif(not CHROMIUM.exists() and os.environ.get("ARMSERVO_REQUIRE_BROWSER") != "1",
                    reason="needs /usr/bin/chromium (CI installs it)")
def test_a_runs_replay_draws_the_arm_and_the_target_in_chromium(arm_replay):
    from matplotlib import image
    from playwright import sync_api

    html = arm_replay / "replay.html"
    assert html.stat().st_size > 1_000_000  # meshes embedded: self-contained
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": 800, "height": 600})
            page.goto(html.as_uri(), wait_until="load", timeout=30_000)
            page.wait_for_function("""() => typeof viewer !== 'undefined' &&
                viewer.scene_tree.children['meshcat'] &&
                viewer.scene_tree.children['meshcat'].children['robot']""", timeout=30_000)
            nodes = page.evaluate("""() => {
              const m = viewer.scene_tree.children['meshcat'];
              const count = (node) => { let n = 0; node.object.traverse(o => {
                if (o.isMesh) n += 1; }); return n; };
              const t = m.children['armservo'].children['targets'].children['target'];
              const cams = m.children['armservo'].children['cameras'];
              return {robot_meshes: count(m.children['robot']),
                      points: Object.keys(t.children).filter(k => k.startsWith('point_')).length,
                      camera: Object.keys(cams.children),
                      tracks: viewer.animator.actions.length};
            }""")
            page.evaluate("() => viewer.render()")
            png = page.screenshot()
        finally:
            browser.close()
    assert nodes["robot_meshes"] >= 6
    assert nodes["points"] == 4
    assert "camera" in nodes["camera"]
    assert nodes["tracks"] > 6  # the arm and the camera are animated
    img = image.imread(io.BytesIO(png), format="png")[30:, :, :3]
    distinct = len(np.unique((img * 255).astype(np.uint8).reshape(-1, 3), axis=0))
    assert distinct > 200
    assert float(img.std()) > 0.02


def test_an_infeasible_request_exits_3_with_its_phase_and_a_summary(tmp_path):
    r = _armservo("run", "arm-tracking", "--robot", "ur5", "--motion-scale", "20", "--headless",
                  "--no-replay", "--quiet", "--out", str(tmp_path))
    assert r.returncode == 3, r.stderr
    assert "Traceback" not in r.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"].startswith("infeasible: FeasibilityError")
    assert s["phase"] in ("target placement", "teaching", "start") and s["remedy"]
    assert "infeasible" in r.stdout


def test_json_puts_the_summary_alone_on_stdout(tmp_path):
    """``--json | jq`` works: the words go to stderr (before: three lines of text first)."""
    out = tmp_path / "r"
    r = subprocess.run([sys.executable, "-m", "armservo.cli", "run", "ch3-tracking",
                        "--headless", "--quiet", "--no-replay", "--no-plots", "--duration",
                        "0.2", "--json", "--out", str(out)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["status"] == json.loads((out / "summary.json").read_text())["status"]
    assert s["ticks"] == 201 and "results:" in r.stderr
