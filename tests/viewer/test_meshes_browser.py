"""Render the robots' visual meshes in headless Chromium and compare their silhouettes.

For the UR5, the Panda (fingers locked) and the UR10, the replay HTML holds three
copies of the arm at one configuration: the visual model as ServoScene sends it
(``robot``), the collision model (``collision``) and, for the UR5, the visual model
sent as pinocchio does, a ``.dae`` as is (``old``). Every mesh is painted black on a
white background; each body alone, and the whole arm, is rendered from two views
with the same Meshcat camera for its visual and its collision geometry, and the
silhouettes' intersection over union (IoU) is measured. A disassembled mesh (the
UR5's old path, example-robot-data issue #177) scores low.
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import signal
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import example_robot_data
import numpy as np
import pinocchio as pin
import pytest

from armservo.viewer import ServoScene
from armservo.viewer.meshes import ServoVisualizer

CHROMIUM = Path("/usr/bin/chromium")
RENDER_TIMEOUT_S = 240.0  # one robot's renders; a renderer still busy is killed (a hang)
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
WIDTH, HEIGHT = 400, 300
FOV = 50.0  # vertical field of view of the Meshcat camera (degrees)
# Two viewing directions (from the body towards the eye), world frame, z up.
VIEWS = {"front": np.array([1.0, 0.7, 0.5]), "back": np.array([-0.6, -1.0, -0.35])}
BODY_IOU_MIN = 0.6  # the broken UR5 scores <= 0.35, correct renders >= 0.76
ROBOT_IOU_MIN = 0.85
Q_UR = np.array([0.4, -1.2, 1.6, -1.97, -1.57, 0.3])

# CI sets ARMSERVO_REQUIRE_BROWSER and installs Chromium: there, a missing browser fails.
pytestmark = pytest.mark.skipif(
    not CHROMIUM.exists() and not os.environ.get("ARMSERVO_REQUIRE_BROWSER"),
    reason="needs the system Chromium at /usr/bin/chromium (CI installs it)",
)

# Paint every mesh black (materials stay where they are: a material the viewer cannot
# draw stays undrawn) and wait until all geometry nodes hold their objects.
JS_READY = """(roots) => {
  if (typeof viewer === "undefined" || !viewer.scene_tree) return false;
  for (const [root, names] of Object.entries(roots)) {
    const g = viewer.scene_tree.find(["meshcat", root, "visuals"]);
    for (const n of names) {
      const node = g.children[n];
      if (!node || !node.children["<object>"]) return false;
    }
  }
  const paint = (m) => {
    if (Array.isArray(m)) { m.forEach(paint); return; }
    for (const k of ["color", "emissive", "specular"]) if (m[k]) m[k].setRGB(0, 0, 0);
    m.transparent = false; m.opacity = 1; m.needsUpdate = true;
  };
  viewer.scene_tree.find(["meshcat"]).object.traverse(o => { if (o.material) paint(o.material); });
  return true;
}"""

# Show only the given nodes of one root, place the camera and render; return the
# silhouette (dark pixels) as packed bits. The camera goes through Meshcat's own
# commands (/Cameras/default at the origin, the eye as the position of its camera);
# meshcat 0.3.2 has no command for the orbit target, so it is set on the controls.
# Both are in three.js's frame of the page: meshcat (x, y, z) is (x, z, -y).
# World-frame bounding box (meshcat frame) of the vertices of one node.
JS_BOX = """(path) => {
  const THREE = MeshCat.THREE;
  const obj = viewer.scene_tree.find(path).object;
  obj.updateMatrixWorld(true);
  const box = new THREE.Box3(), p = new THREE.Vector3();
  obj.traverse(o => {
    if (!o.isMesh) return;
    const pos = o.geometry.attributes.position;
    for (let i = 0; i < pos.count; i++) {
      box.expandByPoint(p.fromBufferAttribute(pos, i).applyMatrix4(o.matrixWorld));
    }
  });
  return [box.min.x, -box.max.z, box.min.y, box.max.x, -box.min.z, box.max.y];
}"""

JS_RENDER = """([roots, root, names, eye, target, fov]) => {
  for (const r of roots) {
    const g = viewer.scene_tree.find(["meshcat", r, "visuals"]);
    for (const n in g.children) g.children[n].object.visible = (r === root && names.includes(n));
  }
  const identity = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1];
  viewer.handle_command({type: "set_transform", path: "/Cameras/default", matrix: identity});
  const cam = "/Cameras/default/rotated/<object>";
  viewer.handle_command({type: "set_property", path: cam, property: "fov", value: fov});
  viewer.handle_command({type: "set_property", path: cam, property: "position", value: eye});
  viewer.controls.target.set(target[0], target[1], target[2]);
  viewer.render();
  const gl = viewer.renderer.getContext();
  const w = gl.drawingBufferWidth, h = gl.drawingBufferHeight;
  const px = new Uint8Array(w * h * 4);
  gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, px);
  const bits = new Uint8Array(Math.ceil(w * h / 8));
  for (let i = 0; i < w * h; i++) if (px[4 * i] < 128) bits[i >> 3] |= 128 >> (i & 7);
  let s = "";
  for (let i = 0; i < bits.length; i += 8192) {
    s += String.fromCharCode.apply(null, bits.subarray(i, i + 8192));
  }
  return [w, h, btoa(s)];
}"""


def _load(name: str) -> tuple[pin.Model, pin.GeometryModel, pin.GeometryModel, np.ndarray]:
    """Model, visual and collision models and a non-singular configuration."""
    robot = example_robot_data.load(name)
    model, visual, collision = robot.model, robot.visual_model, robot.collision_model
    if name == "panda":  # lock the fingers at the reference configuration
        lock = [model.getJointId(j) for j in ("panda_finger_joint1", "panda_finger_joint2")]
        q_ref = model.referenceConfigurations["default"]
        model, (visual, collision) = pin.buildReducedModel(model, [visual, collision], lock, q_ref)
        return model, visual, collision, np.array(q_ref[:7])
    return model, visual, collision, Q_UR.copy()


def _bodies(model: pin.Model, gmodel: pin.GeometryModel) -> dict[str, list[int]]:
    """Geometry indices of each body (parent frame)."""
    out: dict[str, list[int]] = defaultdict(list)
    for i, g in enumerate(gmodel.geometryObjects):
        out[model.frames[g.parentFrame].name].append(i)
    return out


def _scaled_forearm(visual: pin.GeometryModel) -> pin.GeometryModel:
    """The UR5 forearm alone, with an anisotropic meshScale and a shifted placement."""
    g = visual.geometryObjects[visual.getGeometryId("forearm_link_0")].copy()
    g.name = "scaled_forearm"
    g.meshScale = np.array([1.5, 0.8, 1.2])
    turn = pin.SE3(pin.utils.rpyToMatrix(0.3, -0.2, 0.5), np.array([0.1, 0.0, 0.05]))
    g.placement = turn * g.placement
    out = pin.GeometryModel()
    out.addGeometryObject(g)
    return out


def _world_points(model: pin.Model, gmodel: pin.GeometryModel, q: np.ndarray) -> list[np.ndarray]:
    """Points of each geometry in the world frame (mesh vertices, box corners)."""
    data, gdata = model.createData(), pin.GeometryData(gmodel)
    pin.forwardKinematics(model, data, q)
    pin.updateGeometryPlacements(model, data, gmodel, gdata)
    out = []
    for g, M in zip(gmodel.geometryObjects, gdata.oMg, strict=True):
        geom = g.geometry
        if hasattr(geom, "vertices"):
            local = np.asarray(geom.vertices()) * g.meshScale
        elif hasattr(geom, "halfSide"):
            local = np.array(np.meshgrid(*[[-h, h] for h in geom.halfSide])).reshape(3, -1).T
        else:
            local = np.zeros((1, 3))
        out.append(local @ M.rotation.T + M.translation)
    return out


def _three(p: np.ndarray) -> list[float]:
    """A meshcat (z-up) point in three.js's frame of the page (y up)."""
    return [float(p[0]), float(p[2]), float(-p[1])]


def _camera(points: np.ndarray, direction: np.ndarray) -> tuple[list[float], list[float]]:
    """Eye and target (three.js frame) framing the points' bounding sphere."""
    centre = (points.min(axis=0) + points.max(axis=0)) / 2
    radius = np.linalg.norm(points - centre, axis=1).max()
    dist = 1.05 * radius / np.sin(np.radians(FOV) / 2)
    eye = centre + dist * direction / np.linalg.norm(direction)
    return _three(eye), _three(centre)


def _export(name: str, out: Path) -> dict:
    """Write the replay of one robot; return what the renders need."""
    model, visual, collision, q = _load(name)
    roots = {"robot": visual, "collision": collision}
    if name == "ur5":
        roots["old"] = visual
        roots["scaled"] = _scaled_forearm(visual)
    scene = ServoScene(model, visual, live=False)
    scene.viz.setBackgroundColor(col_top=[1.0, 1.0, 1.0], col_bot=[1.0, 1.0, 1.0])
    for node in ("/Grid", "/Axes"):
        scene.vis[node].set_property("visible", False)
    for root in ("collision", "old", "scaled"):
        if root in roots:  # more copies of the arm, in the same page
            viz = ServoVisualizer(model, None, roots[root])
            viz.convert_meshes = root != "old"
            viz.initViewer(viewer=scene.vis)
            viz.loadViewerModel(rootNodeName=root)
            viz.display(q)
    scene.record(0.0, q)
    html = scene.export_replay(out / f"{name}.html", play=False)
    scene.close()
    vis_points = _world_points(model, visual, q)
    col_points = _world_points(model, collision, q)
    jobs = {}  # (body, view) -> camera; the same one for every root
    vis_bodies, col_bodies = _bodies(model, visual), _bodies(model, collision)
    for body, idx in vis_bodies.items():
        pts = np.vstack([vis_points[i] for i in idx] + [col_points[i] for i in col_bodies[body]])
        for view, d in VIEWS.items():
            jobs[body, view] = _camera(pts, d)
    everything = np.vstack(vis_points + col_points)
    for view, d in VIEWS.items():
        jobs["<robot>", view] = _camera(everything, d)
    names = {root: [g.name for g in gm.geometryObjects] for root, gm in roots.items()}
    groups = {  # body -> node names, per root
        root: {
            **{
                b: [gm.geometryObjects[i].name for i in idx]
                for b, idx in _bodies(model, gm).items()
            },
            "<robot>": names[root],
        }
        for root, gm in roots.items()
    }
    box = None
    if "scaled" in roots:
        pts = np.vstack(_world_points(model, roots["scaled"], q))
        box = np.concatenate([pts.min(axis=0), pts.max(axis=0)])
    return {
        "html": html,
        "names": names,
        "groups": groups,
        "jobs": jobs,
        "bodies": list(vis_bodies),
        "scaled_box": box,
    }


def _mask(result: list) -> np.ndarray:
    w, h, b64 = result
    bits = np.unpackbits(np.frombuffer(base64.b64decode(b64), dtype=np.uint8))[: w * h]
    return bits.reshape(h, w).astype(bool)


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 0.0


@pytest.fixture(scope="module")
def silhouettes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict]:
    """IoU against the collision model, per robot, root, body and view."""
    out = tmp_path_factory.mktemp("meshes")
    results: dict[str, dict] = {}
    for name in ("ur5", "panda", "ur10"):
        info = _export(name, out)
        for attempt in (1, 2):  # a browser that hangs is killed, then retried afresh
            try:
                results[name] = _render_in_child(info, out / f"{name}-{attempt}")
                break
            except (TimeoutError, RuntimeError):
                if attempt == 2:
                    raise
    _print_worst(results)
    return results


def _render_in_child(info: dict, stem: Path) -> dict:
    """Run ``_silhouettes_of`` in a child process of its own session: Playwright's driver
    and Chromium are its descendants, so a hang anywhere (page, renderer, driver or the
    Python side of Playwright) ends with the whole group killed, never with a stuck test.
    """
    request, answer = stem.with_suffix(".in.json"), stem.with_suffix(".out.json")
    jobs = [[b, v, eye, target] for (b, v), (eye, target) in info["jobs"].items()]
    request.write_text(json.dumps({**info, "html": str(info["html"]), "jobs": jobs,
                                   "scaled_box": info["scaled_box"] is not None}))
    child = subprocess.Popen(
        [sys.executable, __file__, str(request), str(answer)],
        start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        log, _ = child.communicate(timeout=RENDER_TIMEOUT_S)
    except subprocess.TimeoutExpired as err:
        os.killpg(child.pid, signal.SIGKILL)
        child.communicate()
        raise TimeoutError(f"{info['html'].name}: no renders in {RENDER_TIMEOUT_S} s") from err
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(child.pid, signal.SIGKILL)  # nothing of the child's outlives it
    if child.returncode != 0:
        tail = log[-3000:]
        raise RuntimeError(f"{info['html'].name}: renderer exited {child.returncode}\n{tail}")
    res = json.loads(answer.read_text())
    iou = {root: {(b, v): x for b, v, x in rows} for root, rows in res["iou"].items()}
    box = None
    if res["box"] is not None:
        box = (np.array(res["box"]), info["scaled_box"])
    return {"iou": iou, "bodies": info["bodies"], "scaled_box": box}


def _render_main(request: Path, answer: Path) -> None:
    """The child's side: open Chromium, render, write the IoU table as JSON."""
    from playwright import sync_api

    info = json.loads(request.read_text())
    info["html"] = Path(info["html"])
    info["jobs"] = {(b, v): (eye, target) for b, v, eye, target in info["jobs"]}
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS,
                                     headless=True)
        try:
            res = _silhouettes_of(browser, info)
        finally:
            with contextlib.suppress(Exception):
                browser.close()
    rows = {root: [[b, v, x] for (b, v), x in t.items()] for root, t in res["iou"].items()}
    box = None if res["scaled_box"] is None else res["scaled_box"][0].tolist()
    answer.write_text(json.dumps({"iou": rows, "box": box}))


def _silhouettes_of(browser, info: dict) -> dict:
    """One robot's IoU table and scaled box, rendered in a new page."""
    page = browser.new_page(viewport={"width": WIDTH, "height": HEIGHT})
    errors: list[str] = []
    page.on("pageerror", lambda e, errors=errors: errors.append(str(e)))
    page.goto(info["html"].as_uri(), wait_until="load", timeout=30_000)
    page.wait_for_function(JS_READY, arg=info["names"], timeout=30_000)
    roots = list(info["names"])
    rendered = [r for r in ("robot", "collision", "old") if r in roots]
    iou: dict[str, dict] = {r: {} for r in rendered if r != "collision"}
    for (body, view), (eye, target) in info["jobs"].items():
        masks = {}
        for root in rendered:
            nodes = info["groups"][root].get(body, [])
            args = [roots, root, nodes, eye, target, FOV]
            masks[root] = _mask(page.evaluate(JS_RENDER, args))
        assert masks["collision"].any(), (info["html"].stem, body, view)
        for root in iou:
            iou[root][body, view] = _iou(masks[root], masks["collision"])
    box = None
    if info["scaled_box"]:
        path = ["meshcat", "scaled", "visuals", "scaled_forearm"]
        box = (np.array(page.evaluate(JS_BOX, path)), None)
    page.close()
    assert not errors, errors
    return {"iou": iou, "bodies": info["bodies"], "scaled_box": box}


def _print_worst(results: dict) -> None:
    for name, res in results.items():  # shown with pytest -s
        for root, table in res["iou"].items():
            for view in VIEWS:
                body = {b: v for (b, w), v in table.items() if w == view and b != "<robot>"}
                worst = min(body, key=body.get)
                print(
                    f"{name:5s} {root:6s} {view:5s} worst body {worst} {body[worst]:.3f}"
                    f"  whole robot {table['<robot>', view]:.3f}"
                )


@pytest.mark.parametrize("name", ["ur5", "panda", "ur10"])
def test_visual_meshes_match_collision_silhouettes(silhouettes: dict, name: str) -> None:
    table = silhouettes[name]["iou"]["robot"]
    for view in VIEWS:
        bodies = {b: v for (b, w), v in table.items() if w == view and b != "<robot>"}
        assert set(bodies) == set(silhouettes[name]["bodies"])
        assert min(bodies.values()) >= BODY_IOU_MIN, (view, bodies)
        assert table["<robot>", view] >= ROBOT_IOU_MIN, (view, table["<robot>", view])


def test_ur5_dae_sent_as_is_fails_the_body_check(silhouettes: dict) -> None:
    """The old path (pinocchio sends the .dae as is) renders the UR5 disassembled."""
    table = silhouettes["ur5"]["iou"]["old"]
    worst = min(v for (b, _), v in table.items() if b != "<robot>")
    assert worst < BODY_IOU_MIN, table


def test_mesh_scale_and_placement_are_applied(silhouettes: dict) -> None:
    """A converted mesh with an anisotropic meshScale lands where coal's vertices are."""
    rendered, expected = silhouettes["ur5"]["scaled_box"]
    assert np.allclose(rendered, expected, atol=1e-3), (rendered, expected)


if __name__ == "__main__":  # the renderer child of _render_in_child
    _render_main(Path(sys.argv[1]), Path(sys.argv[2]))
