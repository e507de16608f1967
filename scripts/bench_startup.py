"""Start-up time of the ``armservo`` command, as ratios measured in one run (issue 17).

Measures, interleaved (A B C D E, A B C D E, ...), the wall time of:

- ``numpy_import``: ``python -c "import numpy"``;
- ``usage_error``: ``armservo run ch3-trackin`` (an unknown scenario, exit 2);
- ``config_error``: ``armservo run ch3-tracking --duration -1`` (exit 2);
- ``imports``: ``python -c "import pinocchio, numba, cv2"``;
- ``cached_run``: ``armservo run ch3-tracking --headless --no-replay --duration 0.1
  --out <tmp>`` (and ``--no-plots`` when the command has it), after one untimed run that
  fills the kernel cache;

and prints their medians, the one-minute load average beside each sample, and the
ratios ``usage_error_over_numpy_import``, ``config_error_over_numpy_import`` and
``cached_start_over_imports`` (targets: at most 2 each). Timings move by tens of percent
between runs on a loaded machine: compare the ratios, not the seconds.

Usage::

    python scripts/bench_startup.py [--json] [--repeat N]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET = 2.0  # each ratio at most this


def armservo_command() -> list[str]:
    """The ``armservo`` console script beside this Python, else ``python -m armservo.cli``."""
    script = Path(sys.executable).with_name("armservo")
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    return [sys.executable, "-m", "armservo.cli"]


def has_no_plots(cmd: list[str]) -> bool:
    """Whether ``armservo run`` accepts ``--no-plots``."""
    out = subprocess.run([*cmd, "run", "--help"], capture_output=True, text=True)
    return "--no-plots" in out.stdout


def _timed(argv: list[str], expect: int) -> tuple[float, float]:
    """Wall time of one process, s, and the load average when it started."""
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    r = subprocess.run(argv, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != expect:
        raise SystemExit(f"bench_startup: {' '.join(argv)} exited {r.returncode}, expected "
                         f"{expect}:\n{r.stderr.strip()}")
    return wall, load


def measure(repeat: int) -> dict:
    """Run every measurement ``repeat`` times, interleaved; the medians and the ratios."""
    cmd, py = armservo_command(), sys.executable
    tmp = Path(tempfile.mkdtemp(prefix="armservo-bench-startup-"))
    try:
        run = [*cmd, "run", "ch3-tracking", "--headless", "--no-replay", "--duration", "0.1"]
        no_plots = has_no_plots(cmd)
        if no_plots:
            run.append("--no-plots")
        _timed([*run, "--out", str(tmp / "warm-up")], 0)  # fills the kernel cache
        cases = {
            "numpy_import": ([py, "-c", "import numpy"], 0),
            "usage_error": ([*cmd, "run", "ch3-trackin"], 2),
            "config_error": ([*cmd, "run", "ch3-tracking", "--duration", "-1"], 2),
            "imports": ([py, "-c", "import pinocchio, numba, cv2"], 0),
            "cached_run": (run, 0),
        }
        samples: dict[str, list[tuple[float, float]]] = {k: [] for k in cases}
        loop_s: list[float] = []
        for i in range(repeat):
            for name, (argv, expect) in cases.items():
                out = tmp / f"run-{i}"
                samples[name].append(_timed([*argv, "--out", str(out)] if name == "cached_run"
                                            else argv, expect))
                if name == "cached_run":
                    loop_s.append(json.loads((out / "summary.json").read_text())["wall_time_s"])
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    med = {k: statistics.median(w for w, _ in v) for k, v in samples.items()}
    ratios = {
        "usage_error_over_numpy_import": med["usage_error"] / med["numpy_import"],
        "config_error_over_numpy_import": med["config_error"] / med["numpy_import"],
        "cached_start_over_imports": med["cached_run"] / med["imports"],
    }
    return {
        "repeat": repeat,
        "cached_run_command": " ".join(["armservo", *run[len(cmd):], "--out", "<tmp>"]),
        "measurements": {k: {"median_s": round(med[k], 4),
                             "samples_s": [round(w, 4) for w, _ in v],
                             "load_avg_1min": [round(a, 2) for _, a in v]}
                         for k, v in samples.items()},
        "cached_run_loop_wall_s_median": round(statistics.median(loop_s), 4),
        **{k: round(v, 3) for k, v in ratios.items()},
        "target": TARGET,
        "met": {k: v <= TARGET for k, v in ratios.items()},
    }


def main(argv: list[str] | None = None) -> int:
    """Entry point: print the measurements (``--json``: as JSON)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true", help="print the result as JSON")
    ap.add_argument("--repeat", type=int, default=5, help="samples of each (default 5)")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error("--repeat must be at least 1")
    res = measure(args.repeat)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    for name, m in res["measurements"].items():
        loads = ", ".join(f"{a:.2f}" for a in m["load_avg_1min"])
        print(f"{name:14s} median {m['median_s']:7.3f} s   (load avg {loads})")
    print(f"loop of the cached run (summary wall_time_s): {res['cached_run_loop_wall_s_median']}"
          " s")
    for k in ("usage_error_over_numpy_import", "config_error_over_numpy_import",
              "cached_start_over_imports"):
        print(f"{k:32s} {res[k]:6.2f}  (target <= {TARGET:g}: "
              f"{'met' if res['met'][k] else 'NOT met'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
