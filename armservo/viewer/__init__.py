"""Meshcat viewer of armservo: live viewing and self-contained replay HTML.

Modules: :mod:`~armservo.viewer.scene_graph` (:class:`ServoScene`: the arm, the server,
the view), :mod:`~armservo.viewer.scene_objects` (the scene's objects and their node
paths), :mod:`~armservo.viewer.recording` (replay frames, animation, static HTML),
:mod:`~armservo.viewer.meshes` (robot meshes as per-material OBJ),
:mod:`~armservo.viewer.server` (the loopback server and its windows) and
:mod:`~armservo.viewer.drawing` (pure helpers).
"""

from armservo.viewer.drawing import frustum_corners, point_colors
from armservo.viewer.recording import read_replay_commands
from armservo.viewer.scene_graph import ServoScene

__all__ = ["ServoScene", "frustum_corners", "point_colors", "read_replay_commands"]
