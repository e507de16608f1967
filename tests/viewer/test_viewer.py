"""Fast checks of the Meshcat viewer: node paths, replay content, servers and cleanup."""

from __future__ import annotations

import gc
import os
import subprocess
import sys
import time
from pathlib import Path

import example_robot_data
import numpy as np
import pinocchio as pin
import pytest

from armservo.viewer import ServoScene, frustum_corners, point_colors, read_replay_commands, server

Q_UR5 = np.array([0.0, -1.2, 1.6, -1.97, -1.57, 0.0])
A = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def ur5() -> pin.RobotWrapper:
    return example_robot_data.load("ur5")


def _tool_pose(model: pin.Model, q: np.ndarray, frame: str = "tool0") -> pin.SE3:
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return data.oMf[model.getFrameId(frame)].copy()


def _target_points(oMc: pin.SE3) -> np.ndarray:
    local = np.array(
        [[-0.05, -0.05, 0.5], [0.05, -0.05, 0.5], [0.05, 0.05, 0.5], [-0.05, 0.05, 0.5]]
    )
    return np.array([oMc.act(p) for p in local])


def _listening_addresses(pid: int) -> list[str]:
    """Local addresses (hex, as in /proc/net/tcp*) of the LISTEN sockets of a process."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(link[8:-1])
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == "0A" and fields[9] in inodes:  # 0A = LISTEN
                found.append(fields[1])
    return found


# -- pure geometry ---------------------------------------------------------------------------
def test_frustum_corners_reproject_to_image_corners() -> None:
    corners = frustum_corners(A, (640, 480), 0.2)
    assert np.allclose(corners[:, 2], 0.2)
    pix = (A @ corners.T).T
    pix = pix[:, :2] / pix[:, 2:]
    assert np.allclose(pix, [[0, 0], [640, 0], [640, 480], [0, 480]])
    # x right, y down: the first corner (top-left pixel) is at -x, -y
    assert corners[0, 0] < 0 and corners[0, 1] < 0


def test_point_colors_distinct() -> None:
    for n in (1, 4, 8, 20):
        colors = point_colors(n)
        assert len(colors) == n == len(set(colors))
        assert all(0 <= c <= 0xFFFFFF for c in colors)


# -- headless scene --------------------------------------------------------------------------
def test_headless_starts_nothing(ur5: pin.RobotWrapper) -> None:
    with ServoScene(ur5.model, ur5.visual_model, live=False) as scene:
        assert scene.url is None
        assert scene.server_proc is None
        scene.update(Q_UR5)  # harmless without a server


def test_export_contains_node_paths_and_tracks(
    ur5: pin.RobotWrapper, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    started = []
    real_start = server.start_loopback_server

    def spy_start(*args, **kwargs):
        out = real_start(*args, **kwargs)
        started.append(out[0])
        return out

    monkeypatch.setattr(server, "start_loopback_server", spy_start)
    oMc = _tool_pose(ur5.model, Q_UR5)
    scene = ServoScene(ur5.model, ur5.visual_model, live=False)
    scene.add_target("plate", _target_points(oMc))
    scene.add_camera("eye", A, (640, 480), 0xFF0000)
    scene.add_camera("fixed", A, (640, 480), 0x0000FF)
    scene.add_sphere_camera("omni", 0.03, 0x00AA00)
    scene.add_frame_marker("goal", 0xFF00FF, A=A, resolution=(640, 480), pose=oMc)
    assert not started  # headless: no server while building
    for k in range(40):
        q = Q_UR5 + 0.01 * k
        scene.record(k * 0.01, q, {"eye": _tool_pose(ur5.model, q)})
    assert scene.n_frames == 10  # 0.4 s at 25 Hz
    out = scene.export_replay(tmp_path / "replay.html", paths={"eye": np.zeros((5, 3))})
    scene.close()

    # the short-lived export server is gone
    assert len(started) == 1 and started[0].poll() is not None
    cmds = read_replay_commands(out)
    objects = {c["path"] for c in cmds if c["type"] == "set_object"}
    robot_nodes = [
        "/meshcat/" + scene.viz.getViewerNodeName(g, pin.GeometryType.VISUAL)
        for g in ur5.visual_model.geometryObjects
    ]
    assert robot_nodes[0].startswith("/meshcat/robot/visuals/")
    assert set(robot_nodes) <= objects
    for p in (
        "targets/plate/patch",
        "targets/plate/point_1",
        "targets/plate/point_4",
        "cameras/eye/frustum",
        "cameras/eye/triad",
        "cameras/fixed/frustum",
        "cameras/omni/sphere",
        "markers/goal/triad",
        "markers/goal/ghost",
        "paths/eye",
    ):
        assert f"/meshcat/armservo/{p}" in objects, p
    assert "/meshcat/armservo/targets/plate/point_5" not in objects

    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    assert anim["options"] == {"play": True, "repetitions": 1}
    tracks = {a["path"]: a["clip"] for a in anim["animations"]}
    assert set(tracks) == set(robot_nodes) | {"/meshcat/armservo/cameras/eye"}
    clip = tracks[robot_nodes[-1]]
    assert clip["fps"] == 25.0
    assert {t["name"] for t in clip["tracks"]} == {".position", ".quaternion"}
    assert all(len(t["keys"]) == 10 for t in clip["tracks"])
    times = [k["time"] for k in clip["tracks"][0]["keys"]]
    assert np.allclose(times, np.arange(10) * 1.0)  # frames at 25 Hz of a 25 fps clip
    # every track path is a node that holds an object below it
    assert all(any(o.startswith(p + "/") or o == p for o in objects) for p in tracks)


def test_keyframes_match_meshcat_visualizer_placements(ur5: pin.RobotWrapper) -> None:
    """The replay puts each mesh where MeshcatVisualizer.display would put it."""
    scene = ServoScene(ur5.model, ur5.visual_model, live=False)
    q = Q_UR5 + np.array([0.3, -0.2, 0.1, 0.4, -0.5, 0.6])
    scene.record(0.0, Q_UR5)
    scene.record(1.0, q)
    anim = scene.build_animation()

    captured: dict[str, np.ndarray] = {}

    class Capture:
        def __init__(self, path: str = "") -> None:
            self.path = path

        def __getitem__(self, name: str) -> Capture:
            return Capture(name)

        def set_transform(self, T: np.ndarray) -> None:
            captured["/meshcat/" + self.path] = np.array(T)

    real = scene.viz.viewer
    scene.viz.viewer = Capture()
    try:
        scene.viz.display(q)
    finally:
        scene.viz.viewer = real
    clips = {p.lower(): c for p, c in anim.clips.items()}
    assert set(captured) == set(clips)
    for path, T in captured.items():
        tr = clips[path].tracks
        pos = tr["position"].values[-1]
        x, y, z, w = tr["quaternion"].values[-1]
        R = pin.Quaternion(w, x, y, z).toRotationMatrix()
        assert np.allclose(pos, T[:3, 3], atol=1e-9)
        assert np.allclose(R, T[:3, :3], atol=1e-9)
    scene.close()


def test_reduced_panda(tmp_path: Path) -> None:
    panda = example_robot_data.load("panda")
    lock = [panda.model.getJointId(n) for n in ("panda_finger_joint1", "panda_finger_joint2")]
    model, (vmodel,) = pin.buildReducedModel(panda.model, [panda.visual_model], lock, panda.q0)
    assert model.nq == 7
    q0 = panda.q0[:7]
    with ServoScene(model, vmodel, live=False) as scene:
        scene.add_camera("eye", A, (640, 480), 0xFF0000)
        for k in range(3):
            q = q0 + 0.1 * k
            scene.record(k * 0.04, q, {"eye": _tool_pose(model, q, "panda_hand")})
        anim = scene.build_animation()
    names = {p.lower() for p in anim.clips}
    assert "/meshcat/robot/visuals/panda_leftfinger_0" in names
    assert len(names) == len(vmodel.geometryObjects) + 1


def test_decimation(ur5: pin.RobotWrapper) -> None:
    with ServoScene(ur5.model, ur5.visual_model, live=False, rate_hz=30.0) as scene:
        ticks = np.arange(0.0, 1.0, 0.001)
        assert sum(scene.should_draw(t) for t in ticks) == 30
        kept = [scene.record(t, Q_UR5) for t in ticks]
        assert sum(kept) == 25
        assert scene.record(0.9995, Q_UR5, force=True)
        assert not scene.record(0.5, Q_UR5)  # time going back is refused
        scene.clear_recording()
        assert scene.n_frames == 0


def test_bad_inputs(ur5: pin.RobotWrapper) -> None:
    with ServoScene(ur5.model, ur5.visual_model, live=False) as scene:
        scene.add_camera("eye", A, (640, 480), 0xFF0000)
        with pytest.raises(KeyError, match="nope"):
            scene.update(Q_UR5, {"nope": np.eye(4)})
        with pytest.raises(KeyError):
            scene.record(0.0, Q_UR5, {"nope": np.eye(4)})
        with pytest.raises(ValueError):
            scene.add_frame_marker("eye", 0x00FF00)  # name taken by a camera
        with pytest.raises(ValueError):
            scene.add_target("a/b", np.zeros((3, 3)))
        with pytest.raises(ValueError):
            scene.update(Q_UR5, {"eye": np.eye(3)})
    with pytest.raises(ValueError, match="loopback"):
        ServoScene(ur5.model, ur5.visual_model, live=True, zmq_url="tcp://10.0.0.1:6000")


# -- live server -----------------------------------------------------------------------------
def test_live_server_is_loopback_and_stopped_on_close(ur5: pin.RobotWrapper) -> None:
    with ServoScene(ur5.model, ur5.visual_model, live=True) as scene:
        assert scene.url is not None and scene.url.startswith("http://127.0.0.1:")
        proc = scene.server_proc
        assert proc is not None and proc.poll() is None
        addresses = _listening_addresses(proc.pid)
        assert len(addresses) >= 2  # zmq and http
        loopback = "0100007F:"  # 127.0.0.1 in /proc/net/tcp
        assert all(a.startswith(loopback) for a in addresses), addresses
        http_port = int(scene.url.rsplit(":", 1)[1].split("/")[0])
        assert f"{loopback}{http_port:04X}" in addresses
        scene.update(Q_UR5)
        # a second scene can share the server and leaves it running when closed
        other = ServoScene(ur5.model, ur5.visual_model, live=True, zmq_url=scene.zmq_url)
        assert other.url == scene.url and other.server_proc is None
        other.close()
        assert proc.poll() is None
    assert proc.poll() is not None


def test_live_server_stopped_on_garbage_collection(ur5: pin.RobotWrapper) -> None:
    scene = ServoScene(ur5.model, ur5.visual_model, live=True)
    proc = scene.server_proc
    assert proc is not None and proc.poll() is None
    del scene
    gc.collect()
    assert proc.poll() is not None


def test_server_exits_when_its_parent_dies() -> None:
    """A server whose parent is killed (no finalizers run) stops by itself."""
    code = (
        "import os\n"
        "from armservo.viewer.server import start_loopback_server\n"
        "proc = start_loopback_server()[0]\n"
        "print(proc.pid, flush=True)\n"
        "os._exit(0)\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
        cwd=Path(__file__).resolve().parents[2],
    )
    pid = int(res.stdout.split()[-1])
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        # an exited but unreaped child of init would show as a zombie
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
        if state == "Z":
            break
        time.sleep(0.1)
    else:
        os.kill(pid, 9)
        pytest.fail("the orphaned meshcat server kept running")
