"""A video as the desired trajectory (teach by showing).

With rendered features, the teaching phase films its desired images: each frame of the
desired motion is rendered from the teaching camera and written to a lossless video
(``desired.avi``, FFV1). The desired image sequence is then *measured* from that file,
frame by frame, with the same corner detector the run uses. ``--desired-video FILE``
takes a user's video instead: its frames, at the file's frame rate from t = 0, are the
desired images.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pinocchio as pin

from armservo.errors import ConfigError
from armservo.vision.errors import VideoIOError

__all__ = ["SMOOTHING_WINDOW", "film_teaching", "desired_from_video"]

SMOOTHING_WINDOW = 9
"""Frames of the Savitzky-Golay cubic fit of the detected desired images: the
feedforward differentiates them, and a raw detection's 0.04 px of noise at 30 frames/s
is 1-2 px/s of velocity noise."""


def _detector(rig, patch):
    from armservo.vision.features import CornerDetector
    from armservo.vision.target import Target

    return CornerDetector(Target(patch[0]), rig.teacher.camera)


def film_teaching(rig, teaching, patch, path: str | Path | None = None) -> Path:
    """Render the desired images of a teaching phase into a lossless video.

    Parameters
    ----------
    rig : Rig
    teaching : Teaching
        Its ``frame_poses`` (the controlled frame at the image times) and ``times``.
    patch : tuple
        ``(points_patch, patch_pose)`` (:func:`armservo.scenarios.builder.sensor_patch`).
    path : path, optional
        Default: a temporary ``desired.avi``.

    Returns
    -------
    pathlib.Path
        Where the frames went.
    """
    from armservo.vision.render import render
    from armservo.vision.target import Target
    from armservo.vision.video import write_video

    target = Target(patch[0])
    cam = rig.teacher.camera
    if path is None:
        path = Path(tempfile.mkdtemp(prefix="armservo-desired-")) / "desired.avi"
    times = np.asarray(teaching.times)
    fps = 1.0 / float(np.median(np.diff(times))) if len(times) > 1 else 30.0

    def frames():
        for t, v in zip(times, teaching.frame_poses, strict=True):
            T_body = pin.XYZQUATToSE3(v)
            T_wc = rig.teacher.mount.pose(float(t), T_body)
            yield render(cam, T_wc.inverse() * patch[1](float(t), T_body), target,
                         rng=int(1e3 * t))

    return write_video(path, frames(), fps=fps)


def desired_from_video(path: str | Path, rig, patch, fps: float | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
    """The desired image sequence measured from a video.

    Parameters
    ----------
    path : path
        A video file or a folder of PNG frames.
    rig : Rig
        Its teaching camera measures the frames.
    patch : tuple
        ``(points_patch, patch_pose)``: the target the frames show.
    fps : float, optional
        The frame rate (default: the file's; 30 for a PNG folder).

    Returns
    -------
    times, images : numpy.ndarray
        (K,) from 0 and (K, N, 2): the detected corners, fitted by a local cubic over
        :data:`SMOOTHING_WINDOW` frames.

    Raises
    ------
    ConfigError
        No planar patch, a frame rate that is not positive.
    VideoIOError
        The video cannot be read.
    FeatureLostError
        A frame does not show the target (the message names the frame).
    """
    from armservo.vision.errors import FeatureLostError
    from armservo.vision.video import read_video

    if patch is None:
        raise ConfigError("a desired video shows a planar patch of feature points; this "
                          "scenario's features are not one")
    path = Path(path)
    if fps is None:
        fps = 30.0
        if path.is_file():
            cap = cv2.VideoCapture(str(path))
            fps = float(cap.get(cv2.CAP_PROP_FPS)) or 30.0
            cap.release()
    if not (math.isfinite(fps) and fps > 0):
        raise ConfigError(f"the desired video's frame rate must be > 0, got {fps}")
    det = _detector(rig, patch)
    images = []
    for k, frame in enumerate(read_video(path)):
        try:
            images.append(det.detect(frame))
        except FeatureLostError as err:
            raise FeatureLostError(f"desired video {path}, frame {k}: {err}") from err
    if not images:
        raise VideoIOError(f"desired video {path}: no frames")
    images = np.array(images)
    if len(images) >= SMOOTHING_WINDOW:  # a local cubic fit through the detection noise
        from scipy.signal import savgol_filter

        images = savgol_filter(images, SMOOTHING_WINDOW, 3, axis=0, mode="interp")
    return np.arange(len(images)) / fps, images
