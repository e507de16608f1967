"""Faults lose nothing: signals, full or read-only disks, used folders, bad arguments; and a
live view a person can watch."""

from __future__ import annotations

import json
import os
import pty
import select
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from armservo.sim.record import RunFolder, load_signals

CLI = [sys.executable, "-m", "armservo.cli", "run"]
LONG = ["arm-tracking", "--duration", "600", "--headless", "--quiet", "--no-replay"]


def _start(args, **kw) -> subprocess.Popen:
    return subprocess.Popen([*CLI, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, **kw)


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 300.0) -> None:
    t0 = time.monotonic()
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < timeout, f"{path} never appeared"
        time.sleep(0.05)


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


@pytest.mark.parametrize("sig, rc", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_stops_the_arm_and_keeps_the_folder(tmp_path, sig, rc):
    out = tmp_path / "run"
    proc = _start([*LONG, "--out", str(out)])
    _wait_for(out / "signals" / "chunk_000002.npy", proc)  # 2 s of the run written
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == rc, err
    assert "Traceback" not in err and "interrupted" in err
    s = _summary(out)
    assert s["status"] == "interrupted" and s["signal"] == signal.Signals(sig).name
    log = load_signals(out)
    n = s["ticks"]
    assert n >= 2000 and log["t"].shape == (n,)  # every tick up to the interrupt
    np.testing.assert_allclose(np.diff(log["t"]), 1e-3, atol=1e-12)
    assert log["V"].shape == (n,) and np.isfinite(log["V"]).all()  # truth for all of them
    assert not np.isnan(log["q"]).any() and not np.isnan(log["qd"]).any()
    assert "pixel_error.png" in s["plots"] and (out / "pixel_error.png").exists()
    assert s["max_joint_limit_violation_rad"] == 0.0


def test_sigkill_loses_at_most_the_last_chunk_and_a_second_sigint_aborts(tmp_path):
    out = tmp_path / "kill"
    proc = _start([*LONG, "--out", str(out)])
    _wait_for(out / "signals" / "chunk_000003.npy", proc)
    proc.kill()
    proc.communicate(timeout=60)
    chunks = sorted((out / "signals").glob("chunk_0*.npy"))
    log = load_signals(out)
    assert len(log["t"]) == 1000 * len(chunks) >= 4000  # whole chunks, readable
    assert _summary(out)["status"] == "running"  # the provisional summary says so
    out2 = tmp_path / "abort"
    proc = _start([*LONG, "--out", str(out2)])
    _wait_for(out2 / "signals" / "chunk_000001.npy", proc)
    proc.send_signal(signal.SIGINT)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "Traceback" not in err
    assert _summary(out2)["status"] in ("aborted", "interrupted")


def _can_mount() -> bool:
    if os.geteuid() != 0:
        return False
    d = Path("/tmp/armservo-mount-probe")
    d.mkdir(exist_ok=True)
    ok = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(d)],
                        capture_output=True).returncode == 0
    if ok:
        subprocess.run(["umount", str(d)], check=True)
    return ok


@pytest.fixture
def tmpfs(tmp_path):
    if not _can_mount():
        pytest.skip("needs root and mount (a tmpfs of a given size)")
    mounted = []

    def make(size: str, ro: bool = False) -> Path:
        d = tmp_path / f"fs{len(mounted)}"
        d.mkdir()
        opts = f"size={size}" + (",ro" if ro else "")
        subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(d)], check=True)
        mounted.append(d)
        return d

    yield make
    for d in mounted:
        subprocess.run(["umount", str(d)], check=False)


@pytest.mark.parametrize("size, min_ticks", [("4k", 0), ("64k", 0), ("1m", 1000)])
def test_a_full_disk_is_a_typed_error_that_keeps_the_summary_and_the_signals(tmpfs, size,
                                                                              min_ticks):
    out = tmpfs(size) / "run"
    r = subprocess.run([*CLI, "arm-tracking", "--headless", "--quiet", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("armservo: error: OutputError: ") and "disk is full" in last
    assert "kept in" in last and "Traceback" not in r.stderr
    s = _summary(out)  # written in place, within the provisional summary's blocks
    assert s["status"].startswith("stopped: OutputError") and s["ticks"] >= min_ticks
    log = load_signals(out)
    assert len(log.get("t", [])) == s["ticks"]  # every tick it says it kept


def test_read_only_files_and_used_folders_are_refused_before_the_run(tmpfs, tmp_path):
    cases = [str(tmpfs("64k", ro=True) / "x"), "/etc/passwd", "/etc/passwd/under"]
    for out in cases:
        r = subprocess.run([*CLI, "ch3-tracking", "--headless", "--out", out],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and r.stderr.startswith("armservo: error: OutputError:"), out
        assert len(r.stderr.strip().splitlines()) == 1
    used = tmp_path / "used"
    args = ["ch3-regulation", "--headless", "--quiet", "--no-replay", "--duration", "0.2",
            "--out", str(used)]
    assert subprocess.run([*CLI, *args], capture_output=True).returncode == 0
    first = _summary(used)["started"]
    r = subprocess.run([*CLI, *args], capture_output=True, text=True)
    assert r.returncode == 2 and "not empty" in r.stderr and "--overwrite" in r.stderr
    assert _summary(used)["started"] == first  # untouched
    (used / "replay.html").write_text("an old run's replay")
    assert subprocess.run([*CLI, *args, "--overwrite"], capture_output=True).returncode == 0
    assert not (used / "replay.html").exists()  # emptied first


def test_without_out_every_run_gets_a_fresh_folder_and_latest_points_at_it(tmp_path):
    args = ["ch3-regulation", "--headless", "--quiet", "--no-replay", "--duration", "0.1"]
    for _ in range(2):
        assert subprocess.run([*CLI, *args], cwd=tmp_path, capture_output=True).returncode == 0
    runs = sorted(p for p in (tmp_path / "runs" / "ch3-regulation").iterdir()
                  if p.name != "latest")
    assert len(runs) == 2
    latest = tmp_path / "runs" / "ch3-regulation" / "latest"
    assert latest.resolve() == runs[-1].resolve() and (latest / "summary.json").exists()
    # the folder object itself
    with pytest.raises(Exception, match="not empty"):
        RunFolder(runs[0])


@pytest.mark.parametrize("args, what", [
    (["--duration", "-5"], "duration"), (["--duration", "nan"], "duration"),
    (["--duration", "inf"], "duration"), (["--duration", "0"], "duration"),
    (["--dt", "0"], "dt"), (["--dt", "nan"], "dt"), (["--dt", "-0.001"], "dt"),
    (["--dt", "0.5"], "dt"), (["--duration", "0.0004"], "tick"),
    (["--robot", "panda"], "free-flying"), (["--speed", "-1"], "speed"),
    (["--speed", "nan"], "speed"),
])
def test_bad_arguments_are_one_line_typed_errors_before_anything_runs(tmp_path, args, what):
    out = tmp_path / "never"
    r = subprocess.run([*CLI, "ch3-tracking", "--headless", "--out", str(out), *args],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("armservo: error: ConfigError:") and what in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert not out.exists()  # nothing ran, nothing written


def test_the_live_view_is_paced_and_stays_up_until_enter(tmp_path):
    """Pacing is checked from below only (a paced run cannot beat the clock it follows);
    speed belongs in the benchmarks, so no upper bound on the wall time."""
    out = tmp_path / "live"
    r = subprocess.run([*CLI, "ch3-regulation", "--duration", "2", "--quiet", "--no-replay",
                        "--out", str(out)], stdin=subprocess.DEVNULL, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[0].startswith("Meshcat viewer: http://127.0.0.1:")
    assert _summary(out)["wall_time_s"] >= 1.9  # real time, no terminal: exits at once
    quad = subprocess.run([*CLI, "ch3-regulation", "--duration", "2", "--quiet",
                           "--no-replay", "--speed", "4", "--out", str(tmp_path / "x4")],
                          stdin=subprocess.DEVNULL, capture_output=True, timeout=120)
    assert quad.returncode == 0 and _summary(tmp_path / "x4")["wall_time_s"] >= 0.45
    fast = subprocess.run([*CLI, "ch3-regulation", "--duration", "2", "--quiet",
                           "--no-replay", "--speed", "0", "--out", str(tmp_path / "fast")],
                          stdin=subprocess.DEVNULL, capture_output=True, timeout=120)
    assert fast.returncode == 0 and _summary(tmp_path / "fast")["status"] != "running"
    # with a terminal: the server stays up until Enter, or Ctrl-C, both clean
    for key in ("enter", "ctrl-c"):
        master, slave = pty.openpty()
        proc = subprocess.Popen([*CLI, "ch3-regulation", "--duration", "0.5", "--quiet",
                                 "--no-replay", "--out", str(tmp_path / key)], stdin=slave,
                                stdout=slave, stderr=slave, close_fds=True)
        os.close(slave)
        text = _read_until(master, proc, "press Enter")
        url = next(w for w in text.split() if w.startswith("http://127.0.0.1:"))
        time.sleep(0.5)
        assert proc.poll() is None  # still serving after the run
        assert urllib.request.urlopen(url, timeout=10).status == 200
        if key == "enter":
            os.write(master, b"\n")
        else:
            proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
        rest = _read_until(master, proc, None)
        assert "Traceback" not in text + rest
        os.close(master)
        assert _summary(tmp_path / key)["status"] == "finished"


def _read_until(fd: int, proc: subprocess.Popen, marker: str | None) -> str:
    text, deadline = "", time.monotonic() + 120
    while marker is None or marker not in text:
        assert time.monotonic() < deadline, text
        if marker is not None:
            assert proc.poll() is None, text
        if select.select([fd], [], [], 0.2)[0]:
            try:
                chunk = os.read(fd, 4096)
            except OSError:  # the other end closed
                break
            if not chunk:
                break
            text += chunk.decode(errors="replace")
        elif marker is None:
            break
    return text


def _peak_rss_kb(args) -> int:
    proc = subprocess.Popen([*CLI, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0, proc.stderr.read()
    return usage.ru_maxrss


def test_memory_does_not_grow_with_the_duration(tmp_path):
    args = ["arm-tracking", "--headless", "--quiet", "--no-replay"]
    _peak_rss_kb([*args, "--duration", "1", "--out", str(tmp_path / "warm")])  # compiled
    short = _peak_rss_kb([*args, "--duration", "8", "--out", str(tmp_path / "short")])
    long = _peak_rss_kb([*args, "--duration", "160", "--out", str(tmp_path / "long")])
    assert long < 1.1 * short + 20_000, (short, long)  # KB: 20x the ticks, same memory
    assert len(load_signals(tmp_path / "long")["t"]) == 160_001
