"""Sweeps at scale: the kernels warmed once in the parent before several workers start,
and the task's worker and time span (for throughput measurements)."""

from __future__ import annotations

import os
import tempfile

import pytest

import armservo.sweep.execute as execute
from armservo.errors import ConfigError
from armservo.runner import warm_kernels
from armservo.sweep import run_sweep
from armservo.sweep.results import make_row
from armservo.sweep.runs import validate_runs
from armservo.sweep.spec import spec_from_dict
from armservo.sweep.task import run_task


def _spec(grid: dict, **sweep):
    return spec_from_dict({"sweep": {"scenario": "arm-regulation", "duration": 0.05, **sweep},
                           "grid": grid})


def test_warm_kernels_builds_each_kind_of_run_once(monkeypatch):
    monkeypatch.setattr(execute, "_WARMED", set())
    built: list = []
    monkeypatch.setattr("armservo.runner.warm_kernels",
                        lambda name, **kw: built.append((name, kw["robot"],
                                                         kw["start_scale"])) or 0)
    runs = validate_runs(_spec({"start_scale": [0.5, 1.0]}, robots=["ur5", "panda"]))
    res = execute.warm_kernels(runs)
    assert res["kinds"] == 2 and res["failed"] == 0
    assert built == [("arm-regulation", "ur5", 0.5), ("arm-regulation", "panda", 0.5)]
    assert execute.warm_kernels(runs)["kinds"] == 0  # once per process
    assert len(built) == 2


def test_a_run_that_cannot_be_built_is_skipped_for_the_next_of_its_kind(monkeypatch):
    monkeypatch.setattr(execute, "_WARMED", set())
    runs = validate_runs(_spec({"start_scale": [40.0, 1.0]}))  # 40: out of reach
    res = execute.warm_kernels(runs)
    assert res == {**res, "kinds": 1, "failed": 1}
    assert len(execute._WARMED) == 1


def test_the_parent_warms_before_several_workers_only(monkeypatch, tmp_path):
    calls: list = []
    monkeypatch.setattr(execute, "warm_kernels",
                        lambda runs, say=None: calls.append(len(runs)) or {})
    spec = _spec({"start_scale": [0.5, 1.0]})
    assert run_sweep(spec, tmp_path / "one", workers=1, progress=False)["status"] == 0
    assert calls == []
    assert run_sweep(spec, tmp_path / "two", workers=2, progress=False)["status"] == 0
    assert calls == [2]


def test_a_task_says_which_worker_ran_it_and_when():
    (run,) = validate_runs(_spec({"start_scale": [1.0]}))
    task = {"run_id": run.run_id, "argv": list(run.argv), "record": ["wall_time_s"],
            "keep": False, "run_dir": None, "scratch": None}
    res = run_task(task)
    assert res["error"] is None and res["worker"] == os.getpid()
    start, end = res["span"]
    assert start <= end and abs((end - start) - res["wall_s"]) < 0.05
    row = make_row(run, res, _spec({"start_scale": [1.0]}))
    assert "worker" not in row and "span" not in row  # not stored


def test_the_runner_warms_a_run_without_writing_anything(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tmp").mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    assert warm_kernels("arm-regulation", robot="ur5", duration=2.0) >= 0
    assert list(tmp_path.iterdir()) == [tmp_path / "tmp"]
    assert list((tmp_path / "tmp").iterdir()) == []  # its short run's folder is gone
    with pytest.raises(ConfigError, match="duration"):
        warm_kernels("arm-regulation", duration=-1.0)


def _bench():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "scripts" / "bench_sweep.py"
    spec = importlib.util.spec_from_file_location("bench_sweep", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_sweep_benchmark_leaves_out_each_workers_first_run():
    bench = _bench()
    assert len(validate_runs(bench.bench_spec(40))) == 40

    def r(worker, end):
        return {"worker": worker, "span": (end - 0.1, end), "wall_s": 0.1, "cpu_s": 0.05,
                "metrics": {"wall_time_s": 0.04}}

    results = [r(1, 3.0), r(1, 3.5), r(1, 4.0), r(2, 5.0), r(2, 5.25), r(2, 5.5)]
    rate, steady = bench.steady_rate(results)
    assert rate == 2 / 1.0 + 2 / 0.5 and len(steady) == 4
    assert bench._tick_fraction(steady) == pytest.approx(0.4)
    assert bench._median_cpu(steady) == 0.05
