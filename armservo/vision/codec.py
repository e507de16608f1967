"""PyAV (``av``) encoding for :mod:`armservo.vision.video`: streams, frames, and videos
encoded and decoded in memory."""

from __future__ import annotations

import io
import os
from collections.abc import Iterable, Iterator
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np

from armservo.errors import InvalidMeasurementError
from armservo.vision.errors import VideoIOError

__all__ = ["encode_video", "decode_video", "write_bytes_atomic", "PARTIAL_SUFFIX"]

PARTIAL_SUFFIX = ".partial"
"""Appended to a video's name while it is written."""

CODECS = {".avi": "ffv1", ".mkv": "ffv1", ".mp4": "libx264"}
FORMATS = {".avi": "avi", ".mkv": "matroska", ".mp4": "mp4"}
_H264_OPTIONS = {"crf": "20", "preset": "veryfast"}


def rate(fps: float) -> Fraction:
    """The frame rate as a fraction: 30 -> 30/1, 30000/1001 kept exactly."""
    return Fraction(fps).limit_denominator(1001)


def av_open(target, fmt: str, codec: str, fps: float, frame: np.ndarray):
    """A PyAV container and video stream for frames like ``frame`` (H.264: ``yuv420p``
    at even sizes; FFV1: ``gray`` or ``bgr0``, lossless)."""
    import av

    h, w = frame.shape[:2]
    try:
        out = av.open(target, "w", format=fmt)
    except OSError as exc:
        raise VideoIOError(f"video: cannot create {target}: {exc}") from exc
    try:
        st = out.add_stream(codec, rate=rate(fps))
        if codec == "ffv1":
            st.pix_fmt, st.width, st.height = ("gray" if frame.ndim == 2 else "bgr0"), w, h
        else:
            st.pix_fmt, st.width, st.height = "yuv420p", w + w % 2, h + h % 2
            if codec == "libx264":
                st.options = dict(_H264_OPTIONS)
        st.codec_context.time_base = 1 / rate(fps)
        st.codec_context.open()
    except BaseException:
        out.close()
        raise
    return out, st


def av_write(handle, img: np.ndarray, index: int, where) -> None:
    import av

    out, st = handle
    h, w = img.shape[:2]
    if (st.width, st.height) != (w, h):  # even sizes: repeat the last row or column
        img = cv2.copyMakeBorder(img, 0, st.height - h, 0, st.width - w, cv2.BORDER_REPLICATE)
    vf = av.VideoFrame.from_ndarray(np.ascontiguousarray(img),
                                    format="gray" if img.ndim == 2 else "bgr24")
    vf.pts = index
    try:
        for packet in st.encode(vf):
            out.mux(packet)
    except (av.FFmpegError, OSError) as exc:
        raise VideoIOError(f"video: cannot write frame {index} to {where}: {exc}") from exc


def av_close(handle) -> None:
    out, st = handle
    try:
        for packet in st.encode(None):
            out.mux(packet)
    finally:
        out.close()


def encode_video(frames: Iterable, fps: float = 30.0, suffix: str = ".avi") -> bytes:
    """Frames encoded in memory: the bytes of a video file (``.avi``: FFV1, lossless).

    Raises
    ------
    VideoIOError
        No frames, frames of different sizes, PyAV missing, or the encoder fails.
    InvalidMeasurementError
        A frame that is not a ``uint8`` grey or BGR image.
    """
    try:
        import av
    except ImportError as exc:
        raise VideoIOError("video: encoding in memory needs PyAV (pip install av)") from exc
    if suffix not in CODECS:
        raise VideoIOError(f"video: unknown container {suffix!r}")
    buf, handle, shape, n = io.BytesIO(), None, None, 0
    try:
        for f in frames:
            img = np.asarray(f)
            if img.dtype != np.uint8 or not (img.ndim == 2 or (img.ndim == 3
                                                               and img.shape[2] == 3)):
                raise InvalidMeasurementError(f"video: frames must be uint8 grey or BGR "
                                              f"images, got {img.dtype} of shape {img.shape}")
            if handle is None:
                handle, shape = av_open(buf, FORMATS[suffix], CODECS[suffix], fps, img), \
                    img.shape
            elif img.shape != shape:
                raise VideoIOError(f"video: frame {n} has shape {img.shape}, the first {shape}")
            av_write(handle, img, n, "memory")
            n += 1
        if handle is None:
            raise VideoIOError("video: no frames to encode")
        h, handle = handle, None
        av_close(h)
    except av.FFmpegError as exc:
        raise VideoIOError(f"video: cannot encode: {exc}") from exc
    finally:
        if handle is not None:
            handle[0].close()
    return buf.getvalue()


def write_bytes_atomic(path, data: bytes) -> Path:
    """Write an encoded video (:func:`encode_video`) through ``<name>.partial``, then
    rename it into place.

    Raises
    ------
    VideoIOError
        It cannot be written (nothing is left under the final name).
    """
    path = Path(path)
    tmp = path.with_name(path.name + PARTIAL_SUFFIX)
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise VideoIOError(f"video: cannot write {path}: {exc}") from exc
    return path


def decode_video(data: bytes, gray: bool = True) -> Iterator[np.ndarray]:
    """The frames of a video file held in memory (:func:`encode_video`), in order.

    Raises
    ------
    VideoIOError
        The bytes are not a video PyAV can decode (while iterating).
    """
    import av

    try:
        with av.open(io.BytesIO(data), "r") as c:
            for frame in c.decode(video=0):
                yield frame.to_ndarray(format="gray" if gray else "bgr24")
    except av.FFmpegError as exc:
        raise VideoIOError(f"video: cannot decode the video in memory: {exc}") from exc


