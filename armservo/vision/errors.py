"""Typed errors of the vision layer (subclasses of :mod:`armservo.errors`)."""

from __future__ import annotations

from armservo.errors import ArmservoError, GeometryError

__all__ = ["FeatureLostError", "VideoIOError"]


class FeatureLostError(GeometryError):
    """The image no longer yields the feature points: the target's marker is not found,
    a corner fails its checks (moved too far, too little contrast, too small to refine),
    or the tracker cannot recover by re-detection."""


class VideoIOError(ArmservoError, OSError):
    """A video (or frame folder) cannot be written or read."""
