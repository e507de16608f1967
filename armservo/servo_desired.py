"""The desired images a :class:`~armservo.servo.Servo` regulates or tracks to: pixels, an
``.npz``, a video or a folder of frames, read and checked, with the rows that are
vanishing points (Chapters 6 and 7)."""

from __future__ import annotations

import numbers
from pathlib import Path

import numpy as np

from armservo.errors import ConfigError, DegenerateFeaturesError, InvalidMeasurementError
from armservo.servo_laws import VANISHING_LAWS

__all__ = ["VIDEO_SUFFIXES", "check_general_position", "check_regulation",
           "measured_pixels", "read_desired", "vanishing_count"]

VIDEO_SUFFIXES = (".avi", ".mp4", ".mkv", ".mov", ".webm")
"""The files a desired video may be (else a folder of PNG frames)."""


def vanishing_count(law: str, m) -> int:
    """M, checked: at least 4 for Chapters 6 and 7, none for the other laws.

    Raises
    ------
    ConfigError
        Otherwise.
    """
    if isinstance(m, bool) or not isinstance(m, numbers.Integral) or m < 0:
        raise ConfigError(f"vanishing_points must be an integer >= 0, got {m!r}")
    if law in VANISHING_LAWS and m < 4:
        raise ConfigError(f"law {law!r} needs vanishing_points >= 4 (the last rows of each "
                          f"image; its rotation comes from them), got {m}")
    if law not in VANISHING_LAWS and m:
        raise ConfigError(f"law {law!r} uses no vanishing points (only "
                          f"{', '.join(VANISHING_LAWS)} do), got vanishing_points={m}")
    return int(m)


def check_regulation(law: str, n_images: int, reference, normal, views) -> None:
    """Chapters 6 and 7 regulate to one desired image, their own reference.

    Raises
    ------
    ConfigError
        A desired sequence, or a ``reference``, ``normal`` or ``views`` they do not use.
    """
    if n_images != 1:
        raise ConfigError(f"law {law!r} regulates to one desired image, got a sequence of "
                          f"{n_images}")
    tracking = "Hu's tracking laws (hu, camera-to-hand, daisy-chain, catadioptric)"
    for name, value in (("reference", reference), ("normal", normal)):
        if value is not None:
            raise ConfigError(f"{name}= is for {tracking}; law {law!r} regulates to its one "
                              f"desired image and does not use it")
    if len(views):
        raise ConfigError(f"views= is for {tracking}; law {law!r} regulates to its one "
                          f"desired image and does not use it")


def read_desired(desired, times, detector=None, vanishing: int = 0, name: str = "desired"
             ) -> tuple[np.ndarray, np.ndarray]:
    """``(times, images)`` of a desired image or sequence (see :class:`Servo`);
    ``vanishing`` of each image's rows are vanishing points; ``name``: the argument's, in
    the errors."""
    if isinstance(desired, str | Path):
        path = Path(desired)
        if not path.exists():
            raise ConfigError(f"{name}: no such file or folder {str(desired)!r}")
        if path.suffix != ".npz":
            if not (path.is_dir() or path.suffix.lower() in VIDEO_SUFFIXES):
                raise ConfigError(f"{name} {path}: not pixels, an .npz, a video file "
                                  f"({', '.join(VIDEO_SUFFIXES)}) or a folder of PNG frames")
            return _desired_video(path, detector)
        try:
            with np.load(path) as f:
                if "images" not in f:
                    raise ConfigError(f"{path}: no 'images' array")
                desired, times = f["images"], f["times"] if "times" in f else times
        except (OSError, ValueError) as err:  # not a readable .npz of numbers
            raise ConfigError(f"{name} {path}: not a readable .npz of numbers: {err}") \
                from None
    try:
        images = np.array(desired, dtype=float)
    except (TypeError, ValueError):
        raise InvalidMeasurementError(f"{name} must be numbers: (N, 2) or (K, N, 2) pixels")\
            from None
    if images.ndim == 2:
        images = images[None]
    if images.ndim != 3 or images.shape[2] != 2 or images.shape[1] - vanishing < 4 \
            or not np.isfinite(images).all():
        rows = "N" if not vanishing else f"N + {vanishing}"
        bad = "" if images.ndim != 3 or np.isfinite(images).all() else \
            f" with NaN/inf in image {int(np.flatnonzero(~np.isfinite(images).all((1, 2)))[0])}"
        raise InvalidMeasurementError(
            f"{name} must be ({rows}, 2) or (K, {rows}, 2) finite pixels of N >= 4 "
            f"features, got shape {images.shape}{bad}")
    if times is None:
        if len(images) != 1:
            raise InvalidMeasurementError("a desired sequence needs its times")
        t = np.zeros(1)
    else:
        t = np.array(times, dtype=float).reshape(-1)
        if t.shape != (len(images),) or not np.isfinite(t).all() or np.any(np.diff(t) <= 0):
            raise InvalidMeasurementError(
                f"times must be {len(images)} increasing finite numbers, got {times!r}")
    return t, images


def check_general_position(images: np.ndarray, n: int, name: str = "desired") -> None:
    """Each image's ``n`` features in general position: 4 of them with no 3 collinear,
    none coincident (a law's homography, or its interaction matrix, needs that).

    Raises
    ------
    DegenerateFeaturesError
        Coincident or collinear features in an image (named, with its index).
    """
    from armservo import status as st
    from armservo.geometry.homography.estimation import check_features, features_status

    for k, p in enumerate(images):
        if features_status(np.ascontiguousarray(p[:n]))[0] == st.OK:
            continue
        try:  # the message: which points
            check_features(p[:n], name if len(images) == 1 else f"{name}[{k}]")
        except DegenerateFeaturesError as err:
            raise DegenerateFeaturesError(f"{err}: the law cannot servo to it") from None


def measured_pixels(pixels, n_rows: int, detector=None) -> np.ndarray:
    """A step's measurement as ``(n_rows, 2)`` floats: pixels, or a ``uint8`` frame the
    ``detector`` measures.

    Raises
    ------
    ConfigError
        A frame, and no detector.
    InvalidMeasurementError
        Not numbers, the wrong shape, NaN or inf.
    FeatureLostError
        The detector did not see every feature.
    """
    if isinstance(pixels, np.ndarray) and pixels.dtype == np.uint8:  # a frame
        if detector is None:
            raise ConfigError("step was given a frame: the Servo needs a detector=")
        pixels = detector.detect(pixels)  # FeatureLostError if not all seen
    try:
        p = np.array(pixels, dtype=float)
    except (TypeError, ValueError):
        raise InvalidMeasurementError(f"pixels must be ({n_rows}, 2) numbers") from None
    if p.shape != (n_rows, 2) or not np.isfinite(p).all():
        raise InvalidMeasurementError(
            f"pixels must be ({n_rows}, 2) finite numbers, got shape "
            f"{p.shape}" + ("" if p.shape != (n_rows, 2) else " with NaN/inf"))
    return p


def _desired_video(path: Path, detector) -> tuple[np.ndarray, np.ndarray]:
    """The desired images measured in a video's frames (at its rate, from t = 0)."""
    from armservo.input_files import check_desired_video
    from armservo.scenarios.desired_video import measure_video

    if detector is None:
        raise ConfigError(f"desired video {path}: the Servo needs a detector= to measure it")
    check_desired_video(path)
    return measure_video(path, detector, undistort=False)  # the Servo undistorts
