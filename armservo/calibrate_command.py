"""``armservo calibrate``: the ``[camera]`` block of a robot config from a filmed board.

::

    armservo calibrate board.mp4 --board chessboard:9x6:0.025 --out camera.toml
    armservo calibrate shots/ --board charuco:7x5:0.04:0.03 --json
    armservo calibrate img1.png img2.png ... --board chessboard:9x6:0.025

``SOURCE`` is a video file, a folder of images (``.png``/``.jpg``, sorted by name) or
several image files. The block goes to ``--out`` (never over an existing file without
``--overwrite``; written to a temporary file and renamed into place) or to stdout;
``--json`` prints a JSON summary on stdout instead of the block. The RMS reprojection
error and the views used always go to stderr. Errors are raised as typed
:class:`~armservo.errors.ArmservoError` subclasses (the main CLI prints them and exits 2).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

from armservo.errors import OutputError

__all__ = ["add_calibrate_parser", "IMAGE_SUFFIXES"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
"""The image files a SOURCE folder (or list) may hold."""


def add_calibrate_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``calibrate`` subcommand.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        What ``ArgumentParser.add_subparsers()`` returned.

    Returns
    -------
    argparse.ArgumentParser
        The subcommand's parser (its ``func`` default is the command: ``func(args) -> int``).
    """
    p = subparsers.add_parser(
        "calibrate", help="calibrate a camera from a filmed board: the [camera] block",
        description="Calibrate a camera (OpenCV) from a video or images of a printed "
                    "chessboard or ChArUco board, and print the [camera] block of an armservo "
                    "robot config (intrinsics and lens distortion).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="board specs:\n  chessboard:COLSxROWS:SQUARE (inner corners, m)\n  "
               "charuco:COLSxROWS:SQUARE:MARKER[:DICT] (squares, m; default DICT_4X4_50)")
    p.add_argument("source", nargs="+", metavar="SOURCE",
                   help="a video file, a folder of images (png/jpg, sorted by name) or "
                        "several image files")
    p.add_argument("--board", required=True, metavar="SPEC",
                   help="the board, e.g. chessboard:9x6:0.025 or charuco:7x5:0.04:0.03")
    p.add_argument("--out", metavar="FILE", default=None,
                   help="write the [camera] block to FILE (default: stdout)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument("--json", action="store_true",
                   help="print a JSON summary (fx, fy, cx, cy, distortion, rms_px, views) on "
                        "stdout instead of the block")
    p.set_defaults(func=_cmd_calibrate)
    return p


def _cmd_calibrate(args: argparse.Namespace) -> int:
    """Run ``armservo calibrate``; 0 on success (errors are raised, typed)."""
    from armservo.vision.calibration import Board, calibrate  # OpenCV: only here

    # everything is checked before anything is read or written
    board = Board.parse(args.board)
    out = None if args.out is None else _check_out(Path(args.out), args.overwrite)
    frames = _frames(args.source)
    result = calibrate(frames, board)
    print(f"calibrate: RMS reprojection error {result.rms_px:.4f} px, board found in "
          f"{result.views_used} of {result.views_total} frames", file=sys.stderr)
    block = result.camera_block()
    if out is not None:
        _check_out(out, args.overwrite)  # again: it may have appeared meanwhile
        _write_atomic(out, block)
        print(f"calibrate: wrote {out}", file=sys.stderr)
    if args.json:
        print(json.dumps(result.summary(), indent=2))
    elif out is None:
        sys.stdout.write(block)
    return 0


def _check_out(out: Path, overwrite: bool) -> Path:
    if out.is_dir():
        raise OutputError(f"calibrate: --out {out} is a folder, not a file")
    if out.exists() and not overwrite:
        raise OutputError(f"calibrate: --out {out} exists; it is kept (pass --overwrite to "
                          f"replace it)")
    if not out.parent.is_dir():
        raise OutputError(f"calibrate: --out {out}: no folder {out.parent}")
    return out


def _write_atomic(out: Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``out`` and rename it into place."""
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, out)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise OutputError(f"calibrate: cannot write {out}: {exc}; nothing written") from exc


def _frames(sources: list[str]) -> Iterator:
    """The frames of the SOURCE arguments (checked now, read lazily)."""
    from armservo.vision.errors import VideoIOError
    from armservo.vision.video import read_video

    paths = [Path(s) for s in sources]
    for p in paths:
        if not p.exists():
            raise VideoIOError(f"calibrate: no such file or folder {p}")
    if len(paths) == 1 and paths[0].is_dir():
        files = sorted(f for f in paths[0].iterdir()
                       if f.is_file() and f.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise VideoIOError(f"calibrate: no images ({', '.join(IMAGE_SUFFIXES)}) in "
                               f"{paths[0]}")
        return _read_images(files)
    if len(paths) == 1 and paths[0].suffix.lower() not in IMAGE_SUFFIXES:
        return read_video(paths[0], gray=True)
    for p in paths:
        if p.is_dir() or p.suffix.lower() not in IMAGE_SUFFIXES:
            raise VideoIOError(f"calibrate: {p} is not an image file ({', '.join(IMAGE_SUFFIXES)}"
                               f"); give one video, one folder or several images")
    return _read_images(paths)


def _read_images(files: list[Path]) -> Iterator:
    import cv2

    from armservo.vision.errors import VideoIOError

    for f in files:
        img = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise VideoIOError(f"calibrate: cannot read the image {f}")
        yield img
