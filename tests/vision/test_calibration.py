"""Camera calibration (``armservo.vision.calibration``, ``armservo calibrate``).

Synthetic views of a board, rendered by a camera of known intrinsics and lens, are
calibrated back: the recovered intrinsics are compared with the true ones.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from armservo.calibrate_command import add_calibrate_parser
from armservo.errors import ArmservoError, ConfigError, InvalidMeasurementError, OutputError
from armservo.geometry.camera.lens import Lens
from armservo.robot import load_robot_config
from armservo.vision.calibration import Board, calibrate, detect_board, render_board
from armservo.vision.errors import VideoIOError
from armservo.vision.video import write_video

A_TRUE = np.array([[800.0, 0.0, 322.0], [0.0, 780.0, 238.0], [0.0, 0.0, 1.0]])
RES = (640, 480)
LENS = Lens((-0.25, 0.08, 0.001, -0.0005, 0.0))
CHESS = "chessboard:9x6:0.025"
CHARUCO = "charuco:7x5:0.04:0.03"
UR5 = Path(__file__).resolve().parents[2] / "robots" / "ur5.toml"
SUBPIX = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-5)


def _rot(axis, angle: float) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(axis, float) * angle)[0]


def _pose(board: Board, d: float, tilt_x: float, tilt_y: float, roll: float,
          off_x: float, off_y: float) -> np.ndarray:
    """Board centre at (off_x, off_y, d) in the camera frame, tilted (deg) about it."""
    x0, y0, nx, ny = board._squares_extent()
    c = np.array([x0 + nx * board.square / 2, y0 + ny * board.square / 2, 0.0])
    R = _rot([0, 0, 1], roll) @ _rot([1, 0, 0], math.radians(tilt_x)) @ _rot(
        [0, 1, 0], math.radians(tilt_y))
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.array([off_x, off_y, d]) - R @ c
    return T


def _corners_px(board: Board, T: np.ndarray, obj=None) -> np.ndarray:
    """The distorted pixels of the board's corners (the truth)."""
    obj = board.object_points() if obj is None else np.asarray(obj, float)
    p = A_TRUE @ (T[:3, :3] @ obj.T + T[:3, 3:4])
    return LENS.distort((p[:2] / p[2]).T, A_TRUE)


def _in_view(board: Board, T: np.ndarray, slack: float) -> bool:
    """Whether the board's outline (with its white margin) lies inside the image."""
    x0, y0, nx, ny = board._squares_extent()
    pad = board.square / 2
    xs = np.linspace(x0 - pad, x0 + nx * board.square + pad, 9)
    ys = np.linspace(y0 - pad, y0 + ny * board.square + pad, 9)
    edge = [(x, y) for x in xs for y in (ys[0], ys[-1])] + [
        (x, y) for y in ys for x in (xs[0], xs[-1])]
    uv = _corners_px(board, T, [(x, y, 0.0) for x, y in edge])
    return bool(np.all(uv >= slack) and np.all(uv[:, 0] <= RES[0] - 1 - slack)
                and np.all(uv[:, 1] <= RES[1] - 1 - slack))


def _views(board: Board, n: int, seed: int, d_range, partial: bool) -> tuple[list, list]:
    """``n`` poses (tilts 15-40 deg, distances in d_range) and their frames; with
    ``partial``, some boards leave the image."""
    rng = np.random.default_rng(seed)
    poses, frames = [], []
    while len(poses) < n:
        d = rng.uniform(*d_range)
        tilt = rng.uniform(15, 40)
        phi = rng.uniform(0, 2 * math.pi)  # the tilt's axis
        tx, ty = tilt * math.cos(phi), tilt * math.sin(phi)
        half_w, half_h = d * RES[0] / 2 / 800, d * RES[1] / 2 / 780
        ox, oy = rng.uniform(-0.45, 0.45) * half_w, rng.uniform(-0.45, 0.45) * half_h
        if partial and len(poses) % 3 == 0:  # pushed off an edge
            ox = math.copysign(0.75 * half_w, ox)
        T = _pose(board, d, tx, ty, rng.uniform(-0.3, 0.3), ox, oy)
        if not partial and not _in_view(board, T, 3.0):
            continue
        poses.append(T)
        frames.append(render_board(A_TRUE, RES, LENS, T, board, rng=rng, noise_sigma=1.0))
    return poses, frames


@pytest.fixture(scope="module")
def chess_views():
    board = Board.parse(CHESS)
    return board, *_views(board, 15, 1, (0.38, 0.6), partial=False)


@pytest.fixture(scope="module")
def charuco_views():
    board = Board.parse(CHARUCO)
    return board, *_views(board, 15, 2, (0.3, 0.6), partial=True)


def _errors(res) -> dict:
    A = res.A
    return {"fx_pct": 100 * abs(A[0, 0] / A_TRUE[0, 0] - 1),
            "fy_pct": 100 * abs(A[1, 1] / A_TRUE[1, 1] - 1),
            "cx_px": abs(A[0, 2] - A_TRUE[0, 2]), "cy_px": abs(A[1, 2] - A_TRUE[1, 2]),
            "rms_px": res.rms_px}


# --- the board and the renderer ------------------------------------------------------
def test_board_parse_and_points():
    b = Board.parse("chessboard:9x6:0.025")
    assert (b.kind, b.cols, b.rows, b.square, b.marker) == ("chessboard", 9, 6, 0.025, None)
    assert Board.parse(b.spec) == b
    obj = b.object_points()
    assert obj.shape == (54, 3) and np.all(obj[:, 2] == 0)
    assert np.allclose(obj[1] - obj[0], [0.025, 0, 0]) and np.allclose(obj[9], [0, 0.025, 0])
    c = Board.parse("charuco:7x5:0.04:0.03")
    assert (c.kind, c.cols, c.rows, c.marker, c.dictionary) == (
        "charuco", 7, 5, 0.03, "DICT_4X4_50")
    assert Board.parse(c.spec) == c
    assert Board.parse("charuco:7x5:0.04:0.03:DICT_5X5_100").dictionary == "DICT_5X5_100"
    assert c.object_points().shape == (24, 3)
    img = b.image(4000)  # 100 px squares, 50 px margin, 10 x 7 squares
    assert img.shape == (800, 1100) and img.dtype == np.uint8
    assert img[0, 0] == 255 and img[60, 60] == 0 and img[60, 160] == 255
    # the image homography maps the first inner corner (pixel 149.5) to the origin
    H = b.image_homography(4000)
    assert np.allclose(H @ [149.5, 149.5, 1], [0, 0, 1])
    ci = c.image(2000)
    assert ci.shape == (5 * 80 + 80, 7 * 80 + 80)


@pytest.mark.parametrize("spec", ["chessboard:9x6", "chessboard:9:6:0.025", "circles:4x11:0.02",
                                  "chessboard:9x6:-1", "charuco:7x5:0.04:0.05",
                                  "charuco:7x5:0.04:0.03:DICT_NOPE", "chessboard:6x6:0.02",
                                  "charuco:20x20:0.04:0.03:DICT_4X4_50", ""])
def test_board_spec_errors(spec):
    with pytest.raises(ConfigError) as exc:
        Board.parse(spec)
    if spec in ("chessboard:9x6", "circles:4x11:0.02", ""):
        assert "chessboard:9x6:0.025" in str(exc.value) and "charuco:7x5:0.04:0.03" in str(
            exc.value)


def test_rendered_corners_match_the_projection():
    """cv2's corners in a rendered frame lie within 0.1 px of lens.distort(A projection)."""
    board = Board.parse(CHESS)
    worst = []
    for T in (_pose(board, 0.45, 20, -15, 0.2, 0.02, 0.01),
              _pose(board, 0.5, -10, 25, -0.1, -0.02, 0.0)):
        img = render_board(A_TRUE, RES, LENS, T, board)
        found, c = cv2.findChessboardCorners(img, board.pattern_size)
        assert found
        c = cv2.cornerSubPix(img, c, (9, 9), (-1, -1), SUBPIX).reshape(-1, 2)
        truth = _corners_px(board, T)
        d = np.linalg.norm(c[:, None] - truth[None], axis=2)
        # OpenCV may number the grid from the opposite corner: match by nearest
        worst.append(d.min(axis=1).max())
        # the lens matters: the pinhole projection is px off at the edges
        p = A_TRUE @ (T[:3, :3] @ board.object_points().T + T[:3, 3:4])
        assert np.linalg.norm((p[:2] / p[2]).T - truth, axis=1).max() > 2
    print("render corners, worst px", worst)
    assert max(worst) < 0.1, worst


def test_render_board_errors():
    board = Board.parse(CHESS)
    T = _pose(board, 0.45, 0, 0, 0, 0, 0)
    with pytest.raises(ArmservoError):
        render_board(np.eye(3)[::-1], RES, None, T, board)
    back = T.copy()
    back[2, 3] = -0.4
    with pytest.raises(InvalidMeasurementError):
        render_board(A_TRUE, RES, None, back, board)
    with pytest.raises(ConfigError):
        render_board(A_TRUE, RES, None, T, board, supersample=0)


# --- calibration ----------------------------------------------------------------------
def test_calibrate_chessboard(chess_views):
    board, _, frames = chess_views
    res = calibrate(frames, board)
    e = _errors(res)
    print("chessboard", {k: round(v, 4) for k, v in e.items()}, res.distortion)
    assert res.views_used == res.views_total == 15
    assert e["fx_pct"] <= 0.5 and e["fy_pct"] <= 0.5, e
    assert e["cx_px"] <= 1.0 and e["cy_px"] <= 1.0, e
    assert e["rms_px"] < 0.2, e
    assert res.A[0, 1] == 0 and len(res.distortion) == 5
    assert abs(res.distortion[0] - LENS.coefficients[0]) < 0.02


def test_calibrate_charuco_partly_out_of_view(charuco_views):
    board, poses, frames = charuco_views
    partial = 0
    for T, img in zip(poses, frames, strict=True):
        uv = _corners_px(board, T)
        inside = np.all((uv >= 0) & (uv <= np.array(RES) - 1), axis=1)
        if not inside.all():
            partial += 1
            found = detect_board(img, board)
            assert found is not None and len(found[1]) < len(uv)
    assert partial >= 3
    res = calibrate(frames, board)
    e = _errors(res)
    print("charuco", {k: round(v, 4) for k, v in e.items()}, res.distortion)
    assert res.views_used == res.views_total == 15
    assert e["fx_pct"] <= 0.5 and e["fy_pct"] <= 0.5, e
    assert e["cx_px"] <= 1.0 and e["cy_px"] <= 1.0, e
    assert e["rms_px"] < 0.2, e


def test_camera_block_round_trips(chess_views, tmp_path):
    board, _, frames = chess_views
    res = calibrate(frames[:8], board)
    block = res.camera_block()
    assert re.search(r"RMS reprojection error [\d.]+ px over 8 views", block)
    cfg = _load_with_block(block, tmp_path / "robot.toml")
    assert np.array_equal(cfg.camera.A, res.A)
    assert cfg.camera.model == "pinhole" and cfg.camera.resolution == RES
    assert cfg.camera.distortion == res.distortion


def _load_with_block(block: str, path: Path):
    text = UR5.read_text()
    start = text.index("\n[camera]\n") + 1
    end = text.index("\n[", start) + 1
    path.write_text(text[:start] + block + "\n" + text[end:])
    return load_robot_config(path)


def test_calibrate_errors(chess_views):
    board, _, frames = chess_views
    with pytest.raises(ConfigError, match=r"found in 2 of 2 frames"):
        calibrate(frames[:2], board)
    blank = [np.full((480, 640), 128, np.uint8)] * 6
    with pytest.raises(ConfigError, match=r"found in 0 of 6 frames"):
        calibrate(blank, board)
    with pytest.raises(ConfigError, match=r"found in 3 of 9 frames"):
        calibrate(frames[:3] + blank, board)
    with pytest.raises(ConfigError, match="same size"):
        calibrate(frames[:5] + [np.zeros((240, 320), np.uint8)], board)
    with pytest.raises(ConfigError, match="same size"):
        calibrate(frames[:5], board, resolution=(320, 240))
    with pytest.raises(ConfigError, match="no frames"):
        calibrate([], board)
    with pytest.raises(InvalidMeasurementError):
        calibrate([np.zeros((480, 640))], board)
    # the ChArUco board is not a chessboard: no view found
    with pytest.raises(ConfigError, match=r"found in 0 of 5"):
        calibrate(frames[:5], Board.parse(CHARUCO))


# --- the command ----------------------------------------------------------------------
def _run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="armservo")
    add_calibrate_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)


@pytest.fixture(scope="module")
def video(chess_views, tmp_path_factory):
    _, _, frames = chess_views
    path = tmp_path_factory.mktemp("video") / "board.avi"
    written = write_video(path, frames[:10], fps=10)
    return written


def test_command_out_and_overwrite(video, tmp_path, capsys):
    out = tmp_path / "camera.toml"
    assert _run(["calibrate", str(video), "--board", CHESS, "--out", str(out)]) == 0
    cap = capsys.readouterr()
    assert cap.out == ""
    assert re.search(r"RMS .* px.*10 of 10", cap.err), cap.err
    block = out.read_text()
    cfg = _load_with_block(block, tmp_path / "robot.toml")
    assert abs(cfg.camera.A[0, 0] / 800 - 1) < 0.01 and cfg.camera.distortion is not None
    # an existing file is refused, and left as it was
    out.write_text("keep me\n")
    with pytest.raises(OutputError, match="--overwrite"):
        _run(["calibrate", str(video), "--board", CHESS, "--out", str(out)])
    assert out.read_text() == "keep me\n"
    assert _run(["calibrate", str(video), "--board", CHESS, "--out", str(out),
                 "--overwrite"]) == 0
    assert out.read_text() == block
    # no temporary file left beside it
    assert sorted(p.name for p in tmp_path.iterdir()) == ["camera.toml", "robot.toml"]


def test_command_json_and_stdout(video, tmp_path, capsys):
    assert _run(["calibrate", str(video), "--board", CHESS, "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["views_used"] == s["views_total"] == 10
    assert abs(s["fx"] - 800) < 8 and abs(s["cy"] - 238) < 2 and len(s["distortion"]) == 5
    assert s["rms_px"] < 0.2
    assert _run(["calibrate", str(video), "--board", CHESS]) == 0
    assert capsys.readouterr().out.startswith("[camera]\n")


def test_command_images(chess_views, tmp_path, capsys):
    _, _, frames = chess_views
    folder = tmp_path / "shots"
    folder.mkdir()
    for i, f in enumerate(frames[:6]):
        cv2.imwrite(str(folder / f"img{i:02d}.png"), f)
    (folder / "notes.txt").write_text("not an image")
    assert _run(["calibrate", str(folder), "--board", CHESS, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["views_total"] == 6
    files = [str(folder / f"img{i:02d}.png") for i in range(6)]
    assert _run(["calibrate", *files, "--board", CHESS, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["views_used"] == 6


def test_command_errors(video, tmp_path):
    out = tmp_path / "camera.toml"
    with pytest.raises(VideoIOError):
        _run(["calibrate", str(tmp_path / "missing.avi"), "--board", CHESS])
    with pytest.raises(VideoIOError):
        _run(["calibrate", str(tmp_path / "a.png"), str(tmp_path / "b.png"), "--board", CHESS])
    with pytest.raises(ConfigError, match="accepted forms"):
        _run(["calibrate", str(video), "--board", "chess:9x6", "--out", str(out)])
    with pytest.raises(ConfigError, match="found in 0 of 10"):
        _run(["calibrate", str(video), "--board", "chessboard:8x6:0.025", "--out", str(out)])
    assert not out.exists() and list(tmp_path.iterdir()) == []
    (tmp_path / "empty").mkdir()
    with pytest.raises(VideoIOError, match="no images"):
        _run(["calibrate", str(tmp_path / "empty"), "--board", CHESS])
    with pytest.raises(OutputError):
        _run(["calibrate", str(video), "--board", CHESS, "--out", str(tmp_path / "no" / "x")])
