"""Frames to video files and back, and the human-facing overlay.

Containers and codecs (written with PyAV, the ``av`` package):

- ``.avi`` / ``.mkv``: FFV1, lossless (grey frames come back bit-exact): the format of a
  video that is measured again, e.g. the desired video;
- ``.mp4``: H.264 (``libx264``, ``yuv420p``, even sizes: an odd last row or column is
  repeated), lossy and small, played by browsers and notebooks: for people
  (``camera.mp4``);
- a path without a suffix: a folder of numbered PNG frames, lossless, always available.

The stored frame rate is the one asked for, as an exact fraction (30 -> 30/1). A video
file is written to ``<name>.partial`` beside it and renamed into place by
:meth:`VideoWriter.close`: a process killed while writing leaves no half file under the
final name. Without PyAV (or if its codec cannot be opened) a lossless video falls back
to PNG frames and an ``.mp4`` to OpenCV's MPEG-4 part 2; :attr:`VideoWriter.path` says
where the frames went.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from pathlib import Path

import cv2
import numpy as np

from armservo.errors import InvalidMeasurementError
from armservo.vision.codec import (
    CODECS,
    FORMATS,
    PARTIAL_SUFFIX,
    av_close,
    av_open,
    av_write,
    decode_video,
    encode_video,
    write_bytes_atomic,
)
from armservo.vision.errors import VideoIOError

__all__ = ["VideoWriter", "write_video", "read_video", "encode_video", "decode_video",
           "write_bytes_atomic", "overlay", "MEASURED_BGR", "DESIRED_BGR", "PARTIAL_SUFFIX"]

MEASURED_BGR = (60, 220, 60)
"""Colour of the measured (detected) features in :func:`overlay`: green."""

DESIRED_BGR = (40, 40, 230)
"""Colour of the desired features in :func:`overlay`: red."""

_FRAME = "frame_{:06d}.png"


class VideoWriter:
    """Frames written one by one to a video file or a PNG folder (a context manager).

    Parameters
    ----------
    path : str or Path
        ``.avi`` / ``.mkv`` (FFV1, lossless), ``.mp4`` (H.264, lossy) or a folder (PNG).
    fps : float
        Frame rate stored in the file (as an exact fraction).
    codec : str, optional
        An FFmpeg encoder name (``ffv1``, ``libx264``, ``mjpeg``, ...) overriding the
        suffix's default.

    Attributes
    ----------
    path : Path
        Where the frames go: the final name once closed (after a fallback, not the path
        asked for); ``<name>.partial`` while a file is written.
    count : int
        Frames written.

    Raises
    ------
    VideoIOError
        The file or folder cannot be created, or a frame differs in size from the first.
    """

    def __init__(self, path, fps: float = 30.0, codec: str | None = None):
        self.requested = Path(path)
        try:
            self.fps = float(fps)
        except (TypeError, ValueError) as exc:
            raise VideoIOError(f"video: fps must be a number, got {fps!r}") from exc
        if not 0.0 < self.fps <= 1000.0:
            raise VideoIOError(f"video: fps must lie in (0, 1000], got {fps!r}")
        suffix = self.requested.suffix.lower()
        if suffix and suffix not in CODECS:
            raise VideoIOError(f"video: unknown container {suffix!r} (use .avi, .mkv, .mp4 or "
                               f"a folder)")
        if codec is not None and not (isinstance(codec, str) and codec.isidentifier()):
            raise VideoIOError(f"video: a codec is an FFmpeg encoder name, got {codec!r}")
        self.codec = codec if codec is not None else CODECS.get(suffix)
        self.path = self.requested
        self.count = 0
        self._av = None  # (container, stream) of PyAV
        self._cv: cv2.VideoWriter | None = None  # the fallback without PyAV
        self._partial: Path | None = None
        self._shape: tuple | None = None

    def _open(self, frame: np.ndarray) -> None:
        if self.codec is None:
            self._open_folder(self.requested)
            return
        try:
            self.requested.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise VideoIOError(f"video: cannot create {self.requested.parent}: {exc}") from exc
        partial = self._open_av(frame) or self._open_cv(frame)
        if partial is not None:
            self._partial = self.path = partial
            return
        self._open_folder(self.requested.with_suffix(""))

    def _open_av(self, frame: np.ndarray) -> Path | None:
        try:
            import av
        except ImportError:
            return None
        partial = self.requested.with_name(self.requested.name + PARTIAL_SUFFIX)
        try:
            self._av = av_open(str(partial), FORMATS[self.requested.suffix.lower()],
                                self.codec, self.fps, frame)
        except av.FFmpegError:  # no such encoder here: the fallbacks
            partial.unlink(missing_ok=True)
            return None
        return partial

    def _open_cv(self, frame: np.ndarray) -> Path | None:
        h, w = frame.shape[:2]
        fourcc = {"ffv1": "FFV1", "libx264": "mp4v"}.get(self.codec)
        if fourcc is None:
            return None
        # OpenCV picks the container from the name: "<stem>.partial<suffix>"
        partial = self.requested.with_name(f"{self.requested.stem}{PARTIAL_SUFFIX}"
                                           f"{self.requested.suffix}")
        wr = cv2.VideoWriter(str(partial), cv2.VideoWriter_fourcc(*fourcc), self.fps, (w, h),
                             frame.ndim == 3)
        if not wr.isOpened():
            wr.release()
            return None
        self._cv = wr
        return partial

    def _open_folder(self, folder: Path) -> None:
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise VideoIOError(f"video: cannot create the frame folder {folder}: {exc}") from exc
        self.path = folder

    def write(self, frame) -> None:
        """Append a frame: ``uint8``, grey ``(h, w)`` or BGR ``(h, w, 3)``.

        Raises
        ------
        VideoIOError
            A frame of another size or kind than the first, or a failed write.
        InvalidMeasurementError
            Not a ``uint8`` image.
        """
        img = np.asarray(frame)
        if img.dtype != np.uint8 or not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)):
            raise InvalidMeasurementError(f"video: frames must be uint8 grey or BGR images, "
                                          f"got {img.dtype} of shape {img.shape}")
        if self._shape is None:
            self._open(img)
            self._shape = img.shape
        elif img.shape != self._shape:
            raise VideoIOError(f"video: frame {self.count} has shape {img.shape}, the first "
                               f"{self._shape}")
        if self._av is not None:
            self._encode(img)
        elif self._cv is not None:
            self._cv.write(np.ascontiguousarray(img))
        elif not cv2.imwrite(str(self.path / _FRAME.format(self.count)), img):
            raise VideoIOError(f"video: cannot write a frame in {self.path}")
        self.count += 1

    def _encode(self, img: np.ndarray) -> None:
        av_write(self._av, img, self.count, self.path)

    def close(self) -> None:
        """Finish the file and rename it into place (idempotent).

        Raises
        ------
        VideoIOError
            The file cannot be finished or renamed (it stays ``<name>.partial``).
        """
        try:
            if self._av is not None:
                handle, self._av = self._av, None
                av_close(handle)
            elif self._cv is not None:
                self._cv.release()
                self._cv = None
            else:
                return
        except Exception as exc:
            raise VideoIOError(f"video: cannot finish {self.path}: {exc}") from exc
        if self._partial is not None:
            try:
                os.replace(self._partial, self.requested)
            except OSError as exc:
                raise VideoIOError(f"video: cannot rename {self._partial} to "
                                   f"{self.requested.name}: {exc}") from exc
            self.path, self._partial = self.requested, None

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_video(path, frames: Iterable, fps: float = 30.0, codec: str | None = None) -> Path:
    """Write frames (see :class:`VideoWriter`); returns where they went.

    Raises
    ------
    VideoIOError
        Nothing to write, or the writer fails.
    """
    with VideoWriter(path, fps, codec) as w:
        for f in frames:
            w.write(f)
    if w.count == 0:
        raise VideoIOError(f"video: no frames to write to {path}")
    return w.path


def read_video(path, gray: bool = True) -> Iterator[np.ndarray]:
    """The frames of a video file or of a PNG folder, in order (an iterator).

    Parameters
    ----------
    path : str or Path
    gray : bool
        Grey ``(h, w)`` frames (a grey video read as BGR has three equal channels, so
        this is exact), else BGR.

    Raises
    ------
    VideoIOError
        No such file or folder, or one that cannot be opened (at the call); a frame that
        cannot be decoded, or none at all (while iterating).
    """
    path = Path(path)
    if path.is_dir():
        files = sorted(path.glob("frame_*.png"))
        if not files:
            raise VideoIOError(f"video: no frame_*.png in {path}")
        return _read_folder(files, gray)
    if not path.is_file():
        raise VideoIOError(f"video: no such file {path}")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        cap.release()
        raise VideoIOError(f"video: cannot open {path}")
    return _read_capture(cap, path, gray)


def _read_folder(files: list[Path], gray: bool) -> Iterator[np.ndarray]:
    for f in files:
        img = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE if gray else cv2.IMREAD_COLOR)
        if img is None:
            raise VideoIOError(f"video: cannot read {f}")
        yield img


def _read_capture(cap: cv2.VideoCapture, path: Path, gray: bool) -> Iterator[np.ndarray]:
    try:
        n = 0
        while True:
            ok, img = cap.read()
            if not ok:
                break
            n += 1
            yield cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if gray and img.ndim == 3 else img
        if n == 0:
            raise VideoIOError(f"video: no frame decoded from {path}")
    finally:
        cap.release()


def _marks(uv) -> np.ndarray | None:
    if uv is None:
        return None
    a = np.asarray(uv, dtype=float)
    if a.ndim != 2 or a.shape[1] != 2:
        raise InvalidMeasurementError(f"overlay: expected (N, 2) pixels, got shape {a.shape}")
    return a


def overlay(frame, measured=None, desired=None, *, text: str | None = None,
            scale: float = 1.0) -> np.ndarray:
    """A BGR copy of a frame with the measured (green circles, numbered) and desired (red
    crosses) features, a line from each measured point to its desired one, and a caption.

    Parameters
    ----------
    frame : numpy.ndarray
        ``uint8`` grey or BGR.
    measured, desired : array_like (N, 2), optional
        Pixels; non-finite rows (a lost point) are skipped.
    text : str, optional
        A caption in the top-left corner.
    scale : float
        Size of the marks (1: for a 640x480 frame).

    Raises
    ------
    InvalidMeasurementError
        Not a ``uint8`` image, or pixels of a wrong shape.
    """
    img = np.asarray(frame)
    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise InvalidMeasurementError(f"overlay: expected a uint8 image, got {img.dtype} of "
                                      f"shape {img.shape}")
    out = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img.copy()
    m, d = _marks(measured), _marks(desired)
    sh = 4  # fixed-point bits: sub-pixel positions
    f = float(1 << sh)
    r = max(2, round(6 * scale))
    th = max(1, round(scale))

    def pt(p):
        return int(round(p[0] * f)), int(round(p[1] * f))

    if m is not None and d is not None and len(m) == len(d):
        for p, q in zip(m, d, strict=True):
            if np.all(np.isfinite(p)) and np.all(np.isfinite(q)):
                cv2.line(out, pt(p), pt(q), (200, 200, 200), th, cv2.LINE_AA, sh)
    if d is not None:
        for q in d:
            if np.all(np.isfinite(q)):
                a, b = pt(q)
                k = int(r * f)
                cv2.line(out, (a - k, b - k), (a + k, b + k), DESIRED_BGR, th, cv2.LINE_AA, sh)
                cv2.line(out, (a - k, b + k), (a + k, b - k), DESIRED_BGR, th, cv2.LINE_AA, sh)
    if m is not None:
        for i, p in enumerate(m):
            if np.all(np.isfinite(p)):
                cv2.circle(out, pt(p), int(r * f), MEASURED_BGR, th, cv2.LINE_AA, sh)
                cv2.putText(out, str(i + 1), (int(p[0] + r + 2), int(p[1] - r - 2)),
                            cv2.FONT_HERSHEY_SIMPLEX, 0.45 * scale, MEASURED_BGR, th,
                            cv2.LINE_AA)
    if text:  # white on a dark outline: legible on any background
        org = (8, int(20 * scale))
        cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.5 * scale, (0, 0, 0), th + 2,
                    cv2.LINE_AA)
        cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.5 * scale, (255, 255, 255), th,
                    cv2.LINE_AA)
    return out
