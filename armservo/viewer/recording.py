"""Recording of replay frames, their meshcat animation and the static replay HTML."""

from __future__ import annotations

import base64
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import meshcat
import numpy as np
import pinocchio as pin
import umsgpack
from meshcat.animation import Animation

from armservo.viewer.drawing import Decimator, as_matrix

try:  # coal shapes need an offset like pinocchio applies in updatePlacements
    import coal

    _PLANE_TYPES: tuple[type, ...] = (coal.Plane, coal.Halfspace)
except ImportError:  # pragma: no cover - pinocchio 3+ ships coal
    _PLANE_TYPES = ()

__all__ = ["ReplayRecorder", "read_replay_commands", "camera_panel", "MAX_EMBEDDED_VIDEO"]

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


MAX_EMBEDDED_VIDEO = 64 * 2**20
"""Largest camera video embedded in a replay, bytes (a larger one stays beside it)."""

_PANEL = """<div id="armservo-camera" style="position:absolute;left:8px;bottom:8px;
width:34%;max-width:520px;z-index:10;background:#000;border:1px solid #777">
<video id="armservo-camera-video" muted playsinline preload="auto"
 src="data:video/mp4;base64,{data}" style="width:100%;display:block"></video>
<div style="color:#ddd;font:12px sans-serif;padding:2px 5px">camera: the rendered frame,
detected (green) and desired (red) features</div></div>
<script>
(function () {{  // the camera's frame at the animation's time (both from the run's t = 0)
  const v = document.getElementById("armservo-camera-video");
  function sync() {{
    const a = (typeof viewer !== "undefined") ? viewer.animator : null;
    if (a && a.actions.length && v.readyState >= 1 && !v.seeking) {{
      const t = a.actions.reduce((m, x) => Math.max(m, x.time), 0);
      const want = Math.min(t, v.duration || t);
      if (Math.abs(v.currentTime - want) > 0.015) v.currentTime = want;
    }}
    requestAnimationFrame(sync);
  }}
  requestAnimationFrame(sync);
}})();
</script>
"""


def camera_panel(video: Path) -> str:
    """The replay's camera panel: ``video`` (H.264 MP4) embedded, sought to the scene
    animation's time on every browser frame; a note instead if it is too large."""
    size = video.stat().st_size
    if size > MAX_EMBEDDED_VIDEO:
        return (f'<div id="armservo-camera" style="position:absolute;left:8px;bottom:8px;'
                f'color:#ddd;font:12px sans-serif">camera: {video.name} ({size >> 20} MB, '
                f'not embedded)</div>')
    return _PANEL.format(data=base64.b64encode(video.read_bytes()).decode("ascii"))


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


def _set_keyframe(frame_node: Any, T: np.ndarray) -> None:
    """Position and quaternion keys of a rigid transform (as meshcat's set_transform)."""
    frame_node.set_property("position", "vector3", [float(v) for v in T[:3, 3]])
    frame_node.set_property("quaternion", "quaternion", _js_quaternion(T[:3, :3]))


MAX_REPLAY_FRAMES = 9000
"""Frames a replay keeps (6 min at 25 Hz); a longer run halves the rate each time it
would exceed them, so the replay spans the whole run in bounded memory."""


class ReplayRecorder:
    """Replay half of :class:`~armservo.viewer.scene_graph.ServoScene` (a mixin).

    The scene provides the attributes below, ``_path_of(name)`` (node path of a named
    object, KeyError if unknown), ``set_path`` and ``update``.
    """

    replay_rate_hz: float
    model: pin.Model
    visual_model: pin.GeometryModel
    vis: meshcat.Visualizer
    viz: Any  # pinocchio.visualize.MeshcatVisualizer
    _data: pin.Data
    _gdata: pin.GeometryData
    _nodes: dict[str, str]
    _record_gate: Decimator
    _frames: list[tuple[float, np.ndarray, dict[str, np.ndarray]]]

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
        mats = {self._check_known(n): as_matrix(p).copy() for n, p in (poses or {}).items()}
        self._frames.append((float(t), np.array(q, dtype=float), mats))
        if len(self._frames) > MAX_REPLAY_FRAMES:  # a long run: half the rate, bounded memory
            del self._frames[1::2]
            self._record_gate.period *= 2.0
        return True

    def _check_known(self, name: str) -> str:
        self._path_of(name)  # type: ignore[attr-defined]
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

    def show_recording(self) -> None:
        """Live viewer after a run: the scene at the last recorded frame, and the whole
        recording attached as an animation (paused; Meshcat's controls play it)."""
        if not self._frames:
            return
        _, q, mats = self._frames[-1]
        self.vis.set_animation(self.build_animation(), play=False, repetitions=1)
        self.update(q, mats)  # type: ignore[attr-defined]

    def export_replay(
        self,
        path: str | os.PathLike[str],
        paths: Mapping[str, np.ndarray] | None = None,
        *,
        play: bool = True,
        camera_video: str | os.PathLike[str] | None = None,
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
        camera_video : path-like, optional
            An MP4 of the camera's frames (``camera.mp4``, its time the run's): embedded
            beside the scene and kept on the animation's time (:func:`camera_panel`).

        Returns
        -------
        pathlib.Path
            The written file.
        """
        out = Path(path)
        for name, pts in (paths or {}).items():
            self.set_path(name, pts)  # type: ignore[attr-defined]
        if self._frames:
            _, q0, mats0 = self._frames[0]
            self.update(q0, mats0)  # type: ignore[attr-defined]
        self.vis.set_animation(self.build_animation(), play=play, repetitions=1)
        html = self.vis.static_html()
        if camera_video is not None:
            html = html.replace("</body>", camera_panel(Path(camera_video)) + "</body>", 1)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(html, encoding="utf-8")
        return out
