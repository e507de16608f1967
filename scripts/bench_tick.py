"""Benchmark of the control tick on the UR5: the QP resolver alone and the whole tick.

The whole tick is: forward kinematics and camera pose, synthetic projection,
homography, decomposition, controller (3-19)/(3-21)/(3-22), QP, integration.
Baselines run in the same process: the same QP through ``qpsolvers.solve_qp`` (which
sets the problem up on every call), and the whole tick with that resolver.

    python scripts/bench_tick.py [--robot ur5] [--ticks 3000] [--json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from armservo.robot import VelocityResolver
from armservo.scenarios import REGISTRY, ScenarioOptions
from armservo.sim.loop import measure


def _stats(samples: list[float]) -> tuple[float, float]:
    a = np.asarray(samples) * 1e6
    return float(np.median(a)), float(np.percentile(a, 99))


def bench_resolver(resolver: VelocityResolver, q: np.ndarray, twists: np.ndarray) -> list[float]:
    """Time ``resolver.solve`` (Jacobian included) over a set of twists."""
    out = []
    for tw in twists:
        t0 = time.perf_counter()
        resolver.solve(q, tw)
        out.append(time.perf_counter() - t0)
    return out


def bench_tick(name: str, robot: str, ticks: int, solver: str) -> list[float]:
    """Time the whole closed-loop tick of an arm scenario."""
    built = REGISTRY[name].build(ScenarioOptions(robot=robot, duration=ticks * 1e-3 + 1,
                                                 solver=solver))
    plant, camera, controller = built.plant, built.camera, built.controller
    out = []
    dt = 1e-3
    for k in range(ticks):
        t0 = time.perf_counter()
        T_wc, X, D = plant.sense(k * dt)  # kinematics
        p = measure(camera, T_wc, X, D)  # projection
        plant.apply(controller.update(p, k * dt, dt).twist, dt)  # controller, QP, integrate
        out.append(time.perf_counter() - t0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--robot", default="ur5")
    ap.add_argument("--ticks", type=int, default=3000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    built = REGISTRY["arm-tracking"].build(ScenarioOptions(robot=args.robot, duration=1.0))
    robot = built.plant.body.robot
    rng = np.random.default_rng(0)
    twists = rng.normal(size=(args.ticks, 6)) * 0.05
    q = built.plant.q.copy()
    fast = VelocityResolver(robot, robot.camera_frame_id, 1e-3, solver="daqp")
    generic = VelocityResolver(robot, robot.camera_frame_id, 1e-3, solver="qpsolvers:daqp")
    bench_resolver(fast, q, twists[:200])  # warm up
    res = {
        "resolver": _stats(bench_resolver(fast, q, twists)),
        "resolver_baseline_qpsolvers_daqp": _stats(bench_resolver(generic, q, twists)),
        "tick": _stats(bench_tick("arm-tracking", args.robot, args.ticks, "daqp")),
        "tick_baseline_qpsolvers_daqp": _stats(
            bench_tick("arm-tracking", args.robot, args.ticks, "qpsolvers:daqp")),
    }
    out = {"robot": args.robot, "ticks": args.ticks,
           "resolver_median_us": res["resolver"][0], "resolver_p99_us": res["resolver"][1],
           "tick_median_us": res["tick"][0], "tick_p99_us": res["tick"][1],
           "baseline_resolver_median_us": res["resolver_baseline_qpsolvers_daqp"][0],
           "baseline_resolver_p99_us": res["resolver_baseline_qpsolvers_daqp"][1],
           "baseline_tick_median_us": res["tick_baseline_qpsolvers_daqp"][0],
           "baseline_tick_p99_us": res["tick_baseline_qpsolvers_daqp"][1]}
    if args.json:
        print(json.dumps(out))
        return
    print(f"{'':40s} {'median us':>10s} {'p99 us':>10s}")
    print(f"robot: {args.robot}, {args.ticks} samples each")
    for k, (med, p99) in res.items():
        print(f"{k:40s} {med:10.1f} {p99:10.1f}")


if __name__ == "__main__":
    main()
