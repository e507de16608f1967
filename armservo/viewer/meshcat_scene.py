"""Meshcat scene of a servoing arm: live viewing and a self-contained replay HTML.

The scene shows the arm (its visual meshes, loaded through
``pinocchio.visualize.MeshcatVisualizer``), feature-point targets, camera frustums,
pose markers and camera paths. It depends only on pinocchio, meshcat and numpy.

Node-path scheme (below meshcat's root ``/meshcat``)::

    robot/visuals/<geometry name>          arm meshes (pinocchio's own naming)
    armservo/targets/<name>/patch          semi-transparent patch of a target
    armservo/targets/<name>/point_<i>      feature point i = 1..N (one colour each)
    armservo/cameras/<name>/frustum        camera frustum (line segments)
    armservo/cameras/<name>/triad          camera axes (x red, y green, z blue)
    armservo/cameras/<name>/sphere         catadioptric camera drawn as a sphere
    armservo/markers/<name>/...            pose marker (triad, ghost frustum)
    armservo/paths/<name>                  polyline of a path

Servers: meshcat's own ``meshcat.Visualizer()`` binds its HTTP port on every
interface (0.0.0.0 and ::), so this module starts its own server that binds both the
ZeroMQ and the HTTP port to 127.0.0.1. In headless mode (``live=False``) no server
runs while the scene is built and recorded: the commands are kept in memory and a
loopback server lives only for the few hundred milliseconds of ``export_replay``.
"""

from __future__ import annotations

import base64
import colorsys
import os
import re
import subprocess
import sys
import time
import weakref
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
import umsgpack
import zmq
from meshcat.animation import Animation
from meshcat.servers.tree import SceneTree, find_node
from pinocchio.visualize import MeshcatVisualizer

try:  # coal shapes need an offset like pinocchio applies in updatePlacements
    import coal

    _PLANE_TYPES: tuple[type, ...] = (coal.Plane, coal.Halfspace)
except ImportError:  # pragma: no cover - pinocchio 3+ ships coal
    _PLANE_TYPES = ()

__all__ = ["ServoScene", "frustum_corners", "point_colors", "read_replay_commands"]

#: Root of every armservo node (targets, cameras, markers, paths).
ROOT = "armservo"
#: Root node name of the robot, as given to ``loadViewerModel``.
ROBOT_ROOT = "robot"

# A plain light background, so that screenshots are easy to judge.
_BACKGROUND = [0.93, 0.93, 0.93]
# Default eye of the viewing camera (world frame), closer than meshcat's (3, 0, 1).
_DEFAULT_EYE = (1.2, 1.2, 0.8)
# Distinct colours for feature points 1..8 (more are spread over the hue circle).
_POINT_PALETTE = (0xE41A1C, 0x4DAF4A, 0x377EB8, 0xFF7F00, 0x984EA3, 0xFFD92F, 0x00CED1, 0xA65628)
_REQUEST_TIMEOUT_MS = 60_000

# The loopback server, run as ``python -c``: meshcat's ZMQWebSocketBridge with the
# HTTP listener bound to 127.0.0.1 (meshcat binds it to all interfaces). It exits
# by itself when its parent process dies, so a killed run leaks nothing.
_SERVER_SCRIPT = r"""
import os, sys
import tornado.ioloop
import meshcat.servers.zmqserver as zs

class LoopbackBridge(zs.ZMQWebSocketBridge):
    def make_app(self):
        app = super().make_app()
        listen = app.listen
        def listen_loopback(port, **kwargs):
            kwargs.setdefault("address", self.host)
            return listen(port, **kwargs)
        app.listen = listen_loopback
        return app

parent = int(sys.argv[1])
bridge = LoopbackBridge(host="127.0.0.1")
print("zmq_url=" + bridge.zmq_url, flush=True)
print("web_url=" + bridge.web_url, flush=True)
null = os.open(os.devnull, os.O_WRONLY)
os.dup2(null, 1)

def check_parent():
    if os.getppid() != parent:
        bridge.ioloop.stop()

tornado.ioloop.PeriodicCallback(check_parent, 1000).start()
bridge.run()
"""


# ---------------------------------------------------------------------------
# Small helpers
# ---------------------------------------------------------------------------
def _as_matrix(pose: pin.SE3 | np.ndarray | None) -> np.ndarray:
    """Return a 4x4 homogeneous matrix from an SE3, a 4x4 array or None (identity)."""
    if pose is None:
        return np.eye(4)
    if isinstance(pose, pin.SE3):
        return np.array(pose.homogeneous, dtype=float)
    T = np.asarray(pose, dtype=float)
    if T.shape != (4, 4):
        raise ValueError(f"a pose must be a pinocchio.SE3 or a 4x4 array, got shape {T.shape}")
    return T


def _check_name(name: str) -> str:
    if not name or "/" in name:
        raise ValueError(f"node name must be non-empty and contain no '/': {name!r}")
    return name


def _rgb(color: int) -> tuple[float, float, float]:
    return (((color >> 16) & 0xFF) / 255.0, ((color >> 8) & 0xFF) / 255.0, (color & 0xFF) / 255.0)


def point_colors(n: int) -> list[int]:
    """Distinct colours (0xRRGGBB) for feature points 1..n.

    Parameters
    ----------
    n : int
        Number of points.

    Returns
    -------
    list of int
        The first 8 come from a fixed palette, further ones are spread over hue.
    """
    colors = list(_POINT_PALETTE[:n])
    for i in range(len(colors), n):
        r, g, b = colorsys.hsv_to_rgb(((i - 8) * 0.618034) % 1.0, 0.85, 0.9)
        colors.append((int(r * 255) << 16) | (int(g * 255) << 8) | int(b * 255))
    return colors


def frustum_corners(A: np.ndarray, resolution: tuple[int, int], depth: float) -> np.ndarray:
    """Back-project the 4 image corners to the plane z = depth of the camera frame.

    Parameters
    ----------
    A : (3, 3) array
        Camera intrinsic matrix.
    resolution : (w, h)
        Image size in pixels.
    depth : float
        Distance of the far plane along the optical axis z (metres).

    Returns
    -------
    (4, 3) array
        Corners (0,0), (w,0), (w,h), (0,h) in the camera frame (x right, y down, z forward).
    """
    w, h = resolution
    pix = np.array([[0.0, 0.0, 1.0], [w, 0.0, 1.0], [w, h, 1.0], [0.0, h, 1.0]])
    rays = np.linalg.solve(np.asarray(A, dtype=float), pix.T).T
    return depth * rays / rays[:, 2:3]


def _segments(pairs: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Stack segment end points as the (3, 2K) float32 array meshcat wants."""
    return np.array([p for pair in pairs for p in pair], dtype=np.float32).T


def _frustum_segments(corners: np.ndarray) -> np.ndarray:
    """Apex-to-corner edges, the far rectangle and a small 'up' tick on the top edge."""
    o = np.zeros(3)
    pairs = [(o, c) for c in corners]
    pairs += [(corners[i], corners[(i + 1) % 4]) for i in range(4)]
    # A triangle above the top edge (image row 0, i.e. -y) tells up from down.
    top_mid = 0.5 * (corners[0] + corners[1])
    half = 0.25 * (corners[1] - corners[0])
    tip = top_mid + np.array([0.0, -0.35 * np.linalg.norm(corners[1] - corners[0]) / 2, 0.0])
    pairs += [(top_mid - half, tip), (tip, top_mid + half)]
    return _segments(pairs)


def _geometry_track_matrix(geom: pin.GeometryObject, oMg: pin.SE3) -> tuple[np.ndarray, bool]:
    """Placement of a visual node as pinocchio's MeshcatVisualizer sets it, without scale.

    Returns the rigid 4x4 matrix and whether the object has a non-unit mesh scale
    (whose scale the animation must then keep in a ``scale`` track).
    """
    M = pin.SE3(oMg)
    if _PLANE_TYPES and isinstance(geom.geometry, _PLANE_TYPES):
        M.translation = M.translation + M.rotation @ (geom.geometry.d * geom.geometry.n)
    scaled = not np.allclose(geom.meshScale, 1.0)
    return np.array(M.homogeneous), scaled


def _js_quaternion(R: np.ndarray) -> list[float]:
    """three.js quaternion [x, y, z, w] of a rotation matrix."""
    q = pin.Quaternion(np.asarray(R, dtype=float))
    q.normalize()
    return [float(q.x), float(q.y), float(q.z), float(q.w)]


class _Decimator:
    """Pass one call per period of (simulated) time; a time going back restarts it."""

    def __init__(self, rate_hz: float) -> None:
        if rate_hz <= 0:
            raise ValueError("rate must be positive")
        self.period = 1.0 / rate_hz
        self.last: float | None = None

    def __call__(self, t: float) -> bool:
        if self.last is None or t < self.last or t - self.last >= self.period * (1 - 1e-6):
            self.last = t
            return True
        return False


# ---------------------------------------------------------------------------
# Server and windows
# ---------------------------------------------------------------------------
def _start_loopback_server(timeout: float = 30.0) -> tuple[subprocess.Popen, str, str]:
    """Start a meshcat server bound to 127.0.0.1; return (process, zmq_url, web_url)."""
    env = dict(os.environ)
    meshcat_site = str(Path(meshcat.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (meshcat_site, env.get("PYTHONPATH")) if p)
    proc = subprocess.Popen(
        [sys.executable, "-u", "-c", _SERVER_SCRIPT, str(os.getpid())],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        env=env,
        start_new_session=True,  # a Ctrl-C in the caller's terminal is the caller's
    )
    urls: dict[str, str] = {}
    deadline = time.monotonic() + timeout
    assert proc.stdout is not None
    while len(urls) < 2:
        line = proc.stdout.readline().decode("utf-8").strip()
        if "=" in line:
            key, value = line.split("=", 1)
            urls[key] = value
        elif proc.poll() is not None or time.monotonic() > deadline:
            _stop_process(proc)
            raise RuntimeError(f"the meshcat server did not start (exit code {proc.poll()})")
    proc.stdout.close()
    return proc, urls["zmq_url"], urls["web_url"]


def _stop_process(proc: subprocess.Popen | None) -> None:
    if proc is None or proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


class _ServerWindow(meshcat.visualizer.ViewerWindow):
    """A meshcat window talking to a server, which it may own (then it stops it)."""

    def __init__(
        self, zmq_url: str, server_proc: subprocess.Popen | None = None, web_url: str | None = None
    ) -> None:
        # ViewerWindow.__init__ would print the URL: set its fields ourselves.
        self.server_proc = server_proc
        self.zmq_url = zmq_url
        self.zmq_socket = None
        self.connect_zmq()
        if web_url is None:
            web_url = self.request_web_url()
            self.connect_zmq()  # meshcat reconnects after asking for the URL too
        self.web_url = web_url

    def connect_zmq(self) -> None:
        if self.zmq_socket is not None:
            self.zmq_socket.close(linger=0)
        self.zmq_socket = self.context.socket(zmq.REQ)
        self.zmq_socket.setsockopt(zmq.LINGER, 0)
        self.zmq_socket.setsockopt(zmq.RCVTIMEO, _REQUEST_TIMEOUT_MS)
        self.zmq_socket.connect(self.zmq_url)

    def send_frames(self, frames: list[bytes]) -> None:
        """Send one raw command (type, path, msgpack data) and wait for the reply."""
        self.zmq_socket.send_multipart(frames)
        self.zmq_socket.recv()

    def close(self) -> None:
        if self.zmq_socket is not None:
            self.zmq_socket.close(linger=0)
            self.zmq_socket = None
        _stop_process(self.server_proc)


class _RecordingWindow:
    """Headless stand-in for a meshcat window: keeps the scene tree in memory.

    It mirrors the server's bookkeeping (the last transform, object and properties of
    each node) and only starts a loopback server when the static HTML is asked for.
    """

    server_proc = None
    web_url = None

    def __init__(self) -> None:
        self.tree = SceneTree()

    def send(self, command: Any) -> None:
        data = command.lower()
        path = [p for p in data["path"].split("/") if p]
        frames = [data["type"].encode("utf-8"), data["path"].encode("utf-8"), umsgpack.packb(data)]
        kind = data["type"]
        if kind == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                parent.pop(path[-1], None)
            else:
                self.tree = SceneTree()
            return
        node = find_node(self.tree, path)
        if kind == "set_transform":
            node.transform = frames
        elif kind == "set_object":
            node.object = frames
            node.properties = []
        elif kind == "set_property":
            node.properties.append(frames)
        elif kind == "set_animation":
            node.animation = frames
        else:  # pragma: no cover - meshcat has no other scene command
            raise ValueError(f"unsupported meshcat command {kind!r}")

    def _walk(self):
        stack = [self.tree]
        while stack:
            node = stack.pop()
            yield node
            stack.extend(reversed(list(node.values())))

    def get_scene(self) -> str:
        """Replay the tree into a short-lived loopback server and return its HTML."""
        proc, zmq_url, web_url = _start_loopback_server()
        window = _ServerWindow(zmq_url, proc, web_url)
        try:
            for node in self._walk():
                for frames in [node.object] + node.properties + [node.transform, node.animation]:
                    if frames is not None:
                        window.send_frames(frames)
            return window.get_scene()
        finally:
            window.close()

    def close(self) -> None:
        self.tree = SceneTree()


# ---------------------------------------------------------------------------
# The scene
# ---------------------------------------------------------------------------
class ServoScene:
    """Meshcat scene of an arm with targets, cameras, markers and paths.

    Parameters
    ----------
    model : pinocchio.Model
        Kinematic model of the arm (possibly reduced with ``buildReducedModel``).
    visual_model : pinocchio.GeometryModel
        Visual geometries matching ``model``.
    live : bool
        True: run a meshcat server bound to 127.0.0.1 (see ``url``) and send every
        drawing command to it. False (headless): no server, nothing opened or waited
        for; commands are kept in memory and a short-lived loopback server is only
        started by ``export_replay``.
    zmq_url : str, optional
        Connect to this already running server (``tcp://127.0.0.1:<port>``) instead
        of starting one. Only loopback addresses are accepted.
    rate_hz : float
        Redraw rate that ``should_draw`` lets through (25 Hz by default).
    replay_rate_hz : float
        Rate at which ``record`` keeps frames (25 Hz by default).

    Attributes
    ----------
    url : str or None
        Web address of the live viewer (None when headless).
    vis : meshcat.Visualizer
        The underlying visualizer (root ``/meshcat``).
    viz : pinocchio.visualize.MeshcatVisualizer
        Pinocchio's visualizer holding the arm.
    """

    def __init__(
        self,
        model: pin.Model,
        visual_model: pin.GeometryModel,
        *,
        live: bool,
        zmq_url: str | None = None,
        rate_hz: float = 25.0,
        replay_rate_hz: float = 25.0,
    ) -> None:
        self.live = bool(live)
        self.rate_hz = float(rate_hz)
        self.replay_rate_hz = float(replay_rate_hz)
        self._draw_gate = _Decimator(rate_hz)
        self._record_gate = _Decimator(replay_rate_hz)

        if zmq_url is not None:
            host = zmq_url.split("://", 1)[-1].rsplit(":", 1)[0]
            if host not in ("127.0.0.1", "localhost"):
                raise ValueError(f"only loopback meshcat servers are allowed, got {zmq_url!r}")
            self._window = _ServerWindow(zmq_url)
        elif self.live:
            proc, url, web_url = _start_loopback_server()
            self._window = _ServerWindow(url, proc, web_url)
        else:
            self._window = _RecordingWindow()
        # Stop the server on close(), on garbage collection and at interpreter exit.
        self._finalizer = weakref.finalize(self, self._window.close)
        self.url: str | None = self._window.web_url
        self.vis = meshcat.Visualizer(window=self._window)

        self.model = model
        self.visual_model = visual_model
        self.viz = MeshcatVisualizer(model, None, visual_model)
        self.viz.initViewer(viewer=self.vis)
        self.viz.loadViewerModel(rootNodeName=ROBOT_ROOT)
        self.viz.setBackgroundColor(col_top=_BACKGROUND, col_bot=_BACKGROUND)
        self.set_view(_DEFAULT_EYE)
        # Own data for the replay, so the export never disturbs the live viewer.
        self._data = model.createData()
        self._gdata = pin.GeometryData(visual_model)

        self._nodes: dict[str, str] = {}  # movable object name -> node path
        self._colors: dict[str, int] = {}
        self._frames: list[tuple[float, np.ndarray, dict[str, np.ndarray]]] = []

    # -- context manager and cleanup -------------------------------------------------
    def __enter__(self) -> ServoScene:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop the meshcat server this scene started (idempotent)."""
        self._finalizer()

    @property
    def server_proc(self) -> subprocess.Popen | None:
        """The server process this scene started, if any (headless: None)."""
        return self._window.server_proc

    @property
    def zmq_url(self) -> str | None:
        """ZeroMQ address of the server in use, for other scenes to share (headless: None)."""
        return getattr(self._window, "zmq_url", None)

    # -- scene content ---------------------------------------------------------------
    def _register(self, name: str, path: str, color: int | None = None) -> str:
        _check_name(name)
        old = self._nodes.get(name)
        if old is not None and old != path:
            raise ValueError(f"name {name!r} is already used by {old}")
        self._nodes[name] = path
        if color is not None:
            self._colors[name] = color
        self.vis[path].delete()  # re-adding replaces
        return path

    def node_path(self, name: str) -> str:
        """Full meshcat path (e.g. ``/meshcat/armservo/cameras/cam``) of a named object."""
        return "/meshcat/" + self._nodes[name]

    def add_target(
        self,
        name: str,
        points_world: np.ndarray,
        *,
        pose: pin.SE3 | np.ndarray | None = None,
        corners: np.ndarray | None = None,
        color: int = 0x6A8CC8,
        opacity: float = 0.35,
        point_radius: float = 0.008,
    ) -> None:
        """Draw a target: a semi-transparent patch and one coloured sphere per point.

        Parameters
        ----------
        name : str
            Target name; nodes go to ``armservo/targets/<name>``.
        points_world : (N, 3) array
            Feature points in the world frame, for the target at ``pose``.
        pose : pinocchio.SE3 or (4, 4) array, optional
            Pose of the target frame now (identity by default). ``update`` and
            ``record`` move the target by giving its later poses.
        corners : (M, 3) array, optional
            Corners of the patch in the world frame (a planar polygon, M >= 3).
            Without it a rectangle fitted to the points, with a margin, is drawn.
        color, opacity : int, float
            Colour (0xRRGGBB) and opacity of the patch.
        point_radius : float
            Radius of the point spheres (metres).
        """
        P = np.atleast_2d(np.asarray(points_world, dtype=float))
        if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0:
            raise ValueError("points_world must be an (N, 3) array with N >= 1")
        path = self._register(name, f"{ROOT}/targets/{name}", color)
        T = _as_matrix(pose)
        Tinv = np.linalg.inv(T)
        local = P @ Tinv[:3, :3].T + Tinv[:3, 3]
        node = self.vis[path]

        if corners is not None:
            C = np.asarray(corners, dtype=float)
            if C.ndim != 2 or C.shape[1] != 3 or len(C) < 3:
                raise ValueError("corners must be an (M, 3) array with M >= 3")
            C = C @ Tinv[:3, :3].T + Tinv[:3, 3]
        else:
            C = self._fit_patch(local, margin=4 * point_radius)
        if C is not None:
            faces = np.array([[0, i, i + 1] for i in range(1, len(C) - 1)], dtype=np.uint32)
            material = mg.MeshLambertMaterial(
                color=color, opacity=opacity, transparent=True, depthWrite=False
            )
            node["patch"].set_object(mg.TriangularMeshGeometry(C, faces), material)

        for i, (p, c) in enumerate(zip(local, point_colors(len(local)), strict=True), start=1):
            point = node[f"point_{i}"]
            point.set_object(mg.Sphere(point_radius), mg.MeshLambertMaterial(color=c))
            point.set_transform(_translation(p))
        node.set_transform(T)

    @staticmethod
    def _fit_patch(points: np.ndarray, margin: float) -> np.ndarray | None:
        """Rectangle in the best plane of the points, covering them plus a margin."""
        if len(points) < 3:
            return None
        c = points.mean(axis=0)
        _, s, Vt = np.linalg.svd(points - c)
        if s[1] < 1e-9:  # collinear: no plane
            return None
        # In-plane axes along the first edge (points 1 -> 2), so that a square of points
        # gets a square patch (principal axes are arbitrary for a square).
        n = Vt[2]
        e = points[1] - points[0]
        e = e - (e @ n) * n
        u = e / np.linalg.norm(e) if np.linalg.norm(e) > 1e-9 else Vt[0]
        v = np.cross(n, u)
        a = (points - c) @ u
        b = (points - c) @ v
        a0, a1 = a.min() - margin, a.max() + margin
        b0, b1 = b.min() - margin, b.max() + margin
        return np.array(
            [c + a0 * u + b0 * v, c + a1 * u + b0 * v, c + a1 * u + b1 * v, c + a0 * u + b1 * v]
        )

    def add_camera(
        self,
        name: str,
        A: np.ndarray,
        resolution: tuple[int, int],
        color: int,
        depth: float = 0.15,
    ) -> None:
        """Draw a pinhole camera as a frustum of line segments and a small triad.

        Parameters
        ----------
        name : str
            Camera name; node ``armservo/cameras/<name>`` (its pose is the camera frame:
            z forward, x right, y down).
        A : (3, 3) array
            Intrinsic matrix.
        resolution : (w, h)
            Image size in pixels.
        color : int
            Colour 0xRRGGBB of the frustum.
        depth : float
            Depth of the drawn far rectangle (metres).
        """
        path = self._register(name, f"{ROOT}/cameras/{name}", color)
        corners = frustum_corners(A, resolution, depth)
        node = self.vis[path]
        node["frustum"].set_object(
            mg.LineSegments(
                mg.PointsGeometry(_frustum_segments(corners)), mg.LineBasicMaterial(color=color)
            )
        )
        node["triad"].set_object(mg.triad(0.4 * depth))

    def add_sphere_camera(self, name: str, radius: float = 0.03, color: int = 0x8E44AD) -> None:
        """Draw a (catadioptric) camera as a semi-transparent sphere with a triad.

        Parameters
        ----------
        name : str
            Camera name; node ``armservo/cameras/<name>``.
        radius : float
            Sphere radius (metres).
        color : int
            Colour 0xRRGGBB.
        """
        path = self._register(name, f"{ROOT}/cameras/{name}", color)
        node = self.vis[path]
        node["sphere"].set_object(
            mg.Sphere(radius), mg.MeshLambertMaterial(color=color, opacity=0.5)
        )
        node["triad"].set_object(mg.triad(2.0 * radius))

    def add_frame_marker(
        self,
        name: str,
        color: int,
        *,
        size: float = 0.08,
        A: np.ndarray | None = None,
        resolution: tuple[int, int] | None = None,
        pose: pin.SE3 | np.ndarray | None = None,
    ) -> None:
        """Draw a pose marker (e.g. the desired camera pose): a triad and a ghost.

        Parameters
        ----------
        name : str
            Marker name; node ``armservo/markers/<name>``.
        color : int
            Colour 0xRRGGBB of the ghost.
        size : float
            Length of the triad axes (metres); also the ghost frustum depth.
        A, resolution : optional
            Intrinsics and image size: the ghost is then a frustum, else a small sphere.
        pose : pinocchio.SE3 or (4, 4) array, optional
            Initial pose (identity by default).
        """
        path = self._register(name, f"{ROOT}/markers/{name}", color)
        node = self.vis[path]
        node["triad"].set_object(mg.triad(size))
        if A is not None and resolution is not None:
            seg = _frustum_segments(frustum_corners(A, resolution, size))
            node["ghost"].set_object(
                mg.LineSegments(
                    mg.PointsGeometry(seg), mg.LineBasicMaterial(color=color, opacity=0.5)
                )
            )
        else:
            node["ghost"].set_object(
                mg.Sphere(0.15 * size), mg.MeshLambertMaterial(color=color, opacity=0.4)
            )
        node.set_transform(_as_matrix(pose))

    def set_path(self, name: str, points_world: np.ndarray, color: int | None = None) -> None:
        """Draw (or replace) a polyline, e.g. the path of a camera.

        Parameters
        ----------
        name : str
            Path name; node ``armservo/paths/<name>``.
        points_world : (K, 3) array
            Vertices in the world frame, K >= 2 (fewer draws nothing).
        color : int, optional
            Colour 0xRRGGBB; by default that of the camera/marker of the same name.
        """
        _check_name(name)
        P = np.asarray(points_world, dtype=float).reshape(-1, 3)
        node = self.vis[f"{ROOT}/paths/{name}"]
        if len(P) < 2:
            node.delete()
            return
        if color is None:
            color = self._colors.get(name, 0x333333)
        node.set_object(
            mg.Line(mg.PointsGeometry(P.T.astype(np.float32)), mg.LineBasicMaterial(color=color))
        )

    def set_view(self, eye_world: np.ndarray) -> None:
        """Place the default viewing camera at ``eye_world``; it looks at the origin.

        Parameters
        ----------
        eye_world : (3,) array
            Eye position in the world frame (z up). The orbit target stays the origin.
        """
        x, y, z = (float(v) for v in np.asarray(eye_world, dtype=float).reshape(3))
        # meshcat's camera sits in ``rotated``, a Y-up frame: world (x, y, z) = (x, -z', y').
        self.vis["/Cameras/default/rotated/<object>"].set_property("position", [x, z, -y])

    # -- drawing -------------------------------------------------------------------
    def should_draw(self, t: float) -> bool:
        """Tell whether to redraw at time ``t`` to keep to ``rate_hz`` (then True).

        Parameters
        ----------
        t : float
            Current (simulated) time in seconds.
        """
        return self._draw_gate(t)

    def update(
        self,
        q: np.ndarray | None,
        poses: Mapping[str, pin.SE3 | np.ndarray] | None = None,
    ) -> None:
        """Redraw the arm at ``q`` and move the named cameras, markers and targets.

        About 5 ms: call it at 25-30 Hz (see ``should_draw``), not every control tick.

        Parameters
        ----------
        q : (nq,) array or None
            Joint configuration (None leaves the arm where it is).
        poses : dict name -> pinocchio.SE3 or (4, 4) array, optional
            World poses of objects added before.
        """
        if q is not None:
            self.viz.display(np.asarray(q, dtype=float))
        for name, pose in (poses or {}).items():
            self.vis[self._path_of(name)].set_transform(_as_matrix(pose))

    def _path_of(self, name: str) -> str:
        try:
            return self._nodes[name]
        except KeyError:
            raise KeyError(f"no camera, marker or target named {name!r}") from None

    # -- recording and replay ----------------------------------------------------------
    def record(
        self,
        t: float,
        q: np.ndarray,
        poses: Mapping[str, pin.SE3 | np.ndarray] | None = None,
        *,
        force: bool = False,
    ) -> bool:
        """Keep a replay frame, at most ``replay_rate_hz`` of them per second.

        Parameters
        ----------
        t : float
            Time in seconds (increasing).
        q : (nq,) array
            Joint configuration.
        poses : dict name -> pinocchio.SE3 or (4, 4) array, optional
            World poses of moving cameras, markers and targets.
        force : bool
            Keep the frame whatever the rate (e.g. the last one of a run).

        Returns
        -------
        bool
            Whether the frame was kept.
        """
        if self._frames and t <= self._frames[-1][0]:
            return False
        if not (self._record_gate(t) or force):
            return False
        self._record_gate.last = t
        mats = {self._check_known(n): _as_matrix(p).copy() for n, p in (poses or {}).items()}
        self._frames.append((float(t), np.array(q, dtype=float), mats))
        return True

    def _check_known(self, name: str) -> str:
        self._path_of(name)
        return name

    @property
    def n_frames(self) -> int:
        """Number of recorded replay frames."""
        return len(self._frames)

    def clear_recording(self) -> None:
        """Forget the recorded frames."""
        self._frames.clear()
        self._record_gate.last = None

    def build_animation(self) -> Animation:
        """Build the meshcat animation of the recorded frames.

        One keyframe per recorded frame, at its recorded time (frame number
        ``(t - t0) * replay_rate_hz`` at ``replay_rate_hz`` frames per second), for every
        robot visual node and every object that has a pose in some frame.

        Returns
        -------
        meshcat.animation.Animation
        """
        anim = Animation(default_framerate=self.replay_rate_hz)
        if not self._frames:
            return anim
        t0 = self._frames[0][0]
        model, data, gmodel, gdata = self.model, self._data, self.visual_model, self._gdata
        names = [
            self.viz.getViewerNodeName(g, pin.GeometryType.VISUAL) for g in gmodel.geometryObjects
        ]
        for t, q, mats in self._frames:
            frame = anim.at_frame(self.vis, (t - t0) * self.replay_rate_hz)
            pin.forwardKinematics(model, data, q)
            pin.updateGeometryPlacements(model, data, gmodel, gdata)
            for i, (geom, node) in enumerate(zip(gmodel.geometryObjects, names, strict=True)):
                T, scaled = _geometry_track_matrix(geom, gdata.oMg[i])
                _set_keyframe(frame[node], T)
                if scaled:
                    frame[node].set_property("scale", "vector3", [float(s) for s in geom.meshScale])
            for name, T in mats.items():
                _set_keyframe(frame[self._nodes[name]], T)
        return anim

    def export_replay(
        self,
        path: str | os.PathLike[str],
        paths: Mapping[str, np.ndarray] | None = None,
        *,
        play: bool = True,
    ) -> Path:
        """Write a self-contained HTML replay of the recorded frames.

        The scene is set to the first recorded frame, the animation is attached
        (``set_animation(..., repetitions=1)``) and meshcat's static HTML is written;
        it opens in a browser without any server.

        Parameters
        ----------
        path : path-like
            Output ``.html`` file (parent folders are created).
        paths : dict name -> (K, 3) array, optional
            Polylines to draw first (see ``set_path``; colour of the same-named camera).
        play : bool
            Start playing when the page opens.

        Returns
        -------
        pathlib.Path
            The written file.
        """
        out = Path(path)
        for name, pts in (paths or {}).items():
            self.set_path(name, pts)
        if self._frames:
            _, q0, mats0 = self._frames[0]
            self.update(q0, mats0)
        self.vis.set_animation(self.build_animation(), play=play, repetitions=1)
        html = self.vis.static_html()
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(html, encoding="utf-8")
        return out


_COMMAND_RE = re.compile(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)")


def read_replay_commands(html: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Decode the meshcat commands embedded in a static HTML (for checks and tests).

    Parameters
    ----------
    html : str or path-like
        The HTML text, or the path of an exported file.

    Returns
    -------
    list of dict
        The commands in page order (``type``, ``path`` and the command's fields;
        ``set_animation`` has ``animations``, each with ``path`` and ``clip.tracks``).
    """
    if isinstance(html, os.PathLike):
        html = Path(html).read_text(encoding="utf-8")
    return [umsgpack.unpackb(base64.b64decode(m)) for m in _COMMAND_RE.findall(html)]


def _translation(p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


def _set_keyframe(frame_node: Any, T: np.ndarray) -> None:
    """Position and quaternion keys of a rigid transform (as meshcat's set_transform)."""
    frame_node.set_property("position", "vector3", [float(v) for v in T[:3, 3]])
    frame_node.set_property("quaternion", "quaternion", _js_quaternion(T[:3, :3]))
