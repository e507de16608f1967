"""Benchmark of the control tick against the C calls it cannot avoid (the floor).

In one process, after a warm-up, interleaved round by round (so that a slow moment of
the machine hits every measurement alike), on the UR5 and the Panda:

- the whole compiled arm tick of ``arm-tracking`` (kinematics, projection, the
  reconstruction, the controller (3-19)/(3-21)/(3-22), the QP set-up, daqp, the
  post-step, ``pinocchio.integrate``, the clamp and the log row);
- the free-flying tick of ``ch3-tracking``;
- the resolver (``VelocityResolver.solve``, kinematics included);
- two floors, each call timed alone. The lean floor is the C calls a tick must make:
  the frame's Jacobian in one call (``pinocchio.computeFrameJacobian``), the compiled
  4-point homography the tick calls (``homography_to_reference``), the QP as it needs it
  (the compiled closed form when no bound binds, else ``daqp.solve``) and ``q + v dt`` on
  a Euclidean arm (else ``pinocchio.integrate``). The old floor, kept beside it so the
  change is visible: the joint Jacobians with the frame's pose and Jacobian, daqp on
  every QP, ``cv2.getPerspectiveTransform`` and ``pinocchio.integrate``;
- ``pink.solve_ik`` and ``mink.solve_ik`` on the same twists and the same bounds
  (``limits=[ConfigurationLimit, VelocityLimit]``, the robot's speed limits), each with
  its target update, interleaved sample by sample with the resolver (benchmark extras:
  ``pip install -e ".[bench]"``);
- ``paths``: every law and sensor mode on the arm (the scenario's tick, compiled when
  it runs compiled, else the Python tick), each with its median, p99, the lean floor
  and the ratio;
- ``allocations_per_tick``: numba's heap allocations per tick of every compiled path
  (a subprocess with ``NUMBA_NRT_STATS=1``), split into ``boundary_allocations_per_tick``
  (one wrapper for each array that Python passes to the tick's compiled entry points)
  and ``kernel_allocations_per_tick`` (the rest: the kernels' own arrays and, on a path
  whose law is not fused into the tick, the wrappers of the arrays passed to its sense,
  law and command kernels one by one).

Medians and 99th percentiles in microseconds, and the ratios of the targets. Also the
wall time of 10 s of ``ch3-tracking`` at 1 kHz (the closed loop, without replay and
plots; its build reported beside) and of a cached ``armservo run`` start.

    python scripts/bench_tick.py [--samples 6000] [--rounds 20] [--json] [--save F] [--cold]
    python scripts/bench_tick.py --load F --readme README.md   # the README's table

``--readme`` rewrites the table between the ``<!-- bench:start -->`` and
``<!-- bench:end -->`` markers of the README from the results, with the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np
import pinocchio as pin

from armservo._jit import entry_point
from armservo.geometry.projective import homography_to_reference, reference_basis
from armservo.robot import ResolverResult, VelocityResolver, load_robot
from armservo.robot.qp_kernels import qp_unconstrained
from armservo.scenarios import REGISTRY, ScenarioOptions
from armservo.sim.log import SignalLog
from armservo.sim.loop import CompiledTick, _python_tick, log_shapes, run_closed_loop
from armservo.sim.sensor import SensorOptions

DT = 1e-3


def _stats(samples) -> tuple[float, float]:
    a = np.asarray(samples, dtype=float) * 1e6
    return float(np.median(a)), float(np.percentile(a, 99))


def _timed(fn, args_list, out: list) -> None:
    clock = time.perf_counter
    for args in args_list:
        t0 = clock()
        fn(*args)
        out.append(clock() - t0)


class TickBench:
    """A scenario's tick, run block by block (one timing per tick): the compiled tick
    when the run takes it, else the Python tick (a sensor, a Python law)."""

    def __init__(self, name: str, robot: str | None, ticks: int, secondary: str = "none",
                 **options):
        opts = ScenarioOptions(robot=robot, duration=ticks * DT + 1.0,
                               secondary=secondary if robot else None, **options)
        self.built = REGISTRY[name].build(opts)
        b = self.built
        self.n = int(round(b.duration / DT))
        self.sensor = b.sensor
        self.log = SignalLog(self.n + 1, log_shapes(b.plant, b.controller, b.sensor))
        self.compiled = CompiledTick.senses(b.sensor) and CompiledTick.supports(
            b.plant, b.camera, b.controller)
        self.fast = CompiledTick(b.plant, b.camera, b.controller, self.log, b.sensor) \
            if self.compiled else None
        if self.fast is not None:
            self.fast.load()
        self.k = 0

    def block(self, count: int, out: list) -> None:
        if self.fast is None:
            b, clock = self.built, time.perf_counter
            for k in range(self.k, self.k + count):
                t0 = clock()
                _python_tick(b.plant, b.camera, b.controller, self.log, k, k * DT, DT, False,
                             self.sensor)
                out.append(clock() - t0)
            self.k += count
            return
        timer = np.empty(count)
        k, status = self.fast.run(self.k, self.k + count, self.n, DT, timer)
        if status != 0:
            raise RuntimeError(f"the benchmark run failed at tick {k} (status {status})")
        self.k = k
        out.extend(timer.tolist())


# every law and sensor mode on the arm: (name, scenario, options)
PATHS = [
    ("ch3.3 camera-in-hand", "arm-tracking", {}),
    ("ch3.4 camera-to-hand", "arm-eye-to-hand", {}),
    ("ch4 daisy chain", "arm-daisy-chain", {}),
    ("ch5 catadioptric", "arm-catadioptric", {}),
    ("ch6 calibration error", "arm-calibration-error", {}),
    ("ch7 uncalibrated", "arm-uncalibrated", {}),
    ("ibvs", "arm-tracking", {"controller": "ibvs"}),
    ("pbvs", "arm-tracking", {"controller": "pbvs"}),
    ("2.5d", "arm-tracking", {"controller": "2.5d"}),
    ("sensor fps 30, noise 0.5 px", "arm-tracking",
     {"sensor": SensorOptions(fps=30.0, pixel_noise=0.5)}),
    ("sensor latency 20 ms", "arm-tracking", {"sensor": SensorOptions(latency=0.02)}),
    ("rendered, detect, fps 30", "arm-tracking",
     {"sensor": SensorOptions(features="detect", fps=30.0)}),
    ("arm-obstacle (collision rows)", "arm-obstacle", {}),
]


class ResolverBench:
    """The resolver, the floor, pink and mink on the same states and twists."""

    def __init__(self, robot_name: str, samples: int, with_libs: bool):
        import cv2
        import daqp

        self.robot = robot = load_robot(robot_name)
        self.fid = fid = robot.camera_frame_id
        rng = np.random.default_rng(0)
        b = robot.bounded_q_idx
        self.states = []
        for _ in range(samples):  # random states about home, inside the limits
            q = pin.integrate(robot.model, robot.q_home, rng.normal(size=robot.nv) * 0.2)
            q[b] = np.clip(q[b], robot.q_min[b] + 1e-3, robot.q_max[b] - 1e-3)
            self.states.append(q)
        self.twists = [rng.normal(size=6) * 0.05 for _ in range(samples)]
        self.res = VelocityResolver(robot, fid, DT, solver="daqp")
        self.out = ResolverResult.empty(robot.nv)  # the 1 kHz loop's way: no allocation
        # the QP of each state, for the floors: daqp (old), closed form or daqp (lean)
        res, self.qps, self.lean_qps = self.res, [], []
        closed = entry_point(qp_unconstrained, res.P, res.wd, res.C)
        for q, tw in zip(self.states, self.twists, strict=True):
            res.solve(q, tw)
            self.qps.append((res.H.copy(), res.f.copy(), res.A0, res.ub.copy(), res.lb.copy(),
                             res.sense))
            P, wd = res.P.copy(), res.wd.copy()
            self.lean_qps.append((closed, (P, wd, res.C.copy())) if closed(P, wd, res.C)
                                 else (daqp.solve, self.qps[-1]))
        self.closed_fraction = float(np.mean([f is closed for f, _ in self.lean_qps]))
        self.daqp = daqp.solve
        src = np.float32([[0, 0], [1, 0], [1, 1], [0, 1]])
        self.hom = [(src, (src * 200 + rng.uniform(0, 50, (4, 2))).astype(np.float32))
                    for _ in range(samples)]
        self.cv2 = cv2
        # the tick's own homography: 4 normalized points against a fixed reference
        m_ref = np.column_stack((src.astype(float) - 0.5, np.ones(4)))
        _, T_ref, C_ref = reference_basis(m_ref, True)
        cur = [np.column_stack((m_ref[:, :2] + rng.uniform(-0.05, 0.05, (4, 2)), np.ones(4)))
               for _ in range(samples)]
        self.hom_c = entry_point(homography_to_reference, m_ref, T_ref, C_ref, cur[0], True)
        self.hom_args = [(m_ref, T_ref, C_ref, m, True) for m in cur]
        self.v = [rng.normal(size=robot.nv) * 1e-3 for _ in range(samples)]
        self.q_next = np.empty(robot.nq)
        self.pink = self._pink() if with_libs else None
        self.mink = self._mink() if with_libs else None
        self.backends = self._backends(with_libs)

    def _backends(self, with_mink: bool) -> dict:
        """The other resolvers of a run (issue 10): the mink backend, the pinocchio
        backend with collision rows (a pole 0.15 m from the elbow at home, within the
        dampers' influence on every state), and the hierarchical null-space stage."""
        from armservo.robot.backends import make_resolver
        from armservo.robot.obstacles import CollisionSettings, Obstacle, Scene
        from armservo.scenarios.arms import elbow_joint

        robot, fid = self.robot, self.fid
        robot.forward(robot.q_home)
        x, y, z = robot.data.oMi[elbow_joint(robot)].translation
        pole = Obstacle("pole", "cylinder", (0.03, float(z)),
                        pin.SE3(np.eye(3), np.array([x, y + 0.15, 0.5 * z])))
        scene = Scene((pole,), CollisionSettings(d_influence=0.3))
        out = {"collision": make_resolver(robot, fid, DT, secondary="none", scene=scene)}
        if robot.nv > 6:
            out["secondary"] = make_resolver(robot, fid, DT, secondary="posture")
        if with_mink:
            out["mink_backend"] = make_resolver(robot, fid, DT, backend="mink",
                                                secondary="none")
        return out

    def _fk_lean(self, q):
        return pin.computeFrameJacobian(self.robot.model, self.robot.data, q, self.fid, pin.LOCAL)

    def _integrate_lean(self, q, v):
        if self.robot.euclidean:
            return np.add(q, v, out=self.q_next)
        return pin.integrate(self.robot.model, q, v)

    def _fk(self, q):
        m, d, fid = self.robot.model, self.robot.data, self.fid
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacement(m, d, fid)
        return pin.getFrameJacobian(m, d, fid, pin.LOCAL)

    def _pink(self):
        import pink
        from pink.tasks import FrameTask

        robot = self.robot
        from pink.limits import ConfigurationLimit, VelocityLimit

        robot = self.robot
        conf = pink.Configuration(robot.model, robot.model.createData(), robot.q_home)
        task = FrameTask("armservo_camera", position_cost=1.0, orientation_cost=1.0)
        # the resolver's bounds: the position limits at gain 1, the robot's speed limits
        limits = [ConfigurationLimit(robot.model, config_limit_gain=1.0),
                  VelocityLimit(robot.model, robot.v_max)]

        def step(q, twist):
            conf.update(q)
            T = conf.get_transform_frame_to_world("armservo_camera")
            task.set_target(T * pin.exp6(pin.Motion(twist * DT)))
            return pink.solve_ik(conf, [task], DT, solver="daqp", damping=1e-9, limits=limits)

        return step

    def _mink(self):
        import mink

        from armservo.robot.mjcf import mujoco_model

        robot = self.robot
        model, site = mujoco_model(robot)
        conf = mink.Configuration(model)
        task = mink.FrameTask(site, "site", position_cost=1.0, orientation_cost=1.0)
        vmax = {model.joint(j).name: float(robot.v_max[j]) for j in range(model.njnt)}
        limits = [mink.ConfigurationLimit(model, gain=1.0), mink.VelocityLimit(model, vmax)]

        def step(q, twist):
            conf.update(q)
            T = conf.get_transform_frame_to_world(site, "site")
            task.set_target(T @ mink.SE3.exp(twist * DT))
            return mink.solve_ik(conf, [task], DT, "daqp", damping=1e-9, limits=limits)

        return step

    def _interleaved(self, pairs, acc: dict) -> None:
        """The resolver, pink and mink on each sample in turn (one timing each)."""
        clock, solve, out = time.perf_counter, self.res.solve, self.out
        libs = [(k, f) for k, f in (("pink", self.pink), ("mink", self.mink)) if f is not None]
        res_acc = acc["resolver"]
        for q, tw in pairs:
            t0 = clock()
            solve(q, tw, True, out)
            res_acc.append(clock() - t0)
            for key, f in libs:
                t0 = clock()
                f(q, tw)
                acc[key].append(clock() - t0)

    def round(self, sl: slice, acc: dict) -> None:
        pairs = list(zip(self.states[sl], self.twists[sl], strict=True))
        self._interleaved(pairs, acc)
        # in a block, as the floor's calls are timed (warm caches): the floor's ratio
        _timed(self.res.solve, [(q, tw, True, self.out) for q, tw in pairs],
               acc["resolver_block"])
        _timed(self._fk, [(q,) for q, _ in pairs], acc["floor_fk"])
        _timed(self.daqp, self.qps[sl], acc["floor_qp"])
        _timed(self.cv2.getPerspectiveTransform, self.hom[sl], acc["floor_homography"])
        qv = list(zip(self.states[sl], self.v[sl], strict=True))
        _timed(pin.integrate, [(self.robot.model, q, v) for q, v in qv], acc["floor_integrate"])
        _timed(self._fk_lean, [(q,) for q, _ in pairs], acc["lean_fk"])
        clock = time.perf_counter
        for fn, args in self.lean_qps[sl]:
            t0 = clock()
            fn(*args)
            acc["lean_qp"].append(clock() - t0)
        _timed(self.hom_c, self.hom_args[sl], acc["lean_homography"])
        _timed(self._integrate_lean, qv, acc["lean_integrate"])
        for key, res in self.backends.items():
            _timed(res.solve, pairs, acc[key])


def wall_10s_ch3() -> tuple[float, float]:
    """Seconds of the closed loop for 10 s of ch3-tracking, and of its build."""
    t0 = time.perf_counter()
    b = REGISTRY["ch3-tracking"].build(ScenarioOptions(duration=10.0))
    t1 = time.perf_counter()
    r = run_closed_loop(b.plant, b.camera, b.controller, 10.0, DT, progress=False)
    t2 = time.perf_counter()
    assert r.status == "finished"
    return t2 - t1, t1 - t0


def cached_start() -> float:
    """Wall time of ``armservo run ch3-tracking --headless --no-replay`` (kernels cached)."""
    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-m", "armservo.cli", "run", "ch3-tracking", "--headless",
               "--no-replay", "--quiet", "--overwrite", "--out", d]
        subprocess.run(cmd, check=True, capture_output=True)  # compile if needed
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        return time.perf_counter() - t0


def _ratio(a: float, b: float) -> float:
    return a / b if b > 0 else float("nan")


def bench(robot: str, samples: int, rounds: int, with_libs: bool,
          paths: bool = True) -> dict:
    """Every measurement on one robot, interleaved over ``rounds``."""
    arm = TickBench("arm-tracking", robot, samples + 500)
    free = TickBench("ch3-tracking", None, samples + 500)
    # the default on more than 6 joints: the null-space posture stage (Python)
    post = TickBench("arm-tracking", robot, samples + 500, "posture") \
        if load_robot(robot).nv > 6 else None
    path_benches = {}
    for label, scenario, options in (PATHS if paths else []):
        try:
            path_benches[label] = TickBench(scenario, robot, samples + 500, **options)
        except Exception as err:  # a scenario this robot cannot run: say so
            path_benches[label] = f"{type(err).__name__}: {err}"
    rb = ResolverBench(robot, samples, with_libs)
    keys = ["tick", "free", "resolver", "resolver_block", "floor_fk", "floor_qp",
            "floor_homography", "floor_integrate", "lean_fk", "lean_qp", "lean_homography",
            "lean_integrate",
            "pink", "mink", "mink_backend", "collision", "secondary", "tick_posture",
            *path_benches]
    acc: dict = {k: [] for k in keys}
    warm = {k: [] for k in keys}
    arm.block(300, warm["tick"])  # warm-up
    free.block(300, warm["free"])
    if post is not None:
        post.block(300, warm["tick_posture"])
    live = {k: b for k, b in path_benches.items() if not isinstance(b, str)}
    for k, b in live.items():
        b.block(300, warm[k])
    rb.round(slice(0, 50), warm)
    per = samples // rounds
    for r in range(rounds):
        arm.block(per, acc["tick"])
        free.block(per, acc["free"])
        if post is not None:
            post.block(per, acc["tick_posture"])
        for k, b in live.items():
            b.block(per, acc[k])
        rb.round(slice(r * per, (r + 1) * per), acc)
    med = {k: _stats(v) for k, v in acc.items() if v}
    floor_tick = sum(med[k][0] for k in ("floor_fk", "floor_qp", "floor_homography",
                                         "floor_integrate"))
    floor_res = med["floor_fk"][0] + med["floor_qp"][0]
    # q + v dt: the cheaper of the two calls timed (the tick does it inside a kernel)
    lean_int = min(med["lean_integrate"][0], med["floor_integrate"][0])
    lean_tick = med["lean_fk"][0] + med["lean_qp"][0] + med["lean_homography"][0] + lean_int
    lean_res = med["lean_fk"][0] + med["lean_qp"][0]
    out = {"robot": robot, "samples": per * rounds,
           "tick_median_us": med["tick"][0], "tick_p99_us": med["tick"][1],
           "free_flying_tick_median_us": med["free"][0], "free_flying_tick_p99_us": med["free"][1],
           "resolver_median_us": med["resolver"][0], "resolver_p99_us": med["resolver"][1],
           "floor_fk_us": med["floor_fk"][0], "floor_qp_us": med["floor_qp"][0],
           "floor_homography_us": med["floor_homography"][0],
           "floor_integrate_us": med["floor_integrate"][0],
           "floor_tick_us": floor_tick, "floor_resolver_us": floor_res,
           "lean_fk_us": med["lean_fk"][0], "lean_qp_us": med["lean_qp"][0],
           "lean_homography_us": med["lean_homography"][0],
           "lean_integrate_us": lean_int,
           "resolver_block_median_us": med["resolver_block"][0],
           "resolver_block_p99_us": med["resolver_block"][1],
           "lean_floor_tick_us": lean_tick, "lean_floor_resolver_us": lean_res,
           "closed_form_fraction": rb.closed_fraction,
           "tick_over_floor": med["tick"][0] / floor_tick,
           "tick_over_lean_floor": med["tick"][0] / lean_tick,
           "resolver_over_floor": med["resolver"][0] / floor_res,
           "resolver_over_lean_floor": med["resolver_block"][0] / lean_res,
           "resolver_interleaved_over_lean_floor": med["resolver"][0] / lean_res}
    if "pink" in med:
        out.update(pink_median_us=med["pink"][0], pink_p99_us=med["pink"][1],
                   pink_over_resolver=med["pink"][0] / med["resolver"][0])
    if "mink" in med:
        out.update(mink_median_us=med["mink"][0], mink_p99_us=med["mink"][1],
                   mink_over_resolver=med["mink"][0] / med["resolver"][0])
    for key in ("mink_backend", "collision", "secondary", "tick_posture"):
        if key in med:
            out.update({f"{key}_median_us": med[key][0], f"{key}_p99_us": med[key][1],
                        f"{key}_over_resolver": med[key][0] / med["resolver"][0]})
    if path_benches:
        out["paths"] = {}
        for label, b in path_benches.items():
            if isinstance(b, str):
                out["paths"][label] = {"error": b}
                continue
            m, p99 = med[label]
            out["paths"][label] = {"scenario": b.built.name, "compiled": b.compiled,
                                   "median_us": m, "p99_us": p99, "floor_us": lean_tick,
                                   "over_floor": _ratio(m, lean_tick)}
    return out


def _counting(fn, count: list):
    """``fn`` counting the arrays passed to it (each is one wrapper allocation)."""
    if fn is None:
        return None

    def call(*args):
        count[0] += sum(type(a) is np.ndarray for a in args)
        return fn(*args)

    return call


def allocations(robot: str, ticks: int = 1000) -> dict:
    """numba heap allocations per tick of every compiled path, and those of them that are
    the wrappers of the arrays passed to the tick's entry points (``NUMBA_NRT_STATS=1``
    must be set before numba is imported: run in a subprocess by :func:`main`)."""
    from numba.core.runtime import rtsys

    total, boundary = {}, {}
    for label, scenario, options in PATHS:
        try:
            b = TickBench(scenario, robot, ticks + 500, **options)
        except Exception:
            continue
        if not b.compiled:
            continue
        b.block(200, [])
        count = [0]
        b.fast._ep = tuple(_counting(f, count) for f in b.fast._entry_points())
        a0 = rtsys.get_allocation_stats().alloc
        b.block(ticks, [])
        total[label] = (rtsys.get_allocation_stats().alloc - a0) / ticks
        boundary[label] = count[0] / ticks
    return {"total": total, "boundary": boundary}


def _allocations_subprocess(robot: str) -> dict:
    env = dict(os.environ, NUMBA_NRT_STATS="1")
    r = subprocess.run([sys.executable, __file__, "--allocations", robot], env=env,
                       capture_output=True, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def _script(name: str):
    """Another benchmark script of this folder, as a module."""
    import importlib.util

    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), f"{name}.py")
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def cold_compile() -> dict:
    """Wall time of ``armservo run arm-tracking`` with an empty kernel cache (every kernel
    the run needs compiled), and the load average beside it."""
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=os.path.join(d, "cache"))
        cmd = [sys.executable, "-m", "armservo.cli", "run", "arm-tracking", "--headless",
               "--no-replay", "--quiet", "--overwrite", "--out", os.path.join(d, "run")]
        load0 = os.getloadavg()[0]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, env=env)
        return {"cold_compile_s": time.perf_counter() - t0, "cold_compile_load": load0}


def machine() -> dict:
    """The machine and the versions the numbers were measured with."""
    from importlib.metadata import version

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {"cpu": cpu, "cpus": os.cpu_count(), "platform": platform.platform(),
            "python": platform.python_version(), "date": time.strftime("%Y-%m-%d"),
            **{k: version(k) for k in ("numpy", "numba", "pin", "daqp")}}


def readme_table(result: dict) -> str:
    """The README's benchmark section body from a result."""
    m = result["machine"]
    lines = [f"Measured with `scripts/bench_tick.py` on {m['date']}: {m['cpu']}, {m['cpus']}"
             f" cores, Python {m['python']}, numba {m['numba']}, Pinocchio {m['pin']}, daqp"
             f" {m['daqp']}. Medians / p99 in us.", "",
             "| | " + " | ".join(result["robots"]) + " |",
             "|---|" + "---|" * len(result["robots"])]
    rows = [("whole arm tick (`arm-tracking`, no secondary objective)", "tick_median_us",
             "tick_p99_us"),
            ("whole arm tick with the null-space posture stage (the default on 7 joints)",
             "tick_posture_median_us", "tick_posture_p99_us"),
            ("free-flying tick (`ch3-tracking`)", "free_flying_tick_median_us",
             "free_flying_tick_p99_us"),
            ("resolver (`VelocityResolver.solve`, kinematics included)",
             "resolver_median_us", "resolver_p99_us"),
            ("`pink.solve_ik`, same twist and limits", "pink_median_us", "pink_p99_us"),
            ("`mink.solve_ik`, same twist and limits", "mink_median_us", "mink_p99_us"),
            ("`--resolver mink` backend (`MinkResolver.solve`)", "mink_backend_median_us",
             "mink_backend_p99_us"),
            ("pinocchio backend with a pole's collision rows (Coal distances, dampers)",
             "collision_median_us", "collision_p99_us"),
            ("pinocchio backend with the null-space posture stage (7 joints)",
             "secondary_median_us", "secondary_p99_us"),
            ("lean floor of the tick: frame Jacobian in one call, compiled homography, "
             "closed form or daqp, q + v dt", "lean_floor_tick_us", None),
            ("lean floor of the resolver: frame Jacobian in one call, closed form or daqp",
             "lean_floor_resolver_us", None),
            ("old floor of the tick: joint Jacobians + frame pose and Jacobian, daqp, "
             "`cv2.getPerspectiveTransform`, `pinocchio.integrate`", "floor_tick_us", None),
            ("old floor of the resolver: joint Jacobians + frame pose and Jacobian, daqp",
             "floor_resolver_us", None)]
    R = result["robots"].values()
    for label, med, p99 in rows:
        if any(med in r for r in R):
            cells = [f"{r[med]:.1f}" + (f" / {r[p99]:.1f}" if p99 else "") if med in r
                     else "n/a" for r in R]
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
    for label, key in (("tick / lean floor (target <= 2.5)", "tick_over_lean_floor"),
                       ("resolver / lean floor, in blocks as the floor (target <= 2.0)",
                        "resolver_over_lean_floor"),
                       ("resolver / lean floor, interleaved with pink and mink",
                        "resolver_interleaved_over_lean_floor"),
                       ("tick / old floor", "tick_over_floor"),
                       ("resolver / old floor", "resolver_over_floor"),
                       ("pink / resolver, interleaved (target >= 10)", "pink_over_resolver"),
                       ("mink / resolver, interleaved (target >= 15)", "mink_over_resolver")):
        if all(key in r for r in R):
            lines.append(f"| {label} | " + " | ".join(f"{r[key]:.2f}" for r in R) + " |")
    paths = [r.get("paths", {}) for r in R]
    if any(paths):
        lines += ["", "Every law and sensor mode on the arm (`paths`): median / p99 us, and the "
                  "median over the lean floor; *Python* where the run takes the Python tick.",
                  "", "| path | " + " | ".join(result["robots"]) + " |",
                  "|---|" + "---|" * len(result["robots"])]
        for label in paths[0]:
            cells = []
            for pth in paths:
                x = pth.get(label, {})
                cells.append("n/a" if "median_us" not in x else
                             f"{x['median_us']:.1f} / {x['p99_us']:.1f}, x{x['over_floor']:.2f}"
                             + ("" if x["compiled"] else " *Python*"))
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
    if "allocations_per_tick" in result:
        a = result["allocations_per_tick"]
        first = next(iter(a.values()), {})
        lines += ["", "numba heap allocations per tick (each array crossing into a kernel is "
                  "one): " + ", ".join(f"{k} {v:.0f}" for k, v in first.items()) + "."]
        kern = next(iter(result.get("kernel_allocations_per_tick", {}).values()), {})
        if kern:
            lines += ["", "Of those, all but the wrappers of the arrays passed to the tick's "
                      "entry points (the kernels' own arrays and, where the law is not "
                      "fused into the tick, the wrappers of its kernels called one by one): "
                      + ", ".join(f"{k} {v:.0f}" for k, v in kern.items()) + "."]
    if "render_over_warp" in result:
        lines += ["", f"A rendered 640x480 frame: {result['render_over_warp']:.2f} x a bare "
                  f"`cv2.warpPerspective` of the same size (target <= 4)."]
    if "sweep_runs_per_s_1_worker" in result:
        lines += ["", f"A 40-run sweep of 2 s `arm-regulation`: "
                  f"{result['sweep_runs_per_s_1_worker']:.1f} runs/s on one worker, "
                  f"{result['sweep_runs_per_s_2_workers']:.1f} on two "
                  f"({result['sweep_speedup_2_workers']:.2f} x, target >= 1.7); the ticks are "
                  f"{100 * result['sweep_tick_fraction']:.0f} % of a run (target >= 50 %)."]
    if "cold_compile_s" in result:
        lines += ["", f"`armservo run arm-tracking` with an empty kernel cache: "
                  f"{result['cold_compile_s']:.0f} s at a load of "
                  f"{result['cold_compile_load']:.2f} (target <= 60 s quiet)."]
    if "wall_10s_ch3_s" in result:
        lines += ["", f"10 s of `ch3-tracking` at 1 kHz (no replay, no plots): "
                  f"{result['wall_10s_ch3_s']:.3f} s wall (target <= 0.2 s); a cached "
                  f"`armservo run ch3-tracking --headless --no-replay`: "
                  f"{result['cached_start_s']:.2f} s wall (target <= 3 s)."]
    return "\n".join(lines)


def write_readme(path: str, result: dict) -> None:
    """Replace the table between the README's bench markers."""
    text = open(path).read()
    a, b = "<!-- bench:start -->", "<!-- bench:end -->"
    i, j = text.index(a) + len(a), text.index(b)
    with open(path, "w") as f:
        f.write(text[:i] + "\n" + readme_table(result) + "\n" + text[j:])


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print a table (or ``--json``)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", nargs="+", default=["ur5", "panda"])
    ap.add_argument("--samples", type=int, default=6000)
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--no-libs", action="store_true", help="skip pink and mink")
    ap.add_argument("--no-wall", action="store_true", help="skip the wall-time runs")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--save", help="also write the JSON result to this file")
    ap.add_argument("--load", help="take the result from this JSON file instead of measuring")
    ap.add_argument("--readme", help="rewrite the benchmark table of this README")
    ap.add_argument("--no-paths", action="store_true", help="skip the per-law paths")
    ap.add_argument("--cold", action="store_true",
                    help="also time a run with an empty kernel cache (cold_compile_s)")
    ap.add_argument("--no-render", action="store_true", help="skip scripts/bench_render.py")
    ap.add_argument("--no-sweep", action="store_true", help="skip scripts/bench_sweep.py")
    ap.add_argument("--allocations", help=argparse.SUPPRESS)  # the subprocess's job
    args = ap.parse_args(argv)
    if args.allocations:
        print(json.dumps(allocations(args.allocations)))
        return 0
    if args.load:
        with open(args.load) as f:
            result = json.load(f)
    else:
        result = {"machine": machine(),
                  "robots": {r: bench(r, args.samples, args.rounds, not args.no_libs,
                                      not args.no_paths) for r in args.robots}}
        first = result["robots"][args.robots[0]]
        result.update({k: first[k] for k in first if k not in ("robot", "samples")})
        if not args.no_paths:
            counts = {r: _allocations_subprocess(r) for r in args.robots}
            result["allocations_per_tick"] = {r: c["total"] for r, c in counts.items()}
            result["boundary_allocations_per_tick"] = {r: c["boundary"]
                                                       for r, c in counts.items()}
            result["kernel_allocations_per_tick"] = {
                r: {k: v - c["boundary"][k] for k, v in c["total"].items()}
                for r, c in counts.items()}
        if not args.no_wall:
            loop, build = wall_10s_ch3()
            load = os.getloadavg()[0]
            result.update(wall_10s_ch3_s=loop, wall_10s_ch3_build_s=build,
                          cached_start_s=cached_start(), cached_start_load=load)
        if not args.no_render:
            render = _script("bench_render").measure()
            result.update(render_over_warp=render["render_over_warp"], render=render)
        if not args.no_sweep:
            sweep = _script("bench_sweep").measure()
            result.update({k: v for k, v in sweep.items() if k.startswith("sweep_")},
                          sweep=sweep)
        if args.cold:
            result.update(cold_compile())
    if args.save:
        with open(args.save, "w") as f:
            json.dump(result, f, indent=1)
    if args.readme:
        write_readme(args.readme, result)
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    for name, r in result["robots"].items():
        print(f"{name}: {r['samples']} samples, median / p99 us")
        for key in ("tick", "tick_posture", "free_flying_tick", "resolver", "pink", "mink",
                    "mink_backend", "collision", "secondary"):
            if f"{key}_median_us" in r:
                print(f"  {key:18s} {r[f'{key}_median_us']:8.2f} {r.get(f'{key}_p99_us', 0):8.2f}")
        print(f"  lean floor tick {r['lean_floor_tick_us']:.2f} us, resolver "
              f"{r['lean_floor_resolver_us']:.2f} us; tick/lean {r['tick_over_lean_floor']:.2f},"
              f" resolver/lean {r['resolver_over_lean_floor']:.2f} (closed form on "
              f"{100 * r['closed_form_fraction']:.0f} % of the states)")
        for label, pth in r.get("paths", {}).items():
            if "error" in pth:
                print(f"  path {label}: {pth['error']}")
            else:
                print(f"  path {label:34s} {pth['median_us']:8.2f} {pth['p99_us']:8.2f} "
                      f"x{pth['over_floor']:.2f} {'compiled' if pth['compiled'] else 'Python'}")
        print(f"  floor tick {r['floor_tick_us']:.2f} us, resolver floor "
              f"{r['floor_resolver_us']:.2f} us; tick/floor {r['tick_over_floor']:.2f}, "
              f"resolver/floor {r['resolver_over_floor']:.2f}, pink/resolver "
              f"{r.get('pink_over_resolver', float('nan')):.1f}, mink/resolver "
              f"{r.get('mink_over_resolver', float('nan')):.1f}")
    if "wall_10s_ch3_s" in result:
        print(f"10 s of ch3-tracking: {result['wall_10s_ch3_s']:.3f} s (build "
              f"{result['wall_10s_ch3_build_s']:.2f} s); cached start "
              f"{result['cached_start_s']:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
