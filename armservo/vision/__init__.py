"""The camera in the loop: a printable target, rendered frames, detected and tracked
features, and video files.

- :mod:`~armservo.vision.target`: :class:`Target`, X-corners at the feature points and an
  ArUco marker that identifies the target and fixes its orientation;
- :mod:`~armservo.vision.render`: :func:`render`, a frame of the target at a pose (pinhole
  by the plane's homography, catadioptric by lifting each pixel onto the sphere);
- :mod:`~armservo.vision.features`: :class:`CornerDetector` (marker, predicted corners,
  ``cornerSubPix``) and :class:`KLTTracker` (Lucas-Kanade with re-detection);
- :mod:`~armservo.vision.video`: video files (FFV1 lossless, H.264 for people, PNG frames)
  and :func:`overlay`.

Pixels follow OpenCV (centres at integers), as ``camera.project`` does.
"""

from armservo.vision.errors import FeatureLostError, VideoIOError
from armservo.vision.features import CornerDetector, KLTTracker
from armservo.vision.render import default_background, render
from armservo.vision.target import Target
from armservo.vision.video import VideoWriter, overlay, read_video, write_video

__all__ = ["Target", "render", "default_background", "CornerDetector", "KLTTracker",
           "FeatureLostError", "VideoIOError", "VideoWriter", "write_video", "read_video",
           "overlay"]
