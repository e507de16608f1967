"""A video as the desired trajectory (teach by showing).

With rendered features, the teaching phase films its desired images: the desired motion
is rendered from the teaching camera at the camera's frame rate (frame ``k`` at exactly
``k / fps``, the poses interpolated between ticks) and encoded, in memory, as a lossless
video (FFV1 in an ``.avi``, the rate stored as ``fps/1``). The desired image sequence is
then *measured* from that video, frame by frame, with the same corner detector the run
uses; the runner writes the file into the run folder (``desired.avi``,
:meth:`FilmedTeaching.save`): nothing is written outside it. ``--desired-video FILE``
takes a user's video instead: its frames, at the file's frame rate from t = 0, are the
desired images.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from armservo.errors import ConfigError
from armservo.vision.errors import VideoIOError

__all__ = ["SMOOTHING_WINDOW", "FilmedTeaching", "film_teaching", "detect_desired_images",
           "measure_video", "smooth_desired"]

SMOOTHING_WINDOW = 9
"""Frames of the Savitzky-Golay cubic fit of the detected desired images: the
feedforward differentiates them, and a raw detection's 0.04 px of noise at 30 frames/s
is 1-2 px/s of velocity noise."""


def smooth_desired(images: np.ndarray, window: int) -> np.ndarray:
    """Measured desired images (K, N, 2) fitted by a local cubic over ``window`` frames
    (Savitzky-Golay), through the measurement noise the feedforward would differentiate.

    Returns ``images`` itself for ``window`` <= 1 or fewer than ``window`` frames.
    """
    if window <= 1 or len(images) < window:
        return images
    from scipy.signal import savgol_filter  # lazily: 20 % of a run's start-up

    return savgol_filter(images, window, 3, axis=0, mode="interp")


def _detector(rig, patch):
    from armservo.vision.features import CornerDetector
    from armservo.vision.target import Target

    return CornerDetector(Target(patch[0]), rig.teacher.camera)


@dataclass
class FilmedTeaching:
    """The desired video of a teaching phase, held in memory until the run folder exists.

    Attributes
    ----------
    data : bytes
        The encoded file (FFV1, lossless, in an ``.avi``).
    name : str
        Its file name in the run folder.
    fps : float
        The camera's frame rate (stored exactly in the file).
    times : numpy.ndarray, shape (K,)
        ``k / fps``.
    frame_poses : numpy.ndarray, shape (K, 7)
        The controlled frame (XYZQUAT) at those times.
    exact : numpy.ndarray, shape (K, N, 2)
        The exact projections of the feature points at those times (ground truth).
    """

    data: bytes
    name: str
    fps: float
    times: np.ndarray
    frame_poses: np.ndarray
    exact: np.ndarray

    def frames(self):
        """The decoded grey frames, in order (an iterator)."""
        from armservo.vision.video import decode_video

        return decode_video(self.data)

    def save(self, folder: str | Path) -> Path:
        """Write the file into ``folder`` (through ``<name>.partial``, then renamed).

        Raises
        ------
        VideoIOError
            It cannot be written (no file is left under the final name).
        """
        from armservo.vision.video import write_bytes_atomic

        return write_bytes_atomic(Path(folder) / self.name, self.data)


def _pose_at(poses: np.ndarray, dt: float, t: float) -> pin.SE3:
    """The pose at ``t`` between the per-tick poses (XYZQUAT), held after the last."""
    f = t / dt
    i = min(int(math.floor(f + 1e-9)), len(poses) - 1)
    a = min(max(f - i, 0.0), 1.0)
    T0 = pin.XYZQUATToSE3(poses[i])
    if i + 1 >= len(poses) or a < 1e-9:
        return T0
    T1 = pin.XYZQUATToSE3(poses[i + 1])
    return T0 * pin.exp6(a * pin.log6(T0.inverse() * T1))


def film_teaching(rig, teaching, patch) -> FilmedTeaching:
    """Render the desired images of a teaching phase into a lossless video, in memory.

    Parameters
    ----------
    rig : Rig
        Its ``frame_rate`` is the video's.
    teaching : Teaching
        Its ``desired_poses`` (the controlled frame at every tick), ``dt`` and
        ``times`` (the span filmed: ``0`` to ``times[-1]``).
    patch : tuple
        ``(points_patch, patch_pose)`` (:func:`armservo.scenarios.builder.sensor_patch`).

    Returns
    -------
    FilmedTeaching
    """
    from armservo.vision.render import render
    from armservo.vision.target import Target
    from armservo.vision.video import encode_video

    target = Target(patch[0])
    cam = rig.teacher.camera
    fps = float(rig.frame_rate)
    span = float(teaching.times[-1]) if len(teaching.times) else 0.0
    times = np.arange(int(math.floor(span * fps + 1e-9)) + 1) / fps
    bodies = [_pose_at(teaching.desired_poses, teaching.dt, float(t)) for t in times]
    points = np.asarray(patch[0], float)  # in the patch frame
    exact = []

    def frames():
        for t, T_body in zip(times, bodies, strict=True):
            T_wc = rig.teacher.mount.pose(float(t), T_body)
            T_cp = T_wc.inverse() * patch[1](float(t), T_body)
            exact.append(cam.project(points @ T_cp.rotation.T + T_cp.translation,
                                     check_bounds=False))
            yield render(cam, T_cp, target, rng=int(1e3 * t))

    data = encode_video(frames(), fps=fps)
    return FilmedTeaching(data, "desired.avi", fps, times,
                          np.array([pin.SE3ToXYZQUAT(T) for T in bodies]), np.array(exact))


def detect_desired_images(path: str | Path, rig, patch, fps: float | None = None,
                          undistort: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The desired image sequence detected, frame by frame, in a video.

    Parameters
    ----------
    path : path or FilmedTeaching
        A video file, a folder of PNG frames, or a video filmed in memory (its own
        times).
    rig : Rig
        Its teaching camera measures the frames.
    patch : tuple
        ``(points_patch, patch_pose)``: the target the frames show.
    fps : float, optional
        The frame rate (default: the file's; 30 for a PNG folder).
    undistort : bool
        Undo the teaching camera's lens on the detected corners, as the sensor does on
        the measured ones (no effect without a lens).

    Returns
    -------
    times, images : numpy.ndarray
        (K,) from 0 and (K, N, 2): the detected corners, fitted by a local cubic over
        :data:`SMOOTHING_WINDOW` frames (:func:`smooth_desired`).

    Raises
    ------
    ConfigError
        No planar patch, a frame rate that is not positive.
    VideoIOError
        The video cannot be read.
    FeatureLostError
        A frame does not show the target (the message names the frame).
    """
    if patch is None:
        raise ConfigError("a desired video shows a planar patch of feature points; this "
                          "scenario's features are not one")
    if isinstance(path, FilmedTeaching):  # filmed in memory
        return path.times.copy(), _measure(path.frames(), path.name, _detector(rig, patch),
                                           len(path.times), undistort)
    return measure_video(path, _detector(rig, patch), fps, undistort)


def measure_video(path: str | Path, detector, fps: float | None = None,
                  undistort: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The features ``detector`` measures in each frame of a video, at its frame rate.

    Parameters
    ----------
    path : path
        A video file or a folder of PNG frames.
    detector : CornerDetector
        Any object with ``detect(frame) -> (N, 2)`` pixels.
    fps : float, optional
        The frame rate (default: the file's; 30 for a PNG folder).
    undistort : bool
        Undo the lens of ``detector.camera`` (if it has one) on the detected features.

    Returns
    -------
    times, images : numpy.ndarray
        (K,) from 0 and (K, N, 2), fitted by :func:`smooth_desired`.

    Raises
    ------
    ConfigError, VideoIOError, FeatureLostError
        See :func:`detect_desired_images`.
    """
    from armservo.vision.video import read_video

    path = Path(path)
    if fps is None:
        fps = 30.0
        if path.is_file():
            import cv2

            cap = cv2.VideoCapture(str(path))
            opened = cap.isOpened()
            fps = float(cap.get(cv2.CAP_PROP_FPS)) if opened else 0.0
            cap.release()
            if not opened:
                raise VideoIOError(f"desired video {path}: cannot open it (not a video "
                                   "OpenCV can read)")
            fps = fps if math.isfinite(fps) and fps > 0 else 30.0  # none stored: 30
    if not (math.isfinite(fps) and fps > 0):
        raise ConfigError(f"the desired video's frame rate must be > 0, got {fps}")
    images = _measure(read_video(path), path, detector, None, undistort)
    return np.arange(len(images)) / fps, images


def _measure(frames, name, det, expected: int | None = None, undistort: bool = True
             ) -> np.ndarray:
    """The corners detected in each frame (undistorted through the camera's lens, if
    any), fitted by a local cubic (K, N, 2)."""
    from armservo.vision.errors import FeatureLostError

    camera = getattr(det, "camera", None)
    lens = getattr(camera, "lens", None) if undistort else None
    images = []
    for k, frame in enumerate(frames):
        try:
            uv = det.detect(frame)
            images.append(uv if lens is None else lens.undistort(uv, camera.A))
        except FeatureLostError as err:
            raise FeatureLostError(f"desired video {name}, frame {k}: {err}") from err
    if not images:
        raise VideoIOError(f"desired video {name}: no frames")
    if expected is not None and len(images) != expected:
        raise VideoIOError(f"desired video {name}: {len(images)} frames decoded of "
                           f"{expected}")
    return smooth_desired(np.array(images), SMOOTHING_WINDOW)
