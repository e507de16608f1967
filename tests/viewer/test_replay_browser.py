"""Open an exported UR5 replay in headless Chromium and check that it renders and plays."""

from __future__ import annotations

import contextlib
import io
import os
from pathlib import Path

import example_robot_data
import numpy as np
import pinocchio as pin
import pytest

from armservo.viewer import ServoScene, read_replay_commands
from armservo.vision import write_video

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless=new",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]
Q_UR5 = np.array([0.0, -1.2, 1.6, -1.97, -1.57, 0.0])
A = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
WIDTH, HEIGHT = 800, 600
BACKGROUND = 0.93  # grey level of the scene's plain background

# CI sets ARMSERVO_REQUIRE_BROWSER=1 and installs Chromium: there, a missing browser fails.
pytestmark = [
    pytest.mark.skipif(
        not CHROMIUM.exists() and os.environ.get("ARMSERVO_REQUIRE_BROWSER") != "1",
        reason="needs the system Chromium at /usr/bin/chromium (CI installs it)",
    ),
    pytest.mark.timeout(300),  # a hung browser fails its test, not the whole run
]

# Names of the visual mesh groups, and the world-space centre of each mesh's bounding box
# projected to pixels (the page's own three.js does the projection).
JS_ROBOT = """() => {
  const visuals = viewer.scene_tree.find(["meshcat", "robot", "visuals"]);
  const THREE = MeshCat.THREE;
  const cam = viewer.camera;
  cam.updateMatrixWorld(true);
  const out = {};
  for (const name in visuals.children) {
    const obj = visuals.children[name].object;
    let meshes = 0;
    obj.traverse(o => { if (o.isMesh) meshes += 1; });
    obj.updateMatrixWorld(true);
    const box = new THREE.Box3().setFromObject(obj);
    const c = box.isEmpty() ? null : box.getCenter(new THREE.Vector3());
    let px = null;
    if (c) {
      const p = c.clone().project(cam);
      px = [(p.x + 1) / 2 * window.innerWidth, (1 - p.y) / 2 * window.innerHeight];
    }
    const w = new THREE.Vector3().setFromMatrixPosition(obj.matrixWorld);
    out[name] = {meshes: meshes, pixel: px, origin: [w.x, w.y, w.z]};
  }
  return out;
}"""

JS_READY = """() => {
  if (typeof viewer === "undefined" || !viewer.scene_tree) return false;
  const v = viewer.scene_tree.children["meshcat"];
  if (!v || !v.children["robot"]) return false;
  const visuals = v.children["robot"].children["visuals"];
  if (!visuals) return false;
  let meshes = 0;
  visuals.object.traverse(o => { if (o.isMesh) meshes += 1; });
  return meshes >= 6 && viewer.animator.actions.length > 0;
}"""

JS_NEXT_FRAMES = "() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))"


@contextlib.contextmanager
def _opened(out: Path, errors: list[str]):
    """A Chromium page showing the replay ``out`` (its robot and animation loaded); the
    page's errors collect in ``errors``."""
    from playwright import sync_api

    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(
            executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True
        )
        try:
            page = browser.new_page(viewport={"width": WIDTH, "height": HEIGHT})
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(out.as_uri(), wait_until="load", timeout=20_000)
            page.wait_for_function(JS_READY, timeout=20_000)
            yield page
        finally:
            browser.close()


def _tool_pose(model: pin.Model, data: pin.Data, q: np.ndarray) -> pin.SE3:
    pin.framesForwardKinematics(model, data, q)
    return data.oMf[model.getFrameId("tool0")].copy()


@pytest.fixture(scope="module")
def replay(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, ServoScene]:
    robot = example_robot_data.load("ur5")
    model = robot.model
    data = model.createData()
    oMc = _tool_pose(model, data, Q_UR5)
    local = np.array(
        [[-0.05, -0.05, 0.5], [0.05, -0.05, 0.5], [0.05, 0.05, 0.5], [-0.05, 0.05, 0.5]]
    )
    scene = ServoScene(model, robot.visual_model, live=False)
    scene.add_target("plate", np.array([oMc.act(p) for p in local]))
    scene.add_camera("eye", A, (640, 480), 0xFF0000)
    scene.add_frame_marker("goal", 0x00AA00, A=A, resolution=(640, 480), pose=oMc)
    scene.set_view([0.9, 1.1, 0.7])
    path = []
    for k in range(20):
        q = Q_UR5 + np.array([0.6, 0.2, -0.3, 0.2, 0.3, 0.5]) * (k / 19)
        T = _tool_pose(model, data, q)
        path.append(T.translation)
        assert scene.record(k / 25, q, {"eye": T})
    folder = tmp_path_factory.mktemp("replay")
    out = scene.export_replay(folder / "ur5.html", paths={"eye": np.array(path)})
    assert out.stat().st_size > 1_000_000  # the meshes are embedded
    # the same replay with a camera video beside it: frame k (at k / 25 s, as the
    # recorded frames) a uniform grey of 10 k + 20
    frames = [np.full((240, 320), 10 * k + 20, np.uint8) for k in range(20)]
    video = write_video(folder / "camera.mp4", frames, fps=25.0)
    scene.export_replay(folder / "ur5_camera.html", camera_video=video)
    scene.close()
    return out, scene


def test_replay_has_animation_tracks(replay: tuple[Path, ServoScene]) -> None:
    out, scene = replay
    html = out.read_text(encoding="utf-8")
    assert "set_animation" in html and "MeshCat.Viewer" in html
    (anim,) = [c for c in read_replay_commands(html) if c["type"] == "set_animation"]
    paths = {a["path"] for a in anim["animations"]}
    robot = {
        "/meshcat/" + scene.viz.getViewerNodeName(g, pin.GeometryType.VISUAL)
        for g in scene.visual_model.geometryObjects
    }
    assert len(robot) == 7 and robot <= paths
    assert "/meshcat/armservo/cameras/eye" in paths
    assert all(len(t["keys"]) == 20 for a in anim["animations"] for t in a["clip"]["tracks"])


def test_replay_renders_and_plays_in_chromium(replay: tuple[Path, ServoScene]) -> None:
    from matplotlib import image

    out, _ = replay
    errors: list[str] = []
    with _opened(out, errors) as page:
        # (a) the scene's nodes
        robot = page.evaluate(JS_ROBOT)
        assert len(robot) == 7
        assert sum(r["meshes"] >= 1 for r in robot.values()) >= 6
        points = page.evaluate("""() => {
          const t = viewer.scene_tree.find(["meshcat", "armservo", "targets", "plate"]);
          return Object.keys(t.children).filter(k => {
            const o = t.children[k].children["<object>"];
            return o !== undefined && o.object.isMesh;
          });
        }""")
        assert {"point_1", "point_2", "point_3", "point_4", "patch"} <= set(points)
        kinds = page.evaluate("""() => [
          viewer.scene_tree.find(["meshcat","armservo","cameras","eye","frustum","<object>"])
            .object.type,
          viewer.scene_tree.find(["meshcat","armservo","paths","eye","<object>"]).object.type]
        """)
        assert kinds == ["LineSegments", "Line"]

        # the animation moves the arm: first and last keyframes differ
        duration = page.evaluate("() => viewer.animator.duration")
        assert duration == pytest.approx(19 / 25, rel=1e-3)
        page.evaluate("() => { viewer.animator.pause(); viewer.animator.seek(0); }")
        start = page.evaluate(JS_ROBOT)
        page.evaluate(f"() => viewer.animator.seek({duration})")
        end = page.evaluate(JS_ROBOT)
        moved = [
            np.linalg.norm(np.subtract(end[n]["origin"], start[n]["origin"])) for n in start
        ]
        assert max(moved) > 0.05, moved
        assert min(moved) < 1e-6  # the base link does not move

        # (b) a screenshot that shows the arm on a plain background
        # render now (this also points the camera at its orbit target), let the page
        # composite, then project the links with the camera that drew the picture
        page.evaluate("() => viewer.render()")
        page.evaluate(JS_NEXT_FRAMES)
        end = page.evaluate(JS_ROBOT)
        png = page.screenshot()
        shot_dir = out.parent
        (shot_dir / "screenshot.png").write_bytes(png)
    assert not errors, errors

    img = image.imread(io.BytesIO(png), format="png")[..., :3]
    assert img.shape == (HEIGHT, WIDTH, 3)
    bg = np.array([BACKGROUND] * 3)
    assert np.allclose(img[-5, 5], bg, atol=0.02)  # a corner shows the background
    body = img[30:]  # below meshcat's "Open Controls" bar
    distinct = len(np.unique((body * 255).astype(np.uint8).reshape(-1, 3), axis=0))
    differs = np.abs(body - bg).max(axis=2) > 0.1
    std = float(body.std())
    print(f"distinct colours {distinct}, std {std:.3f}, non-background {differs.mean():.3%}")
    assert distinct > 300
    assert std > 0.03
    assert differs.mean() > 0.01
    # the links' pixels (projected centres, last frame) are not background
    hits = 0
    for link in end.values():
        if link["pixel"] is None:
            continue
        x, y = (int(round(v)) for v in link["pixel"])
        if 2 <= x < WIDTH - 2 and 2 <= y < HEIGHT - 2:
            patch = img[y - 2 : y + 3, x - 2 : x + 3]
            hits += bool(np.median(np.abs(patch - bg).max(axis=2)) > 0.1)
    print(f"link centres on the arm: {hits} of {len(end)}")
    assert hits >= 4, [link["pixel"] for link in end.values()]


JS_VIDEO_AT = """async (t) => {
  viewer.animator.pause();
  viewer.animator.seek(t);
  const v = document.getElementById("armservo-camera-video");
  const deadline = performance.now() + 10000;
  while (performance.now() < deadline) {
    await new Promise(r => requestAnimationFrame(r));
    if (v.readyState >= 2 && !v.seeking && Math.abs(v.currentTime - t) < 0.02) break;
  }
  await new Promise(r => v.seeking ? v.addEventListener("seeked", r, {once: true}) : r());
  const c = document.createElement("canvas");
  c.width = v.videoWidth; c.height = v.videoHeight;
  const g = c.getContext("2d");
  g.drawImage(v, 0, 0);
  const px = g.getImageData(c.width >> 1, c.height >> 1, 1, 1).data;
  return {time: v.currentTime, width: v.videoWidth, grey: px[0], ready: v.readyState};
}"""


def test_replay_shows_the_camera_frame_of_the_animation_time(
        replay: tuple[Path, ServoScene]) -> None:
    """The camera panel's video (H.264, embedded) is sought to the scene animation's
    time: at t = k / 25 it shows frame k (grey 10 k + 20)."""
    import base64
    import re


    out = replay[0].with_name("ur5_camera.html")
    html = out.read_text()
    data = re.search(r'src="data:video/mp4;base64,([A-Za-z0-9+/=]+)"', html).group(1)
    assert base64.b64decode(data) == out.with_name("camera.mp4").read_bytes()
    errors: list[str] = []
    with _opened(out, errors) as page:
        shown = [page.evaluate(JS_VIDEO_AT, k / 25) for k in (3, 11, 17)]
    assert not errors, errors
    for k, got in zip((3, 11, 17), shown, strict=True):
        assert got["width"] == 320 and got["ready"] >= 2, got
        assert got["time"] == pytest.approx(k / 25, abs=0.02), got
        assert abs(got["grey"] - (10 * k + 20)) <= 4, got  # frame k, to H.264's rounding
