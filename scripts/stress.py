"""Stress armservo at full counts and print one table: every cell must be 0.

- 1,000 randomized resolver episodes per robot and solver, with limits active;
- 10,000 fuzzed cases of the measurement path (pixels, homographies, intrinsics, t, dt);
- 100 randomized closed-loop runs per robot;
- interruption (SIGINT, SIGTERM) and disk-full trials of ``armservo run`` (the disk
  trials need root, to mount tmpfs disks of given sizes).

The CI runs the same functions at small counts (``tests/test_stress.py``).

    python scripts/stress.py [--scale 1.0] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from armservo.stress.closed_loop import closed_loop_runs, fault_trials
from armservo.stress.measurement import fuzz_measurement
from armservo.stress.resolver import resolver_episodes

COLUMNS = ("violations", "untyped_errors", "nan_outputs", "poisoned_controllers", "lost_data")


def _row(name: str, res: dict, cases: str, secs: float) -> dict:
    viol = res.get("violations", 0) + res.get("position_violations", 0) \
        + res.get("velocity_violations", 0)
    return {"trial": name, "cases": cases, "seconds": round(secs, 1), "violations": viol,
            "untyped_errors": res.get("untyped_errors", 0),
            "nan_outputs": res.get("nan_outputs", 0),
            "poisoned_controllers": res.get("poisoned_controllers", 0),
            "lost_data": res.get("lost_data", 0), "examples": res.get("examples", [])}


def main(argv: list[str] | None = None) -> int:
    """Run every trial; exit 1 if any cell is not 0."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scale", type=float, default=1.0, help="multiply every count")
    ap.add_argument("--robots", nargs="+", default=["ur5", "panda"])
    ap.add_argument("--json", help="also write the rows to this file")
    args = ap.parse_args(argv)
    n = lambda k: max(1, int(round(k * args.scale)))  # noqa: E731
    rows = []
    for robot in args.robots:
        for solver in ("daqp", "osqp"):
            t0 = time.perf_counter()
            r = resolver_episodes(robot, solver, n(1000), seed=1)
            rows.append(_row(f"resolver {robot} {solver}", r,
                             f"{r['episodes']} episodes, {r['steps']} steps",
                             time.perf_counter() - t0))
            print(rows[-1]["trial"], "done", file=sys.stderr)
    t0 = time.perf_counter()
    r = fuzz_measurement(n(10000), seed=2)
    rows.append(_row("measurement path", r, f"{r['cases']} cases", time.perf_counter() - t0))
    print("measurement done", file=sys.stderr)
    for robot in args.robots:
        t0 = time.perf_counter()
        r = closed_loop_runs(robot, n(100), seed=3)
        rows.append(_row(f"closed loop {robot}", r, f"{r['runs']} runs, {r['ticks']} ticks",
                         time.perf_counter() - t0))
        print(rows[-1]["trial"], "done", r["statuses"], file=sys.stderr)
    t0 = time.perf_counter()
    r = fault_trials(n(20), n(20), seed=4)
    rows.append(_row("interrupts and full disks", r,
                     f"{r['interrupt_trials']} interrupts, {r['disk_trials']} disks",
                     time.perf_counter() - t0))
    head = f"| trial | cases | {' | '.join(COLUMNS)} | s |"
    print(head)
    print("|---" * (len(COLUMNS) + 3) + "|")
    for row in rows:
        print(f"| {row['trial']} | {row['cases']} | "
              + " | ".join(str(row[c]) for c in COLUMNS) + f" | {row['seconds']} |")
    bad = [r for r in rows if any(r[c] for c in COLUMNS)]
    for r in bad:
        print(f"{r['trial']}: {r['examples']}", file=sys.stderr)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
