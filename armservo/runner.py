"""Run a scenario and write its folder: summary.json, signals.npz, plots, replay.html."""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from armservo._jit import CompileWatch
from armservo.errors import FeasibilityError, UnknownScenarioError
from armservo.scenarios import REGISTRY, ScenarioOptions
from armservo.sim.loop import RunResult, run_closed_loop
from armservo.sim.plots import write_plots

__all__ = ["run_scenario", "run_built", "summarize"]


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def summarize(built, result: RunResult, wall_s: float) -> dict:
    """The summary of a run (the keys documented in the README)."""
    log = result.log
    n = log.n
    summary: dict = {"scenario": built.name, "robot": built.robot_name, "status": result.status,
                     "duration_s": float(log["t"][-1]) if n else 0.0, "dt_s": result.dt,
                     "ticks": n, "wall_time_s": wall_s}
    keys = ("final_pixel_error_px", "max_pixel_error_px", "final_rotation_error",
            "final_translation_error", "final_z_star_hat")
    summary.update(dict.fromkeys(keys))
    if n:
        nf = built.feature_rows  # feature points (vanishing points follow)
        err = np.linalg.norm(log["p"][:, :nf] - log["p_d"][:, :nf], axis=2).max(axis=1)
        summary.update(final_pixel_error_px=_f(err[-1]), max_pixel_error_px=_f(err.max()),
                       final_rotation_error=_f(np.linalg.norm(log["q_tilde"][-1, 1:])),
                       final_translation_error=_f(np.linalg.norm(log["e"][-1])),
                       final_z_star_hat=_f(log["z_hat"][-1]))
    viol = log["joint_limit_violation"] if "joint_limit_violation" in log else np.zeros(1)
    viol = viol[np.isfinite(viol)]
    summary["max_joint_limit_violation_rad"] = float(np.max(viol)) if viol.size else 0.0
    if "V" in log and n > 1:
        V = log["V"]
        dV = np.diff(V)
        summary["lyapunov_V0"] = _f(V[0])
        summary["lyapunov_final"] = _f(V[-1])
        summary["lyapunov_max_increase"] = _f(max(0.0, float(dV.max())) / V[0]) if V[0] > 0 \
            else 0.0
        if "active_bounds" in log:  # on an arm: did a joint bound make V increase?
            inc = dV > 1e-9 * V[0]
            act = np.nan_to_num(log["active_bounds"][:-1]) > 0
            summary["lyapunov_increase_ticks"] = int(inc.sum())
            summary["lyapunov_increase_with_active_bound_ticks"] = int((inc & act).sum())
            summary["joint_limit_made_lyapunov_increase"] = bool((inc & act).any())
            summary["joint_limit_active_ticks"] = int(act.sum())
    summary["initial_pixels"] = built.initial_pixels
    summary.update(built.extra_summary)
    summary.update(result.extra)
    if result.status == "finished" and summary["final_pixel_error_px"] is not None \
            and summary["final_pixel_error_px"] <= built.converge_px:
        summary["status"] = "converged"
    summary["converge_px"] = built.converge_px
    return summary


def _options(robot, duration, dt, solver, quaternion_sign, motion_scale) -> ScenarioOptions:
    return ScenarioOptions(robot=robot, duration=duration, dt=dt, solver=solver,
                           quaternion_sign=quaternion_sign, motion_scale=motion_scale)


def run_scenario(name: str, robot: str | None = None, duration: float | None = None,
                 out: str | Path | None = None, headless: bool = True, progress: bool = True,
                 replay: bool = True, dt: float = 1e-3, solver: str = "daqp",
                 quaternion_sign: int = 1, motion_scale: float = 1.0,
                 verbose: bool = False) -> dict:
    """Build, run and record one scenario.

    Parameters
    ----------
    name : str
        A key of :data:`armservo.scenarios.REGISTRY`.
    robot : str, optional
        Robot name or TOML path for arm scenarios (default ``ur5``).
    duration : float, optional
        Seconds; the scenario's default when None.
    out : path, optional
        Output folder (default ``runs/<name>``).
    headless : bool
        Open nothing and wait for no viewer.
    progress : bool
        Show a progress bar.
    replay : bool
        Export the replay HTML (needs a short-lived loopback Meshcat server).
    dt : float
        Control period, s.
    solver : str
        QP solver of the resolver.
    quaternion_sign : int
        Chapter 6 sign choice.
    motion_scale : float
        Scales the teaching motion and the start offset of arm scenarios.
    verbose : bool
        Print where the results are.

    Returns
    -------
    dict
        The summary also written to ``summary.json``. A scenario that cannot run on
        this robot and camera has ``status = "infeasible: ..."`` and the phase, time,
        quantity and remedy of the :class:`~armservo.errors.FeasibilityError`.
    """
    if name not in REGISTRY:
        raise UnknownScenarioError(
            f"unknown scenario {name!r}; known: {', '.join(sorted(REGISTRY))}")
    options = _options(robot, duration, dt, solver, quaternion_sign, motion_scale)
    out = Path(out) if out is not None else Path("runs") / name
    say = (lambda msg: print(msg, file=sys.stderr, flush=True)) if verbose else None
    with CompileWatch(say) as compiling:
        try:
            built = REGISTRY[name].build(options)
        except FeasibilityError as err:
            return _infeasible(name, robot, motion_scale, out, err, verbose)
        summary = run_built(built, out=out, headless=headless, progress=progress,
                            replay=replay, verbose=verbose, compiling=compiling)
    return summary


def _infeasible(name: str, robot: str | None, motion_scale: float, out: Path,
                err: FeasibilityError, verbose: bool) -> dict:
    """The folder of a scenario that cannot run on this robot and camera."""
    out.mkdir(parents=True, exist_ok=True)
    summary = {"scenario": name, "robot": robot or ("ur5" if REGISTRY[name].kind == "arm"
                                                    else "free-flying"),
               "status": f"infeasible: FeasibilityError: {err}", "phase": err.phase,
               "time_s": err.time, "quantity": err.quantity, "remedy": err.remedy,
               "motion_scale": motion_scale, "files": {"summary": "summary.json"}}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    if verbose:
        print(f"{name}: {summary['status']}")
        print(f"results: {out.resolve()}")
    return summary


def run_built(built, out: str | Path | None = None, headless: bool = True,
              progress: bool = True, replay: bool = True, verbose: bool = False,
              compiling: CompileWatch | None = None) -> dict:
    """Run an already built scenario and write its folder (see :func:`run_scenario`;
    ``compiling``: the watch whose compile seconds the summary reports)."""
    out = Path(out) if out is not None else Path("runs") / built.name
    out.mkdir(parents=True, exist_ok=True)
    viewer = None
    on_tick = None
    if replay or not headless:
        from armservo.viewer.session import ViewerSession

        viewer = ViewerSession(built, live=not headless)
        if not headless:
            print(f"Meshcat viewer: {viewer.url}", flush=True)
        on_tick = viewer.on_tick
    t0 = time.perf_counter()
    result = run_closed_loop(built.plant, built.camera, built.controller, built.duration,
                             built.dt, on_tick=on_tick, progress=progress, label=built.name)
    wall = time.perf_counter() - t0
    if result.log.n:
        for key, values in built.truth(result.log).items():  # ground truth, checks only
            result.log.add(key, values)
    summary = summarize(built, result, wall)
    files = {"summary": "summary.json", "signals": "signals.npz"}
    result.log.save(out / "signals.npz")
    summary["plots"] = [p.name for p in write_plots(out, result.log, built.pixel_groups)]
    if viewer is not None:
        try:
            if replay:
                viewer.export(out / "replay.html", result.log)
                files["replay"] = "replay.html"
        finally:
            viewer.close()
    summary["files"] = files
    if compiling is not None:
        summary["compile_s"] = round(compiling.seconds, 3)  # 0 once the kernels are cached
        if verbose and compiling.count:
            print(f"compiled {compiling.count} kernels in {compiling.seconds:.1f} s",
                  file=sys.stderr)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    if verbose:
        print(f"{built.name}: {summary['status']}; final pixel error "
              f"{summary['final_pixel_error_px']} px")
        print(f"results: {out.resolve()}")
        if "replay" in files:
            print(f"replay:  {(out / 'replay.html').resolve()}")
    return summary
