"""Sweeps at scale: the kernels warmed once in the parent before several workers start,
and the task's worker and time span (for throughput measurements)."""

from __future__ import annotations

import os

import armservo.sweep.execute as execute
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
