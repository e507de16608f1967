"""Camera sources: frames from a device, a stream or a file, with timestamps.

``open_source(spec)`` takes the ``--camera`` forms:

- ``file:clip.mp4`` (or a folder of ``frame_*.png``): played at its own frame rate on
  the loop's clock: frame ``k`` is exposed at ``k / fps`` s after the first poll;
- ``opencv:0`` (a device index), ``opencv:/dev/video2`` (a device path), ``rtsp://...``,
  ``http://...``: OpenCV's ``VideoCapture``, read by a thread as fast as the device
  delivers; each frame is stamped on arrival (``time.monotonic``).

``poll(t)`` hands the newest frame not yet delivered, or None. A frame overtaken by a
newer one before it was polled is *dropped*; a frame older than one frame period when it
is delivered is *late*. Both are counted (:meth:`stats`). A source that ends (the file's
last frame, a device that fails) sets :attr:`ended`; one that stalls just stops
delivering, and the servo's watchdog stops the arm.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from armservo.errors import ConfigError
from armservo.vision.errors import VideoIOError

__all__ = ["Frame", "FileSource", "CaptureSource", "open_source", "SOURCE_FORMS"]

SOURCE_FORMS = ("file:PATH (a video file or a folder of frame_*.png, at its own rate)",
                "opencv:INDEX or opencv:/dev/videoN (a camera device)",
                "rtsp://... or http://... (a network stream)")
"""The ``--camera`` forms, for messages and help."""


@dataclass(frozen=True)
class Frame:
    """One camera frame.

    Attributes
    ----------
    image : numpy.ndarray
        Grey ``uint8`` (h, w).
    t : float
        Exposure time, s, on the source's clock (from its first frame).
    index : int
        The frame's number in the source, from 0.
    """

    image: np.ndarray
    t: float
    index: int


class _Counts:
    """The frames read, delivered, dropped and late of a source."""

    def __init__(self) -> None:
        self.read = self.delivered = self.dropped = self.late = 0
        self.max_age = 0.0

    def deliver(self, age: float, period: float | None) -> None:
        self.delivered += 1
        self.max_age = max(self.max_age, age)
        if period is not None and age > period:
            self.late += 1


class FileSource:
    """A video file (or PNG folder) played at its own frame rate on the loop's clock.

    Parameters
    ----------
    path : path
    fps : float, optional
        The frame rate (default the file's; 30 for a PNG folder).

    Raises
    ------
    VideoIOError
        No such file, or one OpenCV cannot open.
    ConfigError
        A frame rate that is not a finite number > 0.
    """

    live = False

    def __init__(self, path, fps: float | None = None):
        from armservo.vision.video import read_video

        self.path = Path(path)
        try:
            self._frames = read_video(self.path)  # VideoIOError now if it cannot be opened
        except VideoIOError as err:
            raise VideoIOError(f"camera file:{self.path}: {err}") from None
        if fps is None:
            fps = _file_fps(self.path)
        if not (isinstance(fps, int | float) and math.isfinite(fps) and fps > 0):
            raise ConfigError(f"camera {self.path}: the frame rate must be > 0, got {fps!r}")
        self.fps = float(fps)
        self.spec = f"file:{self.path}"
        self.ended = False
        self._t0: float | None = None
        self._next: Frame | None = None
        self._k = 0
        self.counts = _Counts()

    def _read(self) -> Frame | None:
        try:
            img = next(self._frames)
        except StopIteration:
            self.ended = True
            return None
        f = Frame(_grey(img, self.spec), self._k / self.fps, self._k)
        self._k += 1
        self.counts.read += 1
        return f

    def poll(self, t: float) -> Frame | None:
        """The newest frame exposed by ``t`` (the loop's clock) and not yet delivered.

        Raises
        ------
        VideoIOError
            A frame cannot be decoded.
        """
        if self._t0 is None:
            self._t0 = float(t)
        now = float(t) - self._t0
        out = None
        while not self.ended:
            if self._next is None:
                self._next = self._read()
                if self._next is None:
                    break
            if self._next.t > now + 1e-9:
                break
            if out is not None:
                self.counts.dropped += 1  # overtaken: the loop is slower than the file
            out, self._next = self._next, None
        if out is not None:
            self.counts.deliver(now - out.t, 1.0 / self.fps)
        return out

    def stats(self) -> dict:
        """``frames_read``, ``frames_delivered``, ``frames_dropped``, ``frames_late`` and
        ``max_frame_age_s``."""
        return _stats(self.counts, self)

    def close(self) -> None:
        """Release the file."""
        close = getattr(self._frames, "close", None)
        if close is not None:
            close()


class CaptureSource:
    """A camera device or a network stream (OpenCV's ``VideoCapture``), read by a
    thread; each frame stamped on arrival.

    Parameters
    ----------
    target : int or str
        A device index, a device path or a stream URL.
    spec : str
        How the user named it (for messages).
    open_timeout : float
        s to wait for the first frame before refusing the source.

    Raises
    ------
    VideoIOError
        The device or stream cannot be opened, or gives no frame within ``open_timeout``.
    """

    live = True

    def __init__(self, target, spec: str, open_timeout: float = 5.0):
        import cv2

        self.spec = spec
        with _quiet_opencv(cv2):  # its own warnings of a missing device: ours says it
            self._cap = cv2.VideoCapture(target)
        if not self._cap.isOpened():
            self._cap.release()
            raise VideoIOError(f"camera {spec}: cannot open it (no such device or stream, "
                               "or it is busy)")
        fps = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.fps = fps if math.isfinite(fps) and 0 < fps <= 1000 else None
        self.ended = False
        self.error: str | None = None
        self.counts = _Counts()
        self._lock = threading.Lock()
        self._latest: Frame | None = None
        self._taken = -1
        self._t0: float | None = None
        self._stop = threading.Event()
        self._first = threading.Event()
        self._thread = threading.Thread(target=self._grab, name=f"camera {spec}", daemon=True)
        self._thread.start()
        if not self._first.wait(open_timeout):
            self.close()
            raise VideoIOError(f"camera {spec}: no frame within {open_timeout:g} s")
        if self.ended and self._latest is None:
            self.close()
            raise VideoIOError(f"camera {spec}: {self.error or 'no frame'}")

    def _grab(self) -> None:
        k = 0
        while not self._stop.is_set():
            ok, img = self._cap.read()
            now = time.monotonic()
            if not ok or img is None:
                self.ended, self.error = True, "the source ended or failed"
                self._first.set()
                return
            try:
                grey = _grey(img, self.spec)
            except VideoIOError as err:
                self.ended, self.error = True, str(err)
                self._first.set()
                return
            with self._lock:
                if self._t0 is None:
                    self._t0 = now
                if self._latest is not None and self._latest.index > self._taken:
                    self.counts.dropped += 1  # never polled: overtaken
                self._latest = Frame(grey, now - self._t0, k)
                self.counts.read += 1
            k += 1
            self._first.set()

    def poll(self, t: float) -> Frame | None:
        """The newest frame not yet delivered (``t`` unused: a live source runs on its
        own clock), or None."""
        with self._lock:
            f = self._latest
            if f is None or f.index <= self._taken:
                return None
            self._taken = f.index
            age = time.monotonic() - self._t0 - f.t
        self.counts.deliver(age, None if self.fps is None else 1.0 / self.fps)
        return f

    def stats(self) -> dict:
        """As :meth:`FileSource.stats`."""
        with self._lock:
            return _stats(self.counts, self)

    def close(self) -> None:
        """Stop the thread and release the device."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._cap.release()


def open_source(spec: str, fps: float | None = None) -> FileSource | CaptureSource:
    """The camera source named by ``spec`` (:data:`SOURCE_FORMS`).

    Parameters
    ----------
    spec : str
    fps : float, optional
        A file's playback rate (default its own).

    Raises
    ------
    ConfigError
        An unknown form.
    VideoIOError
        A source that cannot be opened.
    """
    if not isinstance(spec, str) or not spec:
        raise ConfigError(f"--camera: expected one of {list(SOURCE_FORMS)}, got {spec!r}")
    scheme, sep, rest = spec.partition(":")
    if sep and scheme == "file" and rest:
        return FileSource(rest, fps)
    if sep and scheme == "opencv" and rest:
        return CaptureSource(int(rest) if rest.isdigit() else rest, spec)
    if scheme in ("rtsp", "rtsps", "http", "https") and rest.startswith("//"):
        return CaptureSource(spec, spec)
    raise ConfigError(f"--camera {spec!r}: expected one of {list(SOURCE_FORMS)}")


@contextlib.contextmanager
def _quiet_opencv(cv2):
    log = getattr(getattr(cv2, "utils", None), "logging", None)
    if log is None:
        yield
        return
    level = log.getLogLevel()
    log.setLogLevel(log.LOG_LEVEL_ERROR)
    try:
        yield
    finally:
        log.setLogLevel(level)


def _grey(img: np.ndarray, spec: str) -> np.ndarray:
    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise VideoIOError(f"camera {spec}: frames must be 8-bit images, got {img.dtype} "
                           f"of shape {img.shape}")
    if img.ndim == 3:
        import cv2

        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    return img


def _file_fps(path: Path) -> float:
    if not path.is_file():
        return 30.0
    import cv2

    cap = cv2.VideoCapture(str(path))
    fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
    cap.release()
    return fps if math.isfinite(fps) and fps > 0 else 30.0


def _stats(c: _Counts, source) -> dict:
    return {"camera": source.spec, "camera_fps": source.fps, "frames_read": c.read,
            "frames_delivered": c.delivered, "frames_dropped": c.dropped,
            "frames_late": c.late, "max_frame_age_s": c.max_age}
