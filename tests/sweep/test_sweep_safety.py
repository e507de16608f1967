"""``armservo sweep`` and ``compare`` fail safely: names, work limits, folders, input files,
malformed rows, orphaned workers, and quiet Dask clusters (issue 17)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from armservo.cli import main as cli_main
from armservo.errors import OutputError, UnsafeOutputPathError, WorkLimitError
from armservo.sweep import run_sweep
from armservo.sweep.results import RowStore, make_row
from armservo.sweep.spec import (
    MAX_RUNS,
    SweepSpecError,
    SweepTooLargeError,
    count_runs,
    load_spec,
    spec_from_dict,
)

ROOT = Path(__file__).resolve().parents[2]
SMOKE = ROOT / "examples" / "sweeps" / "smoke.toml"
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
SCENE = ('[[obstacle]]\nname = "ball"\nshape = "sphere"\nradius = 0.05\n'
         'position = [1.0, 1.0, 1.0]\n')


def _cli(args: list[str], cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "armservo.cli", *args], cwd=cwd, env=ENV,
                          capture_output=True, text=True, timeout=timeout)


def _one_line_error(proc: subprocess.CompletedProcess, kind: str) -> str:
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"armservo: error: {kind}: "), proc.stderr
    return lines[0]


def _spec(**sweep):
    return spec_from_dict({"sweep": {"scenario": "ch3-regulation", "duration": 0.05,
                                     **sweep}, "grid": {"pixel_noise": [0.0, 1.0]}})


# --- names ---------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["../../../x", "/tmp/x", "a/b", "..", ".", ".hidden", "",
                                  "x\\y", "a\nb", "abc\n", "x" * 101, " padded"])
def test_a_name_is_a_name(name):
    with pytest.raises(SweepSpecError, match="plain folder name"):
        _spec(name=name)


def test_a_traversing_name_writes_nothing(tmp_path, monkeypatch, capsys):
    work = tmp_path / "a" / "b" / "c"
    work.mkdir(parents=True)
    spec = work / "evil.toml"
    spec.write_text('[sweep]\nscenario = "ch3-regulation"\nduration = 0.05\n'
                    'name = "../../../x"\n')
    monkeypatch.chdir(work)
    assert cli_main(["sweep", str(spec), "--quiet"]) == 2
    assert "SweepSpecError" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a", "b", "c", "evil.toml"]
    assert _spec(name="basin v2.1").name == "basin v2.1"


# --- work limits -----------------------------------------------------------------------------
def test_runs_are_counted_not_expanded():
    assert count_runs({"a": [0] * 100, "b": [0] * 10}, {"count": 100}) == MAX_RUNS == 100_000
    with pytest.raises(SweepTooLargeError, match="100,001 runs"):
        count_runs({"a": [0] * 100_001}, None)
    grid = {k: [float(i) for i in range(10)] for k in
            ("pixel_noise", "latency", "image_noise", "start_scale")}
    grid |= {"fps": [float(i + 1) for i in range(10)], "gains.K_v": [float(i + 1)
                                                                      for i in range(100)]}
    with pytest.raises(SweepTooLargeError, match=r"10,000,000 runs .*limit is 100,000") as e:
        spec_from_dict({"sweep": {"scenario": "arm-regulation"}, "grid": grid})
    assert isinstance(e.value, WorkLimitError) and isinstance(e.value, SweepSpecError)
    with pytest.raises(SweepTooLargeError, match="10,000,000 runs"):
        spec_from_dict({"sweep": {"scenario": "ch3-regulation"}, "random": {
            "seed": 1, "count": 10**7, "pixel_noise": {"uniform": [0.0, 1.0]}}})
    with pytest.raises(SweepTooLargeError, match=r"2 pixel_noise x 60,000 random"):
        spec_from_dict({"sweep": {"scenario": "ch3-regulation"},
                        "grid": {"pixel_noise": [0.0, 1.0]},
                        "random": {"seed": 1, "count": 60_000,
                                   "latency": {"uniform": [0.0, 0.1]}}})


def test_validation_builds_the_parser_once(monkeypatch):
    import armservo.run_parser
    from armservo.sweep import runs as sweep_runs

    built = []
    real = armservo.run_parser.build_run_parser
    monkeypatch.setattr(armservo.run_parser, "build_run_parser",
                        lambda: built.append(1) or real())
    sweep_runs._parser.cache_clear()
    try:
        spec = spec_from_dict({"sweep": {"scenario": "ch3-regulation", "duration": 0.05},
                               "grid": {"pixel_noise": [0.0, 0.5, 1.0],
                                        "latency": [0.0, 0.01]}})
        assert len(sweep_runs.validate_runs(spec)) == 6 and built == [1]
    finally:
        sweep_runs._parser.cache_clear()


def test_a_huge_dry_run_is_refused_at_once(tmp_path):
    spec = tmp_path / "huge.toml"
    spec.write_text('[sweep]\nscenario = "ch3-regulation"\n[random]\nseed = 1\n'
                    'count = 10000000\npixel_noise = {uniform = [0.0, 2.0]}\n')
    line = _one_line_error(_cli(["sweep", str(spec), "--dry-run"], tmp_path, timeout=60),
                           "SweepTooLargeError")
    assert "10,000,000 runs" in line and "100,000 runs per sweep" in line


# --- the output folder -----------------------------------------------------------------------
def test_unwritable_out_is_one_line_before_anything_runs(tmp_path, capsys):
    proc = _cli(["sweep", str(SMOKE), "--out", "/proc/armservo-x", "--quiet"], tmp_path)
    assert "/proc/armservo-x" in _one_line_error(proc, "OutputError")
    (tmp_path / "file").write_text("mine")
    for dry in ([], ["--dry-run"]):
        assert cli_main(["sweep", str(SMOKE), "--out", str(tmp_path / "file" / "sub"),
                         "--quiet", *dry]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("armservo: error: OutputError: ")
        assert "is a file" in err[0]
    assert (tmp_path / "file").read_text() == "mine"


def test_a_folder_that_holds_no_sweep_is_refused(tmp_path):
    mine = tmp_path / "mine"
    (mine / ".tmp").mkdir(parents=True)
    (mine / "notes.txt").write_text("keep")
    for dry in (True, False):
        with pytest.raises(UnsafeOutputPathError, match="holds no armservo sweep"):
            run_sweep(_spec(), mine, progress=False, dry_run=dry)
    assert sorted(p.name for p in mine.iterdir()) == [".tmp", "notes.txt"]
    with pytest.raises(OutputError, match="is a file"):
        run_sweep(_spec(), mine / "notes.txt", progress=False, dry_run=True)


# --- input files -------------------------------------------------------------------------------
def test_sweep_checks_scene_and_video_files_first(tmp_path, monkeypatch, capsys):
    specs = tmp_path / "specs"
    specs.mkdir()
    (specs / "scene.toml").write_text(SCENE)
    (specs / "broken.toml").write_text("[[obstacle]]\nshape = 'teapot'\n")
    monkeypatch.chdir(tmp_path)  # relative paths resolve against the spec's folder
    head = '[sweep]\nscenario = "arm-regulation"\nrobots = ["ur5"]\nduration = 0.05\n'
    cases = {"scene": ('scene = "missing.toml"\n', "scene: no such file"),
             "broken": ('scene = "broken.toml"\n', "scene: "),
             "video": ('desired_video = "missing.avi"\n', "desired_video: no such video"),
             "grid": ('[grid]\nscene = ["scene.toml", "nope.toml"]\n', "nope.toml")}
    for key, (line, match) in cases.items():
        spec = specs / f"{key}-spec.toml"
        spec.write_text(head + line)
        out = tmp_path / f"out-{key}"
        assert cli_main(["sweep", str(spec), "--out", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("armservo: error: SweepSpecError: ")
        assert match in err[0]
        assert not out.exists()
    good = specs / "good-spec.toml"
    good.write_text(head + 'scene = "scene.toml"\n')
    spec = load_spec(good)
    assert spec.fixed["scene"] == str(specs / "scene.toml")
    assert run_sweep(spec, tmp_path / "dry", dry_run=True)["runs"] == 1


def test_compare_refuses_a_missing_scene_up_front(tmp_path, capsys):
    out = tmp_path / "cmp"
    proc = _cli(["compare", "arm-regulation", "--scene", "missing.toml", "--out", str(out),
                 "--quiet"], tmp_path)
    assert "scene: no such file: missing.toml" in _one_line_error(proc, "ConfigError")
    assert not out.exists()
    (tmp_path / "broken.toml").write_text("[[obstacle]]\nshape = 'teapot'\n")
    broken = str(tmp_path / "broken.toml")
    assert cli_main(["compare", "arm-regulation", "--scene", broken, "--out", str(out),
                     "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("armservo: error: ConfigError: scene: ")
    assert broken in err[0] and not out.exists()


# --- malformed rows ------------------------------------------------------------------------
def test_malformed_rows_are_quarantined_not_fatal(tmp_path, capsys):
    spec = _spec(success="completed")
    runs = spec.runs()
    out = tmp_path / "sw"
    out.mkdir()
    result = {"status": "finished", "metrics": {"final_pixel_error_px": 1.5}, "version": "t"}
    good = [json.dumps(make_row(r, result, spec)) for r in runs]
    bad = [json.dumps({"run_id": runs[1].run_id, "metrics": {}}),  # no status
           json.dumps({**json.loads(good[0]), "metrics": [1, 2]}),  # metrics not a table
           "not json at all", "[1, 2]"]
    torn = '{"run_id": "abc", "sta'
    text = "\n".join(good + bad) + "\n" + torn
    (out / "rows.jsonl").write_text(text)
    # a dry run reads, warns and changes nothing
    res = run_sweep(spec, out, dry_run=True, progress=False)
    assert res["done"] == 2 and res["message"].endswith(f"0 to run in {out}")
    assert (out / "rows.jsonl").read_text() == text
    assert not (out / "rows.quarantine.jsonl").exists()
    assert "5 line(s) that are not rows skipped" in capsys.readouterr().err
    # the resume quarantines them, keeps the good rows and runs nothing
    res = run_sweep(spec, out, progress=False)
    assert res["status"] == 0 and res["ran"] == 0 and res["done"] == 2
    err = capsys.readouterr().err
    assert "5 line(s) that are not rows moved to" in err and "status is missing" in err
    assert "metrics is [1, 2], not a table" in err
    assert (out / "rows.quarantine.jsonl").read_text() == "\n".join(bad + [torn]) + "\n"
    assert (out / "rows.jsonl").read_text() == "\n".join(good) + "\n"
    assert [r["final_pixel_error_px"] for r in res["rows"]] == [1.5, 1.5]
    assert all(r["success"] for r in res["rows"])


def test_row_store_keeps_a_complete_last_line_without_newline(tmp_path):
    row = {"run_id": "a", "status": "finished", "outcome": "finished", "metrics": {}}
    (tmp_path / "rows.jsonl").write_text(json.dumps(row))
    store = RowStore(tmp_path)
    assert list(store.load()) == ["a"] and store.problems == []
    store.append({**row, "run_id": "b"})
    store.close()
    assert [json.loads(x)["run_id"] for x in store.path.read_text().splitlines()] == ["a", "b"]


# --- workers die with the sweep ------------------------------------------------------------
def _children(pid: int) -> dict[int, str]:
    out = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out[int(d.name)] = cmd
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has exited (nobody reaps orphans in some containers)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigkill_of_the_sweep_leaves_no_worker(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "armservo.cli", "sweep", str(SMOKE),
                             "--out", str(tmp_path / "sw"), "--workers", "2", "--quiet"],
                            cwd=tmp_path, env=ENV, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        kids: dict = {}
        while time.monotonic() < deadline and proc.poll() is None:
            kids = _children(proc.pid)
            if sum("spawn_main" in c for c in kids.values()) >= 2:
                break
            time.sleep(0.05)
        workers = [p for p, c in kids.items() if "spawn_main" in c]
        assert len(workers) == 2, kids
        assert any("resource_tracker" in c for c in kids.values()), kids
        time.sleep(1.0)  # a worker in its run, or still starting
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    left = list(kids)
    for _ in range(200):  # 20 s at most
        left = [p for p in left if _alive(p)]
        if not left:
            break
        time.sleep(0.1)
    assert left == [], {p: kids[p][:80] for p in left}


# --- a quiet Dask cluster ----------------------------------------------------------------
def _listening(pid: int) -> set[int]:
    """The TCP ports process ``pid`` listens on."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            link = os.readlink(fd)
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(link[8:-1])
    ports = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            f = line.split()
            if f[3] == "0A" and f[9] in inodes:  # LISTEN
                ports.add(int(f[1].rsplit(":", 1)[1], 16))
    return ports


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_local_cluster_serves_no_http_and_does_not_profile():
    from armservo.sweep.cluster import DaskCluster

    before = _listening(os.getpid())
    dc = DaskCluster(local=1)
    try:
        info = dc.client.scheduler_info()
        assert "dashboard" not in info["services"]
        (w_addr, w), = info["workers"].items()
        assert "dashboard" not in w.get("services", {})
        port = {a: int(a.rsplit(":", 1)[1]) for a in (dc.cluster.scheduler_address, w_addr,
                                                       w["nanny"])}
        # this process: the scheduler and the nanny; the worker: its own port; no 8787
        assert _listening(os.getpid()) - before == {port[dc.cluster.scheduler_address],
                                                    port[w["nanny"]]}
        assert _listening(dc.client.run(os.getpid)[w_addr]) == {port[w_addr]}
        profiled = dc.client.run(lambda dask_worker: sorted(
            k for k in dask_worker.periodic_callbacks if k.startswith("profile")))
        assert profiled == {w_addr: []}
        assert all(a.startswith("tcp://127.0.0.1:") for a in port)
    finally:
        dc.shutdown()
