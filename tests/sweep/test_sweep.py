"""``armservo sweep``: specs, the local pool and a Dask LocalCluster, resume, reports."""

from __future__ import annotations

import contextlib
import io
import json
import os
import shlex
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from armservo.cli import main as cli_main
from armservo.errors import ConfigError
from armservo.sweep import run_sweep
from armservo.sweep.results import VOLATILE_COLUMNS, RowStore
from armservo.sweep.runs import validate_runs
from armservo.sweep.spec import SweepSpecError, load_spec, spec_from_dict

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples" / "sweeps"
SMOKE = EXAMPLES / "smoke.toml"


def _strip(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in VOLATILE_COLUMNS} for r in rows]


def _rows(folder: Path) -> list[dict]:
    return pq.read_table(folder / "results.parquet").to_pylist()


def _spec(grid=None, random=None, **sweep):
    data = {"sweep": {"scenario": "ch3-regulation", "duration": 0.05, **sweep}}
    if grid is not None:
        data["grid"] = grid
    if random is not None:
        data["random"] = random
    return spec_from_dict(data)


# --- specs -------------------------------------------------------------------------------
@pytest.mark.parametrize("make, match", [
    (lambda: _spec(grid={"pixel_nois": [0.0, 1.0]}), "unknown parameter 'pixel_nois'"),
    (lambda: _spec(durration=2.0), "unknown parameter 'durration'"),
    (lambda: _spec(scenario="no-such-scenario"), "unknown scenario"),
    (lambda: _spec(grid={}), r"\[grid\] is empty"),
    (lambda: _spec(grid={"fps": []}), "non-empty list"),
    (lambda: _spec(grid={"pixel_noise": [-1.0]}), "pixel_noise must be"),
    (lambda: _spec(grid={"fps": [0.0, 30.0]}), "fps must be"),
    (lambda: _spec(grid={"quaternion_sign": [1, 2]}), "quaternion_sign must be"),
    (lambda: _spec(random={"seed": 1, "count": 0, "pixel_noise": {"uniform": [0, 1]}}),
     "count must be an integer > 0"),
    (lambda: _spec(random={"seed": 1, "count": -4, "pixel_noise": {"uniform": [0, 1]}}),
     "count must be an integer > 0"),
    (lambda: _spec(random={"seed": 1, "count": 4, "pixel_noise": {"uniform": [2.0, 1.0]}}),
     "invalid range"),
    (lambda: _spec(random={"seed": 1, "count": 4, "pixel_noise": {"uniform": [-1.0, 1.0]}}),
     "invalid range"),
    (lambda: _spec(random={"seed": 1, "count": 4, "fps": {"loguniform": [0.0, 60.0]}}),
     "loguniform needs lo > 0"),
    (lambda: _spec(random={"seed": 1, "count": 4, "fps": {"normal": [30.0, 5.0]}}),
     "give one of"),
    (lambda: _spec(grid={"fps": [30.0]}, fps=60.0), "given twice"),
    (lambda: _spec(success="final_pixel_error_px <= lots"), "success: cannot read"),
])
def test_spec_errors_are_typed(make, match):
    with pytest.raises(SweepSpecError, match=match):
        make()


@pytest.mark.parametrize("grid, match", [
    ({"gains.K_q": [1.0, 2.0]}, "unknown gain"),  # the law's names are listed
    ({"start_scale": [0.5, 1.0]}, "start_scale applies to the arm scenarios only"),
    ({"robot": ["ur5"]}, "free-flying"),
])
def test_runs_are_validated_before_anything_runs(tmp_path, grid, match):
    spec = _spec(grid=grid)
    with pytest.raises(SweepSpecError, match=match):
        validate_runs(spec)
    out = tmp_path / "never"
    with pytest.raises(SweepSpecError):
        run_sweep(spec, out, progress=False)
    assert not out.exists()
    assert issubclass(SweepSpecError, ConfigError)


def test_cli_refuses_a_bad_spec_file(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[sweep]\nscenario = "arm-regulation"\n[grid]\nstart_scal = [1.0]\n')
    assert cli_main(["sweep", str(bad), "--out", str(tmp_path / "out")]) == 2
    assert "SweepSpecError" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_examples_are_valid():
    counts = {p.stem: len(validate_runs(load_spec(p))) for p in EXAMPLES.glob("*.toml")}
    assert counts == {"smoke": 16, "calibration": 26, "noise": 135, "basin": 80}


def test_expansion_ids_seeds_and_commands():
    spec = load_spec(SMOKE)
    runs = spec.runs()
    assert len(runs) == 16 and len({r.run_id for r in runs}) == 16
    assert [r.index for r in runs] == list(range(16))
    again = spec_from_dict(tomllib.loads(SMOKE.read_text()))
    assert [r.run_id for r in again.runs()] == [r.run_id for r in runs]  # stable ids
    # per-run noise seeds, derived from the options: distinct, deterministic
    assert len({r.options["seed"] for r in runs}) == 16
    r = runs[5]
    assert r.options["start_scale"] == 1.0 and r.options["pixel_noise"] == 0.5
    assert r.command.startswith("armservo run arm-regulation --robot ur5 --duration 0.5 ")
    assert f"--seed {r.options['seed']}" in r.command and "--pixel-noise 0.5" in r.command
    # gains and negative values survive the command line
    g = _spec(grid={"gains.K_v": [2.0, 4.0]}, calibration_error=-2.0,
              scenario="ch6-calibration-error", gains={"K_w": [1.0, 2.0, 3.0]})
    cmd = g.runs()[1].command
    assert "--calibration-error=-2.0" in cmd and "--gain K_v=4.0" in cmd
    assert "--gain K_w=1.0,2.0,3.0" in cmd


def test_random_samples_are_seeded():
    def make(seed):
        return spec_from_dict({"sweep": {"scenario": "arm-regulation", "duration": 0.1},
                               "grid": {"pixel_noise": [0.0, 1.0]},
                               "random": {"seed": seed, "count": 5,
                                          "start_scale": {"uniform": [0.5, 2.0]},
                                          "fps": {"choice": [15, 30]}}})

    a, b, c = make(1).runs(), make(1).runs(), make(2).runs()
    assert len(a) == 10  # the grid x the samples
    assert [r.run_id for r in a] == [r.run_id for r in b]
    assert [r.run_id for r in a] != [r.run_id for r in c]
    s = [r.options["start_scale"] for r in a]
    assert all(0.5 <= x <= 2.0 for x in s) and len(set(s)) == 5
    assert s[:5] == s[5:]  # the same samples at every grid point
    assert {r.options["fps"] for r in a} <= {15.0, 30.0}
    assert validate_runs(make(1))


def test_row_store_sets_a_torn_line_aside(tmp_path):
    row = {"status": "finished", "outcome": "finished", "metrics": {}}
    store = RowStore(tmp_path)
    store.append({**row, "run_id": "a", "x": 1})
    store.append({**row, "run_id": "b", "x": 2})
    store.close()
    with open(store.path, "a") as fh:
        fh.write('{"run_id": "c", "x"')  # killed mid-write
    again = RowStore(tmp_path)
    assert list(again.load()) == ["a", "b"]
    assert again.problems == ["line 3: a torn last line (killed mid-write?): not JSON"]
    assert again.quarantine.read_text() == '{"run_id": "c", "x"\n'  # kept, not dropped
    again.append({**row, "run_id": "c", "x": 3})
    again.close()
    assert [json.loads(x)["run_id"] for x in store.path.read_text().splitlines()] == \
        ["a", "b", "c"]


# --- running -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def local_smoke(tmp_path_factory):
    """The 16-run smoke sweep on the local pool (2 processes)."""
    out = tmp_path_factory.mktemp("sweep") / "local"
    return out, run_sweep(SMOKE, out, workers=2, progress=False)


def test_local_pool_sweep(local_smoke):
    out, res = local_smoke
    assert res["status"] == 0 and res["ran"] == 16
    rows = _rows(out)
    assert len(rows) == 16 and len({r["run_id"] for r in rows}) == 16
    assert [r["index"] for r in rows] == list(range(16))
    assert {r["outcome"] for r in rows} == {"finished"}
    assert all(r["version"] for r in rows) and all(r["error"] is None for r in rows)
    assert rows[0]["final_pixel_error_px"] > 0 and rows[5]["measurement_rms_px"] > 0.5
    for r in rows:
        assert r["success"] == (r["final_pixel_error_px"] <= 100)
    assert len(pq.read_table(out / "results.parquet").schema) == \
        len((out / "results.csv").read_text().splitlines()[0].split(","))
    # the success table, by parameter and over the 4 x 4 grid
    md = (out / "summary.md").read_text()
    for s in (0.5, 1.0, 1.5, 2.0):
        k = sum(r["success"] for r in rows if r["start_scale"] == s)
        assert f"| {s:g} | {k / 4:.0%} ({k}/4) |" in md
    assert "## Success: `start_scale` x `pixel_noise`" in md
    for name in ("success_start_scale", "success_pixel_noise", "errors", "heatmap"):
        assert (out / "plots" / f"{name}.png").stat().st_size > 1000
    assert not (out / ".tmp").exists()  # the temporary run folders are gone
    # started again: nothing to run
    again = run_sweep(SMOKE, out, workers=2, progress=False)
    assert again["ran"] == 0 and len(_rows(out)) == 16


def test_dask_local_cluster_gives_identical_rows(local_smoke, tmp_path):
    out, _ = local_smoke
    res = run_sweep(SMOKE, tmp_path / "dask", local_cluster=2, progress=False)
    assert res["status"] == 0 and res["ran"] == 16
    assert _strip(_rows(tmp_path / "dask")) == _strip(_rows(out))


def test_dask_scheduler_address(tmp_path):
    """``--scheduler tcp://HOST:PORT``: a scheduler and 2 worker processes on loopback."""
    from distributed import LocalCluster

    spec = tmp_path / "ch3.toml"
    spec.write_text('[sweep]\nscenario = "ch3-regulation"\nduration = 0.3\n'
                    'success = "final_pixel_error_px <= 66"\n'
                    '[grid]\n"gains.K_v" = [2.0, 8.0]\npixel_noise = [0.0, 1.0]\n')
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        addr = cluster.scheduler_address
        assert addr.startswith("tcp://127.0.0.1:")
        assert cli_main(["sweep", str(spec), "--out", str(tmp_path / "dask"), "--scheduler",
                         addr, "--quiet"]) == 0
    assert cli_main(["sweep", str(spec), "--out", str(tmp_path / "local"), "--workers", "1",
                     "--quiet"]) == 0
    rows = _rows(tmp_path / "dask")
    assert len(rows) == 4 and [r["gains.K_v"] for r in rows] == [2.0, 2.0, 8.0, 8.0]
    assert rows[0]["robot"] == "free-flying" and "--gain K_v=8.0" in rows[2]["command"]
    assert _strip(rows) == _strip(_rows(tmp_path / "local"))


def test_a_row_is_reproduced_by_its_command(local_smoke, tmp_path):
    row = _rows(local_smoke[0])[6]  # start_scale 1, pixel noise 1
    assert row["pixel_noise"] == 1.0
    argv = shlex.split(row["command"])[1:]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert cli_main(argv + ["--out", str(tmp_path / "r"), "--json", "--quiet",
                                "--no-replay"]) == 0
    summary = json.loads(buf.getvalue().strip().splitlines()[-1])
    for k in ("final_pixel_error_px", "max_pixel_error_px", "final_rotation_error",
              "measurement_rms_px"):
        assert summary[k] == row[k]


def test_killed_sweep_resumes_exactly(local_smoke, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "armservo.cli", "sweep", str(SMOKE), "--out", str(out),
           "--workers", "2", "--quiet"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    rows_file = out / "rows.jsonl"
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and proc.poll() is None:
        if rows_file.exists() and len(rows_file.read_text().splitlines()) >= 3:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "stopped by SIGTERM" in err
    before = rows_file.read_text()
    k = len(before.splitlines())
    assert 3 <= k < 16
    assert len(_rows(out)) == k  # the tables hold what was recorded
    assert not (out / ".tmp").exists()

    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"16 runs, {k} recorded, {16 - k} to run" in done.stderr
    after = rows_file.read_text()
    assert after.startswith(before)  # the rows from before the kill are unchanged
    ids = [json.loads(x)["run_id"] for x in after.splitlines()]
    assert len(ids) == 16 and len(set(ids)) == 16
    assert _strip(_rows(out)) == _strip(_rows(local_smoke[0]))


def test_errors_are_recorded_and_calibration_findings(tmp_path):
    """The calibration spec reduced to k in {3, 4}, sign +1: converged at 3, lost at 4
    (the 200x200 image); rendered features on vanishing points raise at run time."""
    data = tomllib.loads((EXAMPLES / "calibration.toml").read_text())
    data["grid"] = {"calibration_error": [3.0, 4.0], "quaternion_sign": [1],
                    "features": ["exact", "detect"]}
    spec = spec_from_dict(data, name="calibration-k34")
    res = run_sweep(spec, tmp_path / "cal", workers=2, progress=False)
    assert res["status"] == 0
    rows = {(r["calibration_error"], r["features"]): r for r in _rows(tmp_path / "cal")}
    assert len(rows) == 4
    ok, lost = rows[(3.0, "exact")], rows[(4.0, "exact")]
    assert ok["status"] == "converged" and ok["final_pixel_error_px"] < 1e-3
    assert ok["duration_s"] == pytest.approx(10.0)
    assert lost["outcome"] == "stopped" and "200x200 image" in lost["status"]
    assert lost["duration_s"] < 1.0
    for k in (3.0, 4.0):
        r = rows[(k, "detect")]
        assert r["outcome"] == "error" and r["success"] is False
        assert r["error"].startswith("ConfigError") and "--features detect" in r["error"]
    md = (tmp_path / "cal" / "summary.md").read_text()
    assert "| 3 | 50% (1/2) |" in md and "| 4 | 0% (0/2) |" in md
    assert "| exact | 50% (1/2) |" in md and "| detect | 0% (0/2) |" in md
    assert "| 3 | 100% (1/1) | 0% (0/1) |" in md  # k x features
    assert "## Errors" in md
    assert (tmp_path / "cal" / "plots" / "heatmap.png").exists()
    # started again with --retry-errors: only the two errors run again
    again = run_sweep(spec, tmp_path / "cal", workers=1, progress=False, retry_errors=True)
    assert again["ran"] == 2 and len(_rows(tmp_path / "cal")) == 4
