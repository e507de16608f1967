"""Probe every exit path of the command line with bad inputs and faults.

Each case runs ``armservo`` in a subprocess, in a private working folder with a private
temporary folder and a user file that must survive, and checks what the README promises:

- the exit status is a documented one (0, 2, 3, 130, 143), and the one the case expects;
- no traceback; a typed error is one line ``armservo: error: <Type>: ...``;
- no ``summary.json`` is left at ``status: "running"`` once the process has exited, and a
  run folder that exists has a summary;
- the user's files survive, nothing is written outside ``--out`` (no ``MUJOCO_LOG.TXT`` in
  the working folder, nothing left in the temporary folder);
- no PNG under its final name is truncated, and the signals load.

Usage::

    python scripts/probe_exits.py [--jobs 2] [--only SUBSTRING] [--md table.md] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
UR5 = (ROOT / "robots" / "ur5.toml").read_text()
DOCUMENTED = {0, 2, 3, 130, 143}
PNG = b"\x89PNG\r\n\x1a\n"


@dataclass
class Case:
    """One probe: ``argv`` after ``armservo``, the files it needs, what it expects."""

    name: str
    kind: str  # "bad input" or "fault"
    argv: list[str]
    expect: set[int]
    files: dict[str, bytes | str] = field(default_factory=dict)
    signal_at: tuple[str, int] | None = None  # (trigger, signum); trigger below
    second_signal: bool = False
    kill: str | None = None  # a trigger at which SIGKILL is sent
    timeout: float = 240.0
    out: str | None = "out"  # the --out folder this case expects (None: none)
    mount: str | None = None  # "tmpfs:SIZE" mounted at the case's "disk" folder
    setup: str | None = None


# --- bad inputs ------------------------------------------------------------------------
def _run(*extra: str, scenario: str = "ch3-tracking") -> list[str]:
    return ["run", scenario, "--headless", "--quiet", "--no-replay", "--duration", "0.2",
            "--out", "out", *extra]


def bad_inputs() -> list[Case]:
    c: list[Case] = []

    def add(name, argv, expect=frozenset({2}), **kw):
        c.append(Case(name, "bad input", list(argv), set(expect), **kw))

    for typo in ("ch3-trackin", "CH3-TRACKING", "arm", "", "ch3-tracking/../x", "-x"):
        add(f"scenario {typo!r}", ["run", typo, "--headless", "--out", "out"])
    numeric = {
        "--duration": ["-1", "0", "nan", "inf", "1e308", "abc", "", "-inf"],
        "--dt": ["0", "-1e-3", "nan", "inf", "1", "1e-9", "x", "0.5"],
        "--fps": ["0", "-30", "nan", "inf", "1e12", "x"],
        "--latency": ["-1", "nan", "inf", "1e9"],
        "--pixel-noise": ["-1", "nan", "inf", "1e308", "1e6"],
        "--image-noise": ["-1", "nan", "1e9", "inf"],
        "--seed": ["-1", str(2**64), "1.5", "x"],
        "--quaternion-sign": ["0", "2", "x"],
        "--motion-scale": ["0", "-1", "nan", "inf", "1e9"],
        "--start-scale": ["-1", "nan", "inf", "1e9"],
        "--calibration-error": ["nan", "inf", "1e9", "-1e9"],
        "--speed": ["-1", "nan", "inf"],
    }
    for flag, values in numeric.items():
        for v in values:
            add(f"{flag} {v}", _run(flag, v))
    for g in ("K_v", "=3", "K_v=", "K_v=abc", "K_v=nan", "K_v=inf", "bogus=1", "K_v=1e400",
              "K_v=1,2", "gamma=-1"):
        add(f"--gain {g}", _run("--gain", g))
    for flag, v in (("--solver", "bogus"), ("--solver", ""), ("--solver", "qpsolvers:nope"),
                    ("--resolver", "bogus"), ("--secondary", "bogus"),
                    ("--features", "bogus"), ("--controller", "bogus"),
                    ("--controller", "")):
        add(f"{flag} {v!r}", _run(flag, v, scenario="arm-regulation"))
    add("--robot on a free-flying scenario", _run("--robot", "ur5"))
    add("--controller ibvs on Chapter 6", _run("--controller", "ibvs",
                                               scenario="ch6-calibration-error"))
    add("unknown flag", _run("--bogus"))
    add("abbreviated flag", _run("--control", "ibvs"))
    add("work: 3600 s at 1e-4", _run("--duration", "3600", "--dt", "1e-4"))
    add("work: dt 1e-9", _run("--duration", "1e-3", "--dt", "1e-9"))
    # robots
    for name, text in robot_tomls().items():
        add(f"robot toml: {name}", _run("--robot", "robot.toml", scenario="arm-regulation"),
            files={"robot.toml": text})
    for name, arg in (("unknown robot", "ur55"), ("missing file", "nope.toml"),
                      ("a folder", "."), ("/dev/null", "/dev/null")):
        add(f"robot: {name}", _run("--robot", arg, scenario="arm-regulation"))
    add("robot: empty file", _run("--robot", "robot.toml", scenario="arm-regulation"),
        files={"robot.toml": ""})
    add("huge resolution, detect",
        _run("--robot", "robot.toml", "--features", "detect", scenario="arm-regulation"),
        files={"robot.toml": UR5.replace("resolution = [640, 480]",
                                         "resolution = [200000, 200000]")})
    # scenes
    for name, text in scene_tomls().items():
        add(f"scene: {name}", _run("--scene", "scene.toml", scenario="arm-regulation"),
            files={"scene.toml": text})
    add("scene: missing file", _run("--scene", "nope.toml", scenario="arm-regulation"))
    # desired videos
    add("desired video: missing", _run("--desired-video", "nope.avi", "--features", "detect",
                                       scenario="arm-regulation"))
    add("desired video: a text file", _run("--desired-video", "v.avi", "--features", "detect",
                                           scenario="arm-regulation"),
        files={"v.avi": "not a video\n"})
    add("desired video: empty", _run("--desired-video", "v.avi", "--features", "detect",
                                     scenario="arm-regulation"), files={"v.avi": b""})
    # output folders
    for name, out in (("empty --out", ""), ("--out .", "."), ("--out ..", ".."),
                      ("--out /", "/"), ("--out home", os.path.expanduser("~")),
                      ("--out /proc/x", "/proc/x"), ("--out file/sub", "user.txt/sub"),
                      ("--out a file", "user.txt")):
        for ow in ((), ("--overwrite",)):
            add(f"{name} {' '.join(ow)}".strip(),
                ["run", "ch3-tracking", "--headless", "--quiet", "--no-replay",
                 "--duration", "0.2", "--out", out, *ow], out=None)
    add("--out a user folder, --overwrite",
        _run("--overwrite"), files={"out/mine.txt": "keep me\n"}, out=None)
    add("--out a user folder", _run(), files={"out/mine.txt": "keep me\n"}, out=None)
    # sweeps
    for name, text in sweep_specs().items():
        add(f"sweep: {name}", ["sweep", "spec.toml", "--out", "sw", "--dry-run", "--quiet"],
            files={"spec.toml": text}, out=None)
    for name, out in (("--out /proc/x", "/proc/x"), ("--out file/sub", "user.txt/sub")):
        add(f"sweep {name}", ["sweep", "spec.toml", "--out", out, "--quiet"],
            files={"spec.toml": SMALL_SWEEP}, out=None)
    add("sweep: missing spec", ["sweep", "nope.toml", "--out", "sw"], out=None)
    # compare
    for name, extra in (("missing scene", ["--scene", "nope.toml"]),
                        ("unknown controller", ["--controllers", "hu,bogus"]),
                        ("empty controllers", ["--controllers", ""]),
                        ("unknown robot", ["--robot", "ur55"]),
                        ("bad duration", ["--duration", "-1"])):
        add(f"compare: {name}", ["compare", "arm-regulation", "--robot", "ur5",
                                 "--headless", "--quiet", "--out", "cmp", *extra]
            if name != "unknown robot" else
            ["compare", "arm-regulation", "--headless", "--quiet", "--out", "cmp", *extra],
            out=None)
    return c


def robot_tomls() -> dict[str, str]:
    u = UR5
    cut = u.split("[camera]")[0]
    return {
        "no [camera]": cut,
        "no [camera_mount]": u.replace("[camera_mount]", "[unused]"),
        "home 'zero'": u.replace("home = [", "home = 'zero'\n_x = ["),
        "home too short": u.replace("home = [0.0, ", "home = ["),
        "home NaN": u.replace("home = [0.0, ", "home = [nan, "),
        "home outside limits": u.replace("home = [0.0, ", "home = [9.0, "),
        "home singular": u.replace(
            "home = [0.0, -1.5707963267948966, 1.5707963267948966, -1.5707963267948966, "
            "-1.5707963267948966, 0.0]", "home = [0.5, 0.0, -1.2, 0.0, 0.0, 0.0]"),
        "bad end-effector frame": u.replace('end_effector_frame = "tool0"',
                                            'end_effector_frame = "tool9"'),
        "bad parent frame": u.replace('parent_frame = "tool0"', 'parent_frame = "nowhere"'),
        "unknown key": u.replace("[camera]", "[camera]\nfocal = 3"),
        "lower-triangular A": u.replace("fx = 800.0", "A = [[800.0, 0.0, 320.0], "
                                        "[5.0, 800.0, 240.0], [0.0, 0.0, 1.0]]\n#"),
        "negative fx": u.replace("fx = 800.0", "fx = -800.0"),
        "resolution 0": u.replace("resolution = [640, 480]", "resolution = [0, 0]"),
        "catadioptric xi 2": u.replace('model = "pinhole"', 'model = "catadioptric"\nxi = 2.0'),
        "velocity scale 0": u.replace("velocity_limit_scale = 1.0", "velocity_limit_scale = 0"),
        "velocity scale 2": u.replace("velocity_limit_scale = 1.0", "velocity_limit_scale = 2"),
        "missing urdf": u.replace('source = "example-robot-data"', 'source = "urdf"\n'
                                  'urdf = "nope.urdf"').replace('name = "ur5"    ', "#"),
        "garbage urdf": u.replace('source = "example-robot-data"', 'source = "urdf"\n'
                                  'urdf = "robot.toml"').replace('name = "ur5"    ', "#"),
        "source bogus": u.replace('source = "example-robot-data"', 'source = "bogus"'),
        "locked joint unknown": u.replace("locked_joints = []", 'locked_joints = ["j9"]'),
        "erd name unknown": u.replace('name = "ur5"                        # example',
                                      'name = "ur55"  # example'),
        "syntax error": u.replace("[camera]", "[camera"),
        "binary": "\x00\x01\x02\xff\xfe garbage \x00",
        "resolver bogus": u.replace('resolver = "pinocchio"', 'resolver = "bogus"'),
        "translation of 2": u.replace("translation = [0.0, 0.06, 0.03]",
                                      "translation = [0.0, 0.06]"),
    }


def scene_tomls() -> dict[str, str]:
    box = '[[obstacle]]\nname = "b"\nshape = "box"\nsize = [0.1, 0.1, 0.1]\n' \
          'position = [0.6, 0.4, 0.1]\n'
    return {
        "binary": "\x00\xff\xfe\x00 scene",
        "unknown shape": box.replace('"box"', '"blob"'),
        "negative size": box.replace("[0.1, 0.1, 0.1]", "[-0.1, 0.1, 0.1]"),
        "NaN position": box.replace("[0.6, 0.4, 0.1]", "[nan, 0.4, 0.1]"),
        "unknown key": box + "colour = 3\n",
        "unknown table": "[bogus]\nx = 1\n",
        "d_min negative": "[collision]\nd_min = -0.1\n" + box,
        "syntax error": "[[obstacle]\n",
        "duplicate names": box + box,
    }


SMALL_SWEEP = """[sweep]
scenario = "arm-regulation"
robots = ["ur5"]
duration = 0.2
record = ["final_pixel_error_px"]
success = "completed"

[grid]
start_scale = [0.5, 1.0]
"""


LONG_SWEEP = SMALL_SWEEP.replace("duration = 0.2", "duration = 1.0").replace(
    "[0.5, 1.0]", "[0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2]")


def sweep_specs() -> dict[str, str]:
    s = SMALL_SWEEP
    return {
        "name traversal": s.replace("[sweep]", '[sweep]\nname = "../../../x"'),
        "name absolute": s.replace("[sweep]", '[sweep]\nname = "/tmp/x"'),
        "unknown table": s + "[bogus]\nx = 1\n",
        "unknown key": s.replace("[sweep]", "[sweep]\nbogus = 1"),
        "unknown parameter": s.replace("start_scale =", "start_scal ="),
        "value outside domain": s.replace("[0.5, 1.0]", "[-1.0, 1.0]"),
        "empty grid": s.replace("[0.5, 1.0]", "[]"),
        "random lo >= hi": s.replace("[grid]\nstart_scale = [0.5, 1.0]",
                                     "[random]\nseed = 1\ncount = 4\n"
                                     "pixel_noise = {uniform = [2.0, 1.0]}"),
        "random count 0": s.replace("[grid]\nstart_scale = [0.5, 1.0]",
                                    "[random]\nseed = 1\ncount = 0\n"
                                    "pixel_noise = {uniform = [0.0, 1.0]}"),
        "random count 1e7": s.replace("[grid]\nstart_scale = [0.5, 1.0]",
                                      "[random]\nseed = 1\ncount = 10000000\n"
                                      "pixel_noise = {uniform = [0.0, 1.0]}"),
        "grid of 1e7": s.replace("start_scale = [0.5, 1.0]",
                                 "start_scale = " + str([0.1 + i * 1e-4 for i in range(1000)])
                                 + "\npixel_noise = " + str([i * 1e-4 for i in range(100)])
                                 + "\nlatency = " + str([i * 1e-4 for i in range(100)])),
        "scene missing": s.replace("duration = 0.2", 'duration = 0.2\nscene = "nope.toml"'),
        "desired video missing": s.replace(
            "duration = 0.2", 'duration = 0.2\nfeatures = "detect"\n'
            'desired_video = "nope.avi"'),
        "syntax error": s.replace("[grid]", "[grid"),
        "binary": "\x00\xff spec",
        "unknown robot": s.replace('["ur5"]', '["ur55"]'),
        "unknown gain": s.replace("duration = 0.2", 'duration = 0.2\n"gains.bogus" = 1.0'),
    }


# --- faults ------------------------------------------------------------------------------
def faults() -> list[Case]:
    c: list[Case] = []

    def add(name, argv, expect, **kw):
        c.append(Case(name, "fault", list(argv), set(expect), **kw))

    arm = ["run", "arm-regulation", "--robot", "ur5", "--headless", "--quiet",
           "--duration", "3", "--out", "out"]
    free = ["run", "ch3-tracking", "--headless", "--quiet", "--duration", "3", "--out", "out"]
    for sig, code in ((signal.SIGINT, 130), (signal.SIGTERM, 143)):
        sn = signal.Signals(sig).name
        # 0.15 s: armservo.cli.main is running (a signal inside the interpreter's own
        # start-up, the first ~60 ms, gets Python's defaults: the README says so)
        for trig in ("t:0.15", "t:0.3", "t:1.0", "folder", "chunk", "png", "replay"):
            for what, argv in (("arm", arm), ("free", free)):
                add(f"{sn} at {trig}, {what}", argv, {code, 0}, signal_at=(trig, sig))
        add(f"{sn} twice in the loop", arm, {code}, signal_at=("chunk", sig),
            second_signal=True)
        add(f"{sn} during viewer set-up", ["run", "ch3-regulation", "--quiet", "--duration",
                                          "1", "--no-replay", "--out", "out"],
            {code, 0}, signal_at=("stdout:Meshcat", sig))
        add(f"{sn} during detect teaching", ["run", "arm-regulation", "--robot", "ur5",
                                            "--headless", "--quiet", "--features", "detect",
                                            "--fps", "30", "--duration", "1", "--out", "out"],
            {code, 0}, signal_at=("t:3.0", sig))
        add(f"{sn} mid-sweep", ["sweep", "spec.toml", "--out", "sw", "--quiet",
                                "--workers", "1"],
            {code}, files={"spec.toml": LONG_SWEEP}, signal_at=("rows", sig), out=None)
        add(f"{sn} mid-compare", ["compare", "arm-regulation", "--robot", "ur5", "--headless",
                                  "--quiet", "--duration", "1", "--out", "cmp"],
            {code, 0}, signal_at=("t:6.0", sig), out=None)
        add(f"{sn} at once", free, {code}, signal_at=("t:0.1", sig))
        add(f"{sn} in a KLT loop", ["run", "arm-regulation", "--robot", "ur5", "--headless",
                                    "--quiet", "--features", "klt", "--fps", "30",
                                    "--duration", "2", "--out", "out"],
            {code, 0}, signal_at=("chunk", sig))
        add(f"{sn} during plots, twice", arm, {code}, signal_at=("png", sig),
            second_signal=True)
    for trig in ("folder", "chunk", "png", "t:2.0", "replay"):
        add(f"SIGKILL at {trig}", arm, {-9, 0}, kill=trig)
    add("SIGKILL detect run", ["run", "arm-regulation", "--robot", "ur5", "--headless",
                               "--quiet", "--features", "detect", "--fps", "30",
                               "--duration", "2", "--out", "out"], {-9, 0}, kill="chunk")
    for size in ("4k", "16k", "64k", "256k", "1m"):
        add(f"full disk {size}", ["run", "ch3-tracking", "--headless", "--quiet",
                                  "--duration", "1", "--out", "disk/out"], {0, 2},
            mount=f"tmpfs:{size}", out="disk/out")
    add("read-only disk", ["run", "ch3-tracking", "--headless", "--quiet", "--duration", "0.2",
                           "--out", "disk/out"], {2}, mount="ro", out=None)
    add("rerun after a config error", ["run", "arm-regulation", "--robot", "ur5", "--headless",
                                       "--quiet", "--no-replay", "--duration", "0.2",
                                       "--out", "out"], {0},
        setup="config-error-first")
    add("overwrite a finished run", ["run", "ch3-tracking", "--headless", "--quiet",
                                     "--no-replay", "--duration", "0.2", "--out", "out",
                                     "--overwrite"], {0}, setup="finished-run-first")
    add("overwrite after a bad robot", ["run", "arm-regulation", "--robot", "robot.toml",
                                        "--headless", "--quiet", "--duration", "0.2",
                                        "--out", "out", "--overwrite"], {2},
        files={"robot.toml": "\x00"}, setup="finished-run-first", out=None)
    add("sweep: malformed rows.jsonl", ["sweep", "spec.toml", "--out", "sw", "--quiet",
                                        "--workers", "1"], {0},
        files={"spec.toml": SMALL_SWEEP}, setup="malformed-rows", out=None)
    add("sweep: parent SIGKILLed", ["sweep", "spec.toml", "--out", "sw", "--quiet",
                                    "--workers", "2"], {-9, 0},
        files={"spec.toml": LONG_SWEEP},
        kill="rows", out=None)
    add("--pixel-noise large but allowed", ["run", "arm-regulation", "--robot", "ur5",
                                            "--headless", "--quiet", "--no-replay",
                                            "--duration", "0.5", "--pixel-noise", "50",
                                            "--out", "out"], {0, 3})
    add("latency longer than the run", ["run", "ch3-tracking", "--headless", "--quiet",
                                        "--no-replay", "--duration", "0.2", "--latency", "0.5",
                                        "--fps", "10", "--out", "out"], {0, 3})
    add("a start out of reach", ["run", "arm-tracking", "--robot", "ur5", "--headless",
                                 "--quiet", "--motion-scale", "20", "--out", "out"], {3})
    add("features leave the image", ["run", "large-rotation-offaxis", "--robot", "ur5",
                                     "--headless", "--quiet", "--no-replay", "--controller",
                                     "pbvs", "--duration", "1", "--out", "out"], {0, 3})
    return c


# --- running ---------------------------------------------------------------------------
def _trigger(trig: str, t0: float, work: Path, out: Path | None, stdout: Path) -> bool:
    kind, _, arg = trig.partition(":")
    if kind == "t":
        return time.monotonic() - t0 >= float(arg)
    if kind == "stdout":
        return stdout.exists() and arg in stdout.read_text(errors="replace")
    base = out if out is not None else work
    if kind == "rows":  # a sweep with at least one finished row
        rows = work / "sw" / "rows.jsonl"
        return rows.exists() and rows.stat().st_size > 0
    if kind == "folder":
        return (base / "summary.json").exists()
    if kind == "chunk":
        return (base / "signals").is_dir() and any((base / "signals").iterdir())
    if kind == "png":
        return any(base.glob("*.png"))
    if kind == "replay":
        return any(base.glob("*.png")) and len(list(base.glob("*.png"))) >= 5
    raise ValueError(trig)


def _mount(case: Case, work: Path) -> None:
    disk = work / "disk"
    disk.mkdir()
    kind, _, size = case.mount.partition(":")
    if kind == "tmpfs":
        subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(disk)],
                       check=True)
    else:
        subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m,ro", "tmpfs", str(disk)],
                       check=True)


def _setup(case: Case, work: Path, env: dict) -> None:
    if case.setup == "config-error-first":
        subprocess.run([sys.executable, "-m", "armservo.cli", "run", "arm-regulation",
                        "--robot", "robot.toml", "--headless", "--quiet", "--out", "out"],
                       cwd=work, env=env, capture_output=True, timeout=240)
        (work / "robot.toml").write_text(UR5.split("[camera]")[0])
    elif case.setup == "finished-run-first":
        subprocess.run([sys.executable, "-m", "armservo.cli", "run", "ch3-tracking",
                        "--headless", "--quiet", "--no-replay", "--duration", "0.2",
                        "--out", "out"], cwd=work, env=env, capture_output=True, timeout=240)
    elif case.setup == "malformed-rows":
        subprocess.run([sys.executable, "-m", "armservo.cli", "sweep", "spec.toml", "--out",
                        "sw", "--quiet", "--workers", "1"], cwd=work, env=env,
                       capture_output=True, timeout=240)
        rows = work / "sw" / "rows.jsonl"
        if rows.exists():
            with rows.open("a") as f:
                f.write('{"run_id": "x"}\n{"run_id": "y", "status": "finished", '
                        '"metrics": 3}\n')


def _default_signals() -> None:
    """A user's terminal: SIGINT and SIGTERM at their defaults (a background job of a
    shell would start the child with SIGINT ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _children(pid: int) -> list[int]:
    try:
        out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True)
        return [int(x) for x in out.stdout.split()]
    except (OSError, ValueError):
        return []


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except OSError:
        return False
    stat = Path(f"/proc/{pid}/stat")
    return stat.exists() and ") Z " not in stat.read_text()


def run_case(case: Case, keep: bool = False) -> dict:
    """Run one case; ``{"name", "kind", "code", "ok", "problems", ...}``."""
    work = Path(tempfile.mkdtemp(prefix="probe-"))
    tmp = work / ".tmp"
    tmp.mkdir()
    (work / "user.txt").write_text("the user's file\n")
    for rel, data in case.files.items():
        p = work / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        (p.write_bytes if isinstance(data, bytes) else p.write_text)(data)
    env = {**os.environ, "TMPDIR": str(tmp), "PYTHONUNBUFFERED": "1"}
    problems: list[str] = []
    mounted = False
    try:
        if case.mount:
            _mount(case, work)
            mounted = True
        _setup(case, work, env)
        before = {p.name for p in work.iterdir()}
        stdout, stderr = work / ".stdout", work / ".stderr"
        t0 = time.monotonic()
        with stdout.open("w") as fo, stderr.open("w") as fe:
            proc = subprocess.Popen([sys.executable, "-m", "armservo.cli", *case.argv],
                                    cwd=work, env=env, stdout=fo, stderr=fe,
                                    stdin=subprocess.DEVNULL, preexec_fn=_default_signals)
            out = work / case.out if case.out else None
            sent = killed = False
            kids: set[int] = set()
            while proc.poll() is None:
                if time.monotonic() - t0 > case.timeout:
                    proc.kill()
                    problems.append(f"timeout after {case.timeout:.0f} s")
                    break
                kids.update(_children(proc.pid))
                if case.signal_at and not sent and _trigger(case.signal_at[0], t0, work, out,
                                                           stdout):
                    proc.send_signal(case.signal_at[1])
                    sent = True
                    if case.second_signal:
                        time.sleep(0.05)
                        proc.send_signal(case.signal_at[1])
                if case.kill and not killed and _trigger(case.kill, t0, work, out, stdout):
                    proc.kill()
                    killed = True
                time.sleep(0.01)
            code = proc.wait()
        err = stderr.read_text(errors="replace")
        if killed and kids:  # workers must follow their parent
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and any(_alive(k) for k in kids):
                time.sleep(0.2)
            left = [k for k in kids if _alive(k)]
            if left:
                problems.append(f"{len(left)} child processes outlived the parent")
                for k in left:
                    os.kill(k, signal.SIGKILL)
        if code not in DOCUMENTED and not (killed and code == -9):
            problems.append(f"undocumented exit {code}")
        if code not in case.expect and not (case.signal_at and not sent):
            problems.append(f"exit {code}, expected {sorted(case.expect)}")
        if "Traceback" in err:
            problems.append("traceback: " + err.strip().splitlines()[-1][:160])
        if code == 2:
            lines = [ln for ln in err.splitlines() if ln.startswith("armservo: error:")]
            if len(lines) != 1:
                problems.append(f"{len(lines)} error lines")
            else:  # the first run's compile notice is the only other line allowed
                other = [ln for ln in err.strip().splitlines()
                         if not ln.startswith("compiling armservo's kernels")]
                if len(other) != 1:
                    problems.append(f"stderr has {len(other)} lines")
        problems += _check_folders(work, killed)
        if (work / "user.txt").read_text() != "the user's file\n":
            problems.append("the user's file changed")
        for rel in case.files:
            if rel.startswith("out/") and not (work / rel).exists():
                problems.append(f"the user's {rel} was deleted")
        extra = {p.name for p in work.iterdir()} - before - {".stdout", ".stderr"}
        extra -= {"out", "sw", "cmp", "runs"}
        if extra:
            problems.append(f"written outside --out: {sorted(extra)}")
        left_tmp = [p.name for p in tmp.iterdir()]
        if left_tmp and not killed:
            problems.append(f"left in the temporary folder: {left_tmp[:3]}")
        return {"name": case.name, "kind": case.kind, "code": code, "ok": not problems,
                "problems": problems, "stderr": err.strip().splitlines()[-1:] or [""],
                "s": round(time.monotonic() - t0, 1)}
    finally:
        if mounted:
            subprocess.run(["umount", "-l", str(work / "disk")], capture_output=True)
        if not keep:
            shutil.rmtree(work, ignore_errors=True)


def _check_folders(work: Path, killed: bool) -> list[str]:
    problems = []
    for summ in work.rglob("summary.json"):
        try:
            s = json.loads(summ.read_text())
        except (OSError, ValueError) as e:
            problems.append(f"{summ.relative_to(work)} unreadable: {type(e).__name__}")
            continue
        if not killed and s.get("status") == "running":
            problems.append(f"{summ.relative_to(work)} left 'running'")
        for png in summ.parent.glob("*.png"):
            data = png.read_bytes()
            if not data.startswith(PNG) or not data.rstrip(b"\x00").endswith(b"IEND\xaeB`\x82"):
                problems.append(f"truncated {png.name}")
        mp4 = summ.parent / "camera.mp4"
        if mp4.exists() and mp4.stat().st_size < 1024:
            problems.append(f"camera.mp4 of {mp4.stat().st_size} bytes")
        if (summ.parent / "signals").is_dir():
            r = subprocess.run([sys.executable, "-c", "import sys, armservo; "
                                "armservo.load_signals(sys.argv[1])", str(summ.parent)],
                               capture_output=True, text=True)
            if r.returncode != 0:
                problems.append("signals do not load: " + r.stderr.strip()[-120:])
    for run in work.rglob("signals"):
        if run.is_dir() and not (run.parent / "summary.json").exists():
            problems.append(f"{run.parent.relative_to(work)} has signals but no summary")
    return problems


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--only", default=None, help="run the cases whose name holds this")
    ap.add_argument("--kind", choices=("bad input", "fault"), default=None)
    ap.add_argument("--md", type=Path, default=None, help="write a markdown table here")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    ap.add_argument("--keep", action="store_true", help="keep each case's folder")
    a = ap.parse_args(argv)
    cases = bad_inputs() + faults()
    if a.only:
        cases = [c for c in cases if a.only in c.name]
    if a.kind:
        cases = [c for c in cases if c.kind == a.kind]
    print(f"{sum(c.kind == 'bad input' for c in cases)} bad-input and "
          f"{sum(c.kind == 'fault' for c in cases)} fault cases", flush=True)
    with ThreadPoolExecutor(a.jobs) as pool:
        results = []
        for r in pool.map(lambda c: run_case(c, a.keep), cases):
            results.append(r)
            mark = "ok " if r["ok"] else "BAD"
            print(f"{mark} [{r['kind']}] {r['name']}: exit {r['code']} ({r['s']} s)"
                  + ("" if r["ok"] else f" -- {'; '.join(r['problems'])}"), flush=True)
    bad = [r for r in results if not r["ok"]]
    print(f"{len(results) - len(bad)} of {len(results)} cases as documented")
    if a.json:
        a.json.write_text(json.dumps(results, indent=1))
    if a.md:
        rows = ["| kind | case | exit | result |", "|---|---|---:|---|"]
        for r in results:
            res = "ok" if r["ok"] else "; ".join(r["problems"])
            rows.append(f"| {r['kind']} | {r['name']} | {r['code']} | {res} |")
        a.md.write_text("\n".join(rows) + "\n")
    return 0 if not bad else 1


if __name__ == "__main__":
    sys.exit(main())
