"""Benchmark of a sweep's throughput: 2 s ``arm-regulation`` runs on 1 and 2 local workers.

A spec of ``--runs`` runs (the UR5, 2 s of ``arm-regulation``, exact pixels, a grid of
``start_scale``: one taught path, a different start for each run) runs on a local pool
of 1 worker, then of 2, as ``armservo sweep`` runs it: the kernels warmed once in this
process first (:func:`armservo.sweep.execute.warm_kernels`), each run a
:func:`~armservo.sweep.task.run_task` in a spawned worker with one BLAS thread.

- ``sweep_runs_per_s_1_worker``, ``sweep_runs_per_s_2_workers``: runs per second in
  steady state. A worker's first run is left out (it parses the robot model, loads the
  kernels and teaches the path); each worker's rate is its other runs over the time from
  the end of its first run to the end of its last, and the rates add up.
- ``sweep_speedup_2_workers``: their ratio.
- ``sweep_tick_fraction``: the share of a steady-state run's time (``run_task``'s
  ``wall_s``) that its closed loop takes (the summary's ``wall_time_s``: the ticks and
  the log's chunk writes), on 1 worker (``sweep_tick_fraction_2_workers`` on 2).
- ``sweep_cpu_s_per_run_1_worker``, ``..._2_workers``: the median CPU time of a
  steady-state run (its worker's ``time.process_time``): what the runs cost whatever
  else the machine runs.
- ``*_load``: the machine's load average (1, 5, 15 min, :func:`os.getloadavg`) at the end
  of each measurement. The machine may be shared: the numbers depend on it.

    python scripts/bench_sweep.py [--runs 40] [--json] [--save F]

``measure(runs)`` returns the same numbers to another script.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

__all__ = ["measure", "bench_spec", "steady_rate", "main"]

DURATION = 2.0


def bench_spec(runs: int = 40):
    """The benchmark's spec: ``runs`` 2 s ``arm-regulation`` runs on the UR5 over a grid of
    ``start_scale`` in [0.5, 1.5).

    Parameters
    ----------
    runs : int

    Returns
    -------
    SweepSpec
    """
    from armservo.sweep.spec import spec_from_dict

    scales = [round(0.5 + i / runs, 9) for i in range(runs)]
    return spec_from_dict({"sweep": {
        "name": "bench", "scenario": "arm-regulation", "robots": ["ur5"],
        "duration": DURATION, "record": ["final_pixel_error_px", "wall_time_s"],
        "success": "completed"}, "grid": {"start_scale": scales}})


def steady_rate(results: list[dict]) -> tuple[float, list[dict]]:
    """Runs per second in steady state, and the steady-state results.

    Parameters
    ----------
    results : list of dict
        :func:`~armservo.sweep.task.run_task` results (with ``worker`` and ``span``).

    Returns
    -------
    rate : float
        The sum over workers of (runs after the first) / (end of the last - end of the
        first); nan when no worker ran two.
    steady : list of dict
        The results of the runs after each worker's first.
    """
    by_worker: dict = {}
    for r in results:
        by_worker.setdefault(r["worker"], []).append(r)
    rate, steady = 0.0, []
    for rs in by_worker.values():
        rs.sort(key=lambda r: r["span"][1])
        if len(rs) < 2:
            continue
        rate += (len(rs) - 1) / (rs[-1]["span"][1] - rs[0]["span"][1])
        steady += rs[1:]
    return (rate if steady else float("nan")), steady


def _tick_fraction(steady: list[dict]) -> float:
    loop = sum(r["metrics"]["wall_time_s"] for r in steady)
    return loop / sum(r["wall_s"] for r in steady) if steady else float("nan")


def _median_cpu(steady: list[dict]) -> float:
    cpu = sorted(r["cpu_s"] for r in steady)
    return cpu[len(cpu) // 2] if cpu else float("nan")


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def _on_pool(runs: list, workers: int, scratch: str) -> tuple[list[dict], float]:
    """Every run on a fresh local pool of ``workers``; the results and the wall time."""
    from armservo.sweep.execute import LocalPool

    tasks = [{"run_id": r.run_id, "argv": list(r.argv),
              "record": ["final_pixel_error_px", "wall_time_s"], "keep": False,
              "run_dir": None, "scratch": scratch} for r in runs]
    pool = LocalPool(workers)
    try:
        t0 = time.perf_counter()
        futures = [pool.submit(t) for t in tasks]
        results = [f.result() for f in futures]
        wall = time.perf_counter() - t0
    finally:
        pool.shutdown()
    bad = [r["status"] for r in results if r["error"] or r["interrupted"]]
    if bad:
        raise RuntimeError(f"{len(bad)} benchmark runs failed: {bad[0]}")
    return results, wall


def measure(runs: int = 40) -> dict:
    """Measure a sweep of ``runs`` 2 s ``arm-regulation`` runs on 1 and on 2 workers.

    Parameters
    ----------
    runs : int
        Runs per measurement (at least 4: each worker's first is left out).

    Returns
    -------
    dict
        ``sweep_runs_per_s_1_worker``, ``sweep_runs_per_s_2_workers``,
        ``sweep_speedup_2_workers``, ``sweep_tick_fraction`` (and
        ``sweep_tick_fraction_2_workers``), each with its ``*_load`` (the load average
        after it), ``sweep_cpu_s_per_run_1_worker`` and ``..._2_workers`` (median CPU
        seconds of a steady-state run), ``sweep_wall_s_1_worker`` and
        ``sweep_wall_s_2_workers`` (every run, first ones included), ``warm_s`` (the
        kernels warmed in this process), ``runs``, ``duration_s`` and ``cpus``.
    """
    from armservo.sweep.execute import warm_kernels
    from armservo.sweep.runs import validate_runs

    if runs < 4:
        raise ValueError(f"runs must be >= 4, got {runs}")
    todo = validate_runs(bench_spec(runs))
    warm = warm_kernels(todo)
    out: dict = {"runs": runs, "duration_s": DURATION, "cpus": os.cpu_count(),
                 "warm_s": round(warm["seconds"], 3)}
    with tempfile.TemporaryDirectory(prefix="armservo-bench-sweep-") as scratch:
        res1, wall1 = _on_pool(todo, 1, scratch)
        rate1, steady1 = steady_rate(res1)
        out.update(sweep_runs_per_s_1_worker=round(rate1, 3),
                   sweep_runs_per_s_1_worker_load=_load(),
                   sweep_tick_fraction=round(_tick_fraction(steady1), 4),
                   sweep_tick_fraction_load=_load(),
                   sweep_cpu_s_per_run_1_worker=_median_cpu(steady1),
                   sweep_wall_s_1_worker=round(wall1, 3))
        res2, wall2 = _on_pool(todo, 2, scratch)
        rate2, steady2 = steady_rate(res2)
        out.update(sweep_runs_per_s_2_workers=round(rate2, 3),
                   sweep_runs_per_s_2_workers_load=_load(),
                   sweep_tick_fraction_2_workers=round(_tick_fraction(steady2), 4),
                   sweep_cpu_s_per_run_2_workers=_median_cpu(steady2),
                   sweep_wall_s_2_workers=round(wall2, 3))
    out["sweep_speedup_2_workers"] = round(rate2 / rate1, 3)
    out["sweep_speedup_2_workers_load"] = _load()
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its numbers (or ``--json``)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=40, help="runs per measurement")
    ap.add_argument("--json", action="store_true", help="print the result as JSON")
    ap.add_argument("--save", help="also write the JSON result to this file")
    args = ap.parse_args(argv)
    result = measure(args.runs)
    if args.save:
        with open(args.save, "w") as f:
            json.dump(result, f, indent=1)
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    for k, v in result.items():
        if not k.endswith("_load"):
            load = result.get(f"{k}_load")
            print(f"{k:34s} {v}" + (f"   (load average {load})" if load else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
