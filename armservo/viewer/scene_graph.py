"""Meshcat scene of a servoing arm: the arm, its server, the view and the redraws.

The arm's visual meshes are loaded through ``pinocchio.visualize.MeshcatVisualizer``,
with ``.dae``/``.obj`` files converted to per-material OBJ meshes (see
:mod:`armservo.viewer.meshes`). The scene's objects (targets, cameras, markers, paths)
and their node paths come from :class:`armservo.viewer.scene_objects.SceneObjects`,
replay recording and export from :class:`armservo.viewer.recording.ReplayRecorder`,
servers and windows from :mod:`armservo.viewer.server`.

Servers are bound to 127.0.0.1 only. In headless mode (``live=False``) no server
runs while the scene is built and recorded: the commands are kept in memory and a
loopback server lives only for the few hundred milliseconds of ``export_replay``.
"""

from __future__ import annotations

import subprocess
import weakref
from collections.abc import Mapping

import meshcat
import numpy as np
import pinocchio as pin

from armservo.viewer.drawing import Decimator, as_matrix
from armservo.viewer.meshes import ServoVisualizer
from armservo.viewer.recording import ReplayRecorder
from armservo.viewer.scene_objects import ROOT, SceneObjects
from armservo.viewer.server import RecordingWindow, ServerWindow, start_loopback_server

__all__ = ["ROBOT_ROOT", "ROOT", "ServoScene"]

#: Root node name of the robot, as given to ``loadViewerModel``.
ROBOT_ROOT = "robot"

# A plain light background, so that screenshots are easy to judge.
_BACKGROUND = [0.93, 0.93, 0.93]
# Default eye of the viewing camera (world frame), closer than meshcat's (3, 0, 1).
_DEFAULT_EYE = (1.2, 1.2, 0.8)


class ServoScene(SceneObjects, ReplayRecorder):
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
    server : tuple, optional
        ``(process, zmq_url, web_url)`` of a loopback server started beforehand
        (:func:`~armservo.viewer.server.start_loopback_server`); the scene owns it from
        then on and stops it on :meth:`close`.
    rate_hz : float
        Redraw rate that ``should_draw`` lets through (25 Hz by default).
    replay_rate_hz : float
        Rate at which ``record`` keeps frames (25 Hz by default).
    convert_meshes : bool
        Send ``.dae``/``.obj`` visual meshes as per-material OBJ meshes (the default;
        see :mod:`armservo.viewer.meshes`). False sends them as pinocchio does, and the
        example-robot-data UR5 then renders disassembled.

    Attributes
    ----------
    url : str or None
        Web address of the live viewer (None when headless).
    vis : meshcat.Visualizer
        The underlying visualizer (root ``/meshcat``).
    viz : armservo.viewer.meshes.ServoVisualizer
        Pinocchio's visualizer (a subclass converting the meshes) holding the arm.
    """

    def __init__(
        self,
        model: pin.Model,
        visual_model: pin.GeometryModel,
        *,
        live: bool,
        zmq_url: str | None = None,
        server: tuple | None = None,
        rate_hz: float = 25.0,
        replay_rate_hz: float = 25.0,
        convert_meshes: bool = True,
    ) -> None:
        self.live = bool(live)
        self.rate_hz = float(rate_hz)
        self.replay_rate_hz = float(replay_rate_hz)
        self._draw_gate = Decimator(rate_hz)
        self._record_gate = Decimator(replay_rate_hz)

        if zmq_url is not None:
            host = zmq_url.split("://", 1)[-1].rsplit(":", 1)[0]
            if host not in ("127.0.0.1", "localhost"):
                raise ValueError(f"only loopback meshcat servers are allowed, got {zmq_url!r}")
            self._window = ServerWindow(zmq_url)
        elif self.live:
            proc, url, web_url = server if server is not None else start_loopback_server()
            self._window = ServerWindow(url, proc, web_url)
        else:
            self._window = RecordingWindow()
        # Stop the server on close(), on garbage collection and at interpreter exit.
        self._finalizer = weakref.finalize(self, self._window.close)
        self.url: str | None = self._window.web_url
        self.vis = meshcat.Visualizer(window=self._window)

        self.model = model
        self.visual_model = visual_model
        self.viz = ServoVisualizer(model, None, visual_model)
        self.viz.convert_meshes = bool(convert_meshes)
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
            self.vis[self._path_of(name)].set_transform(as_matrix(pose))
