"""Meshcat viewer of armservo: live viewing and self-contained replay HTML."""

from armservo.viewer.meshcat_scene import (
    ServoScene,
    frustum_corners,
    point_colors,
    read_replay_commands,
)

__all__ = ["ServoScene", "frustum_corners", "point_colors", "read_replay_commands"]
