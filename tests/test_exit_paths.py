"""Every exit path of ``armservo run`` leaves a true run folder (issue 17): config errors
found before the folder exists, unsafe output paths, bounded work, stated domains,
non-finite summaries, signals at every phase, whole plots."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from armservo import cli
from armservo.sim.record import RunFolder, finite_summary

ROBOT = Path(__file__).resolve().parents[1] / "robots" / "ur5.toml"
CLI = [sys.executable, "-m", "armservo.cli", "run"]
FAST = ["--headless", "--quiet", "--no-replay", "--duration", "0.2"]


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def _main(args: list[str], capsys) -> tuple[int, str]:
    rc = cli.main(["run", *args])
    return rc, capsys.readouterr().err


@pytest.fixture(scope="module")
def old_run(tmp_path_factory) -> Path:
    """A finished run, copied per test as the folder a corrected rerun goes to."""
    out = tmp_path_factory.mktemp("old") / "run"
    assert cli.main(["run", "ch3-regulation", *FAST, "--no-plots", "--out", str(out)]) == 0
    return out


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def _toml(tmp_path: Path, edits: dict[str, str]) -> str:
    """The shipped UR5 config with the lines that start with each key replaced."""
    lines = ROBOT.read_text().splitlines()
    for start, new in edits.items():
        k = next(i for i, ln in enumerate(lines) if ln.startswith(start))
        lines[k] = new
    path = tmp_path / "bad.toml"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


@pytest.mark.parametrize("case", ["no camera", "home zero", "bad frame", "missing urdf",
                                  "solver", "scene", "gain"])
def test_a_config_error_leaves_the_earlier_run_as_it_was(tmp_path, old_run, capsys, case):
    out = _copy(old_run, tmp_path / "run")
    before = (out / "summary.json").read_bytes()
    robot = {"no camera": {"[camera]": "[cam]"},
             "home zero": {"home = [": 'home = "zero"'},
             "bad frame": {"parent_frame = ": 'parent_frame = "no_such_frame"'},
             "missing urdf": {"source = ": 'source = "urdf"',
                              'name = "ur5"                        # example':
                                  'urdf = "missing.urdf"'}}
    extra = {"solver": ["--solver", "bogus"],
             "scene": ["--scene", str(tmp_path / "missing.toml")],
             "gain": ["--gain", "no_such_gain=1"]}.get(case) or \
        ["--robot", _toml(tmp_path, robot[case])]
    rc, err = _main(["arm-tracking", *FAST, "--out", str(out), "--overwrite", *extra], capsys)
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert lines[-1].startswith("armservo: error: ") and "Error: " in lines[-1], err
    assert "Traceback" not in err
    assert (out / "summary.json").read_bytes() == before  # untouched: not even emptied
    assert _summary(out)["status"] == "finished"


def test_without_out_a_config_error_creates_no_folder_and_no_latest(tmp_path, monkeypatch,
                                                                     capsys):
    monkeypatch.chdir(tmp_path)
    rc, err = _main(["arm-tracking", *FAST, "--solver", "bogus"], capsys)
    assert rc == 2 and "unknown QP solver" in err
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("out", ["", ".", "..", "~", "/"])
def test_unsafe_output_paths_are_refused_and_user_files_survive(tmp_path, monkeypatch,
                                                                capsys, out):
    work = tmp_path / "work"
    work.mkdir()
    (work / "notes.txt").write_text("mine")
    monkeypatch.chdir(work)
    rc, err = _main(["ch3-regulation", *FAST, "--out", out, "--overwrite"], capsys)
    assert rc == 2 and err.startswith("armservo: error: UnsafeOutputPathError: "), err
    assert len(err.strip().splitlines()) == 1
    assert (work / "notes.txt").read_text() == "mine" and len(list(work.iterdir())) == 1


def test_overwrite_removes_only_an_armservo_run(tmp_path, old_run, capsys):
    user = tmp_path / "user"
    user.mkdir()
    (user / "data.csv").write_text("1,2")
    rc, err = _main(["ch3-regulation", *FAST, "--out", str(user), "--overwrite"], capsys)
    assert rc == 2 and "UnsafeOutputPathError" in err and "holds no armservo run" in err
    assert (user / "data.csv").read_text() == "1,2" and len(list(user.iterdir())) == 1
    # a run folder: armservo's files go, a file the user put there stays
    out = _copy(old_run, tmp_path / "run")
    (out / "old_plot.png").write_bytes(b"png")
    (out / "my_notes.txt").write_text("keep")
    assert _summary(out)["armservo_run"] is True
    rc, err = _main(["ch3-regulation", *FAST, "--out", str(out), "--overwrite", "--no-plots"],
                    capsys)
    assert rc == 0, err
    assert not (out / "old_plot.png").exists() and (out / "my_notes.txt").read_text() == "keep"


@pytest.mark.parametrize("args, what", [
    (["--pixel-noise", "1e308"], "pixel_noise must be a number in [0, 100] px"),
    (["--pixel-noise", "-1"], "pixel_noise"), (["--image-noise", "256"], "image_noise"),
    (["--fps", "1e6"], "fps"), (["--latency", "11"], "latency"),
    (["--seed", "-1"], "seed must be an integer in [0, 4294967295]"),
    (["--seed", str(2**32)], "seed"), (["--speed", "1e9"], "speed"),
    (["--motion-scale", "1e9"], "motion_scale"), (["--start-scale", "-1"], "start_scale"),
    (["--calibration-error", "1e300"], "calibration_error"),
    (["--gain", "K_v=inf"], "finite"),
])
def test_out_of_domain_options_are_refused_up_front(tmp_path, capsys, args, what):
    out = tmp_path / "never"
    rc, err = _main(["arm-tracking", *FAST, "--out", str(out), *args], capsys)
    assert rc == 2 and err.startswith("armservo: error: ConfigError: ") and what in err, err
    assert not out.exists()


@pytest.mark.parametrize("args, what", [
    (["arm-tracking", "--dt", "1e-9", "--duration", "1e-3"], "below the limit of 1e-05 s"),
    (["ch3-tracking", "--duration", "3600", "--dt", "1e-4"], "36,000,000 ticks"),
    (["arm-tracking", "--duration", "2000.5"], "2,000,000 ticks per run"),
    (["ch3-tracking", "--duration", "1e308"], "inf ticks"),  # no OverflowError
])
def test_work_beyond_the_limits_is_a_work_limit_error_before_anything_is_built(
        tmp_path, capsys, monkeypatch, args, what):
    import armservo.scenarios.builder as builder

    def never(*a, **k):
        raise AssertionError("built")

    monkeypatch.setattr(builder, "teach", never)
    rc, err = _main([*args, "--headless", "--quiet", "--out", str(tmp_path / "x")], capsys)
    assert rc == 2 and err.startswith("armservo: error: WorkLimitError: ") and what in err
    assert not (tmp_path / "x").exists()


def test_non_finite_numbers_are_written_as_null_with_their_keys(tmp_path):
    folder = RunFolder(tmp_path / "r")
    s = folder.write_summary({"scenario": "x", "status": "finished", "a": float("nan"),
                              "b": {"c": [1.0, float("inf")]}, "d": np.float64(2.5),
                              "e": np.array([1, 2])})
    disk = _summary(tmp_path / "r")
    assert disk == s and disk["a"] is None and disk["b"]["c"] == [1.0, None]
    assert disk["nonfinite"] == ["a", "b.c[1]"] and disk["d"] == 2.5 and disk["e"] == [1, 2]
    assert finite_summary({"x": 1.0}) == {"x": 1.0}


def test_an_error_after_the_folder_exists_finalizes_the_summary(tmp_path, monkeypatch):
    import armservo.sim.run as run
    from armservo.errors import ConfigError
    from armservo.runner import run_scenario

    def boom(*a, **k):
        raise ConfigError("a late problem")

    monkeypatch.setattr(run, "run_closed_loop", boom)
    with pytest.raises(ConfigError, match="a late problem"):
        run_scenario("ch3-regulation", duration=0.2, out=tmp_path / "r", replay=False,
                     progress=False)
    assert _summary(tmp_path / "r")["status"] == "error: ConfigError: a late problem"


def test_the_summary_records_every_gain_and_the_overrides_apart(tmp_path):
    from armservo.runner import run_scenario

    s = run_scenario("ch3-regulation", duration=0.2, out=tmp_path / "r", replay=False,
                     progress=False, plots=False, gains={"K_v": 6.0})
    assert s["gain_overrides"] == {"K_v": 6.0}
    assert s["gains"]["K_v"] == 6.0 and s["gains"]["K_w"] == [3.0, 3.0, 3.0]
    assert s["gains"]["gamma"] == pytest.approx(2e-4) and s["gains"]["z_star_hat0"] == 4.0
    assert s["plots"] == [] and "--no-plots" in s["plots_skipped"]
    assert not list((tmp_path / "r").glob("*.png"))


def test_the_shortfall_note_needs_a_ratio_above_its_threshold(tmp_path, capsys):
    from types import SimpleNamespace

    from armservo.sim.run import report

    folder = RunFolder(tmp_path / "r")
    base = {"status": "converged", "final_pixel_error_px": 0.001, "twist_shortfall_ticks": 1}
    report(SimpleNamespace(name="x"), folder, {**base, "twist_shortfall_ratio": 2e-8}, {})
    assert "gave up" not in capsys.readouterr().out
    report(SimpleNamespace(name="x"), folder, {**base, "twist_shortfall_ratio": 3e-3}, {})
    assert "twist_shortfall_ratio 0.003 > 0.0001" in capsys.readouterr().out


# --- plots ---------------------------------------------------------------------------------
def _fake_log(n: int = 400) -> dict:
    t = np.linspace(0.0, 4.0, n)
    decay = np.exp(-3 * t)[:, None]
    p_d = np.tile(np.array([[100.0, 100.0], [200, 100], [200, 200], [100, 200]]), (n, 1, 1))
    p = p_d + 50 * decay[:, :, None] * np.array([[1.0, 1], [1, 1], [1, 1], [-1, 1]])
    return {"t": t, "e": decay * [1, 2, 0.1], "q_tilde": np.c_[1 - decay, decay, decay, decay],
            "twist": np.tile(decay, 6), "z_hat": np.full(n, np.nan), "p": p, "p_d": p_d,
            "V": 1e4 * np.exp(-6 * t)}


def _kept_figures(monkeypatch) -> dict:
    """The figures the plots save, by file name (saved as well)."""
    import armservo.sim.plots as plots

    figs = {}
    real = plots._save

    def keep(fig, path):
        figs[path.name] = fig
        return real(fig, path)

    monkeypatch.setattr(plots, "_save", keep)
    return figs


def test_plots_are_whole_readable_and_distinct(tmp_path, monkeypatch):
    import armservo.sim.plots as plots

    figs = _kept_figures(monkeypatch)
    files = plots.write_plots(tmp_path, _fake_log())
    assert {f.name for f in files} >= {"lyapunov.png", "pixel_error.png",
                                        "translation_error.png"}
    ly = figs["lyapunov.png"]
    ax = ly.axes[0]
    assert ax.get_yscale() == "log"
    ly.canvas.draw()
    box = ly.bbox
    lo, hi = ax.get_xlim()
    ticks = [lb for x, lb in zip(ax.get_xticks(), ax.get_xticklabels(), strict=True)
             if lo <= x <= hi]  # the ones drawn
    assert len(ticks) >= 3
    for text in (ax.title, ax.xaxis.label, *ticks):
        ext = text.get_window_extent()
        if text.get_text():
            assert box.x0 <= ext.x0 and ext.x1 <= box.x1 and box.y0 <= ext.y0 \
                and ext.y1 <= box.y1, text.get_text()
    lines = figs["pixel_error.png"].axes[0].get_lines()
    assert len({(ln.get_linestyle(), ln.get_marker()) for ln in lines}) == len(lines) == 4
    labels = [a.get_ylabel() for a in figs["translation_error.png"].axes]
    assert labels == ["e1 [px]", "e2 [px]", "e3 [1]"]


def _texts_outside(fig) -> list[str]:
    """The drawn texts of ``fig`` (titles, axis labels, tick labels in the limits, offset
    texts, legends) that reach past its edges."""
    fig.canvas.draw()
    box, out = fig.bbox, []
    for ax in fig.axes:
        texts = [ax.title, ax.xaxis.label, ax.yaxis.label, ax.xaxis.get_offset_text(),
                 ax.yaxis.get_offset_text()]
        for axis, (lo, hi) in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
            lo, hi = min(lo, hi), max(lo, hi)
            texts += [tick.label1 for tick in axis.get_major_ticks()
                      if lo <= tick.get_loc() <= hi]
        if ax.get_legend() is not None:
            texts += ax.get_legend().get_texts()
        for text in texts:
            if text.get_visible() and text.get_text():
                e = text.get_window_extent()
                if not (box.x0 <= e.x0 and e.x1 <= box.x1 and box.y0 <= e.y0
                        and e.y1 <= box.y1):
                    out.append(text.get_text())
    return out


def test_no_plot_label_leaves_the_figure(tmp_path, monkeypatch):
    """Fixed margins (no layout engine): the widest tick labels the signals give (negative
    small decimals, thousands of pixels, a depth estimate) still fit in every figure."""
    import armservo.sim.plots as plots

    figs = _kept_figures(monkeypatch)
    log = _fake_log()
    log["e"] = log["e"] * [-0.0125, 12345.6, -1e-5]
    log["twist"] = log["twist"] * [-0.01234, 0.5, -123.4, 1e-4, -0.0125, 9.87]
    log["z_hat"] = np.linspace(0.31234, 0.38765, len(log["t"]))
    log["p"] = log["p"] * 20.0  # pixels in the thousands
    files = plots.write_plots(tmp_path, log, z_star=0.35)
    assert len(files) == len(figs) == 8  # with the depth estimate
    bad = {name: t for name, fig in figs.items() if (t := _texts_outside(fig))}
    assert bad == {}


def test_a_plot_is_written_whole_or_not_at_all(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    import armservo.sim.plots as plots

    def torn(self, fname, **kw):  # the process dies half-way through the file
        Path(fname).write_bytes(b"\x89PNG half")
        raise OSError("killed")

    monkeypatch.setattr(Figure, "savefig", torn)
    with pytest.raises(OSError):
        plots.write_plots(tmp_path, _fake_log())
    assert list(tmp_path.iterdir()) == []  # no truncated PNG under its name, no temporary


# --- signals, in a real process ----------------------------------------------------------------
def _catches_sigterm(pid: int) -> bool:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) & (1 << (signal.SIGTERM - 1)))
    return False


def _start(args: list[str], **kw) -> subprocess.Popen:
    return subprocess.Popen([*CLI, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, **kw)


def _wait_until(cond, proc: subprocess.Popen, timeout: float = 600.0) -> None:
    t0 = time.monotonic()
    while not cond():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < timeout, "never happened"
        time.sleep(0.01)


def test_a_signal_before_the_folder_exists_exits_143_and_keeps_the_earlier_run(tmp_path,
                                                                              old_run):
    out = _copy(old_run, tmp_path / "run")
    before = (out / "summary.json").read_bytes()
    proc = _start(["arm-tracking", "--headless", "--quiet", "--out", str(out), "--overwrite"])
    _wait_until(lambda: _catches_sigterm(proc.pid), proc)  # first thing in main
    proc.send_signal(signal.SIGTERM)  # imports or teaching: nothing written yet
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert err.strip().splitlines() == ["armservo: interrupted (SIGTERM) before the run "
                                        "folder was created; nothing written"]
    assert (out / "summary.json").read_bytes() == before


@pytest.mark.parametrize("sig, rc, marker", [
    (signal.SIGTERM, 143, "translation_error.png"),  # during the plots
    (signal.SIGINT, 130, "signals/truth_000001.npy"),  # during the ground truth
])
def test_a_signal_during_post_processing_ends_interrupted_and_says_what_was_kept(
        tmp_path, sig, rc, marker):
    out = tmp_path / "run"
    proc = _start(["arm-tracking", "--headless", "--quiet", "--duration", "12", "--out",
                   str(out)])
    _wait_until(lambda: (out / marker).exists(), proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == rc, err
    assert "Traceback" not in err
    s = _summary(out)
    assert s["status"] == "interrupted" and s["signal"] == signal.Signals(sig).name
    assert s["interrupted_during"] == "post-processing" and s["ticks"] == 12001
    assert "replay" in s["lost"] and not (out / "replay.html").exists()
    assert s["kept"][0] == "summary.json" and "signals/ (ticks 0..12000)" in s["kept"]
    assert set(s["plots"]) == {p.name for p in out.glob("*.png")}
    assert len(s["plots"]) < 8 and not list(out.glob(".*.tmp"))
    if marker.startswith("signals"):
        assert any(x.startswith("truth (V, true errors) after ticks 0..") for x in s["lost"])
        assert s["plots"] == []


def test_a_signal_during_viewer_set_up_ends_interrupted_not_running(tmp_path, monkeypatch):
    import os

    from armservo.runner import run_scenario
    from armservo.viewer.session import ViewerSession

    real = ViewerSession.__init__

    def signalled(self, *a, **k):
        os.kill(os.getpid(), signal.SIGTERM)  # arrives while the viewer is drawn
        real(self, *a, **k)

    monkeypatch.setattr(ViewerSession, "__init__", signalled)
    s = run_scenario("ch3-regulation", duration=0.2, out=tmp_path / "r", replay=True,
                     progress=False, plots=False, headless=False, speed=0.0)  # live
    assert s["status"] == "interrupted" and s["signal"] == "SIGTERM"
    assert _summary(tmp_path / "r")["status"] == "interrupted" and s["ticks"] < 200
    assert "replay" in s["lost"] and not (tmp_path / "r" / "replay.html").exists()


def test_a_camera_too_large_to_render_is_refused_before_teaching(tmp_path, capsys):
    """Before the fix, target placement ran first: an infeasible folder (exit 3)."""
    big = tmp_path / "big.toml"
    big.write_text(ROBOT.read_text().replace("resolution = [640, 480]",
                                             "resolution = [200000, 200000]"))
    out = tmp_path / "never"
    rc, err = _main(["arm-regulation", *FAST, "--robot", str(big), "--features", "detect",
                     "--out", str(out)], capsys)
    assert rc == 2 and err.startswith("armservo: error: WorkLimitError: ") and "4096x4096" in err
    assert not out.exists()


def test_a_signal_during_teaching_is_an_interruption_not_an_infeasible_start(tmp_path):
    """Teaching turns the typed errors of its checks into FeasibilityError; a signal is no
    typed error (RunInterrupted is a BaseException), so it is never wrapped. Before the
    fix: exit 3, ``infeasible: ... RunInterrupted``."""
    out = tmp_path / "r"
    proc = subprocess.Popen([*CLI, "ch3-regulation", "--quiet", "--no-replay", "--duration",
                             "1", "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
    line = proc.stdout.readline()  # the viewer's URL comes before the teaching
    assert line.startswith("Meshcat viewer:"), line
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 130, err
    assert "infeasible" not in err and "Traceback" not in err
    if (out / "summary.json").exists():
        assert _summary(out)["status"] == "interrupted"


def test_a_signal_a_library_swallowed_is_still_acted_on_before_the_folder(tmp_path):
    """A library's bare ``except`` may catch the RunInterrupted that the CLI's early
    handler raised during the imports (the probe saw SIGTERM at 0.3 s end in exit 0):
    the run's own handling inherits the pending signal and stops before the folder."""
    import os

    from armservo.errors import RunInterrupted
    from armservo.interrupts import Interrupts
    from armservo.runner import run_scenario

    out = tmp_path / "never"
    with Interrupts() as early:
        try:
            os.kill(os.getpid(), signal.SIGTERM)  # raised in the handler, right here
        except BaseException:  # noqa: BLE001 - what a careless library does
            pass
        assert early.pending() == signal.SIGTERM
        with pytest.raises(RunInterrupted) as err:
            run_scenario("ch3-regulation", duration=0.2, out=out, replay=False,
                         progress=False, plots=False)
    assert err.value.signum == signal.SIGTERM and not out.exists()


def test_progress_bars_are_drawn_on_a_terminal_only(tmp_path):
    """A log file or a pipe gets no bar's carriage returns; a terminal gets the bars."""
    import fcntl
    import os
    import pty
    import struct
    import termios

    args = ["ch3-regulation", "--headless", "--no-replay", "--no-plots", "--duration", "0.3"]
    piped = subprocess.run([*CLI, *args, "--out", str(tmp_path / "piped")],
                           capture_output=True, text=True, timeout=300)
    assert piped.returncode == 0, piped.stderr
    assert "\r" not in piped.stderr and "tick/s" not in piped.stderr
    primary, secondary = pty.openpty()
    fcntl.ioctl(secondary, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    try:
        tty = subprocess.run([*CLI, *args, "--out", str(tmp_path / "tty")],
                             stdout=subprocess.DEVNULL, stderr=secondary, timeout=300)
        os.close(secondary)
        seen = b""
        while True:
            try:
                chunk = os.read(primary, 65536)
            except OSError:  # the terminal's other end is closed
                break
            if not chunk:
                break
            seen += chunk
    finally:
        os.close(primary)
    assert tty.returncode == 0
    assert b"tick/s" in seen and b"0/300" in seen  # the loop's bar
