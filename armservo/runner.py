"""Run a scenario and write its folder: ``summary.json``, ``signals/``, plots, replay.

The folder is written so that a fault loses as little as possible
(:mod:`armservo.sim.record`): a provisional summary first, the log in chunks during the
run, the ground truth and the summary after it. SIGINT and SIGTERM stop the arm and
still write the folder (:mod:`armservo.interrupts`); a folder that cannot be written is
an :class:`~armservo.errors.OutputError` that says what was kept.
"""

from __future__ import annotations

import math
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from armservo._jit import CompileWatch
from armservo.errors import (
    ConfigError,
    FeasibilityError,
    OutputError,
    RunInterrupted,
    UnknownScenarioError,
)
from armservo.interrupts import Interrupts
from armservo.robot.redundancy import joint_limit_margin
from armservo.scenarios import REGISTRY, ScenarioOptions
from armservo.sim.log import SignalLog
from armservo.sim.loop import RunResult, log_shapes, run_closed_loop
from armservo.sim.plots import write_plots
from armservo.sim.record import ChunkWriter, RunFolder, iter_chunks, kept_ticks
from armservo.sim.sensor import SensorOptions
from armservo.sim.stats import RunStats

__all__ = ["run_scenario", "run_built", "RunStats"]

_PLOT_POINTS = 2000  # rows kept for the plots and the replay's path


class _Sampled:
    """Every ``stride``-th row of a run (and its last), for the plots and the replay."""

    def __init__(self, stride: int) -> None:
        self.stride = max(1, int(stride))
        self.parts: dict[str, list[np.ndarray]] = {}
        self.data: dict[str, np.ndarray] = {}

    def add(self, log, last: bool) -> None:
        k = np.flatnonzero((log.base + np.arange(log.n)) % self.stride == 0)
        if last and (k.size == 0 or k[-1] != log.n - 1):
            k = np.r_[k, log.n - 1]
        for name in log.names():
            self.parts.setdefault(name, []).append(log[name][k])

    def close(self) -> _Sampled:
        self.data = {k: np.concatenate(v) for k, v in self.parts.items()}
        return self

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name]

    def __contains__(self, name: str) -> bool:
        return name in self.data


def _options(robot, duration, dt, solver, quaternion_sign, motion_scale, **more
             ) -> ScenarioOptions:
    return ScenarioOptions(robot=robot, duration=duration, dt=dt, solver=solver,
                           quaternion_sign=quaternion_sign, motion_scale=motion_scale, **more)


def freeze_gains(gains: dict | None) -> tuple:
    """``{name: value}`` as sorted ``(name, value)`` pairs, lists as tuples (hashable).

    Raises
    ------
    ConfigError
        A name that is not a string.
    """
    if not gains:
        return ()
    if not isinstance(gains, dict) or not all(isinstance(k, str) for k in gains):
        raise ConfigError(f"gains must map names to values, got {gains!r}")
    return tuple(sorted((k, tuple(v) if isinstance(v, list | tuple | np.ndarray) else v)
                        for k, v in gains.items()))


def _folder(out, name: str, overwrite: bool) -> RunFolder:
    if isinstance(out, RunFolder):
        return out
    return RunFolder(out, overwrite) if out is not None else RunFolder.fresh("runs", name)


def _say(verbose: bool):
    return (lambda msg: print(msg, file=sys.stderr, flush=True)) if verbose else None


def run_scenario(name: str, robot: str | None = None, duration: float | None = None,
                 out: str | Path | None = None, headless: bool = True, progress: bool = True,
                 replay: bool = True, dt: float = 1e-3, solver: str = "daqp",
                 quaternion_sign: int = 1, motion_scale: float = 1.0,
                 verbose: bool = False, overwrite: bool = False, speed: float = 1.0,
                 wait: bool = False, resolver: str | None = None,
                 secondary: str | None = None, collision: bool = True,
                 scene: str | Path | None = None, sensor: SensorOptions | None = None,
                 desired_video: str | Path | None = None, controller: str = "hu",
                 start_scale: float = 1.0, calibration_error: float | None = None,
                 gains: dict | None = None, plots: bool = True) -> dict:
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
        Output folder, which must be empty or new (see ``overwrite``). Default: a fresh
        ``runs/<name>/YYYYMMDD-HHMMSS``, with ``runs/<name>/latest`` pointing at it.
    headless : bool
        Open nothing and wait for no viewer.
    progress : bool
        Show progress bars (teaching, run).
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
    overwrite : bool
        Empty a non-empty ``out`` first instead of refusing it.
    speed : float
        Live mode: pace the loop to this multiple of real time (0: as fast as it runs).
    wait : bool
        Live mode: keep the viewer up after the run until Enter or Ctrl-C (only with a
        terminal).
    resolver : str, optional
        ``"pinocchio"`` or ``"mink"``; default the robot config's.
    secondary : str, optional
        Null-space objective of arms with more than 6 joints (``"posture"``,
        ``"margin"``, ``"none"``); default the robot config's.
    collision : bool
        Avoid the obstacles (False: only measure and report the distances).
    scene : path, optional
        A scene TOML file whose obstacles join the scenario's.
    sensor : SensorOptions, optional
        How the camera measures: ``features`` (``"exact"``, ``"detect"`` on rendered
        frames, ``"klt"``), ``fps``, ``latency``, ``pixel_noise``, ``image_noise``.
    desired_video : path, optional
        A video of the target whose frames are the desired images (teach by showing).
    controller : str
        ``"hu"``, the scenario's own law, or a classical baseline on the same rig
        (``"ibvs"``, ``"pbvs"``, ``"2.5d"``: :mod:`armservo.scenarios.baselines`).
    start_scale : float
        Scales the start offset of arm scenarios only (0: start on the desired path).
    calibration_error : float, optional
        Chapter 6: ``k`` of ``A_hat = A + k (A_hat0 - A)``; default the scenario's (1).
    gains : dict, optional
        The law's gains by name (``K_w``, ``K_v``, ``gamma``, ``z_star_hat0``, ...; an
        unknown name is a ConfigError that lists the law's).
    plots : bool
        Write the PNG plots (False: the summary and signals only, e.g. in sweeps).

    Returns
    -------
    dict
        The summary also written to ``summary.json``. A scenario that cannot run on
        this robot and camera has ``status = "infeasible: ..."`` and the phase, time,
        quantity and remedy of the :class:`~armservo.errors.FeasibilityError`; a run
        stopped by SIGINT or SIGTERM has ``status = "interrupted"``.

    Raises
    ------
    ConfigError
        Invalid options, before anything runs.
    OutputError
        The folder cannot be created or written (the message says what was kept).
    """
    if name not in REGISTRY:
        raise UnknownScenarioError(
            f"unknown scenario {name!r}; known: {', '.join(sorted(REGISTRY))}")
    scenario = REGISTRY[name]
    options = _options(robot, duration, dt, solver, quaternion_sign, motion_scale,
                       resolver=resolver, secondary=secondary, collision=collision,
                       scene=None if scene is None else str(scene), sensor=sensor,
                       desired_video=None if desired_video is None else str(desired_video),
                       controller=controller, start_scale=start_scale,
                       calibration_error=calibration_error, gains=freeze_gains(gains))
    scenario.validate(options)
    if not (isinstance(speed, int | float) and math.isfinite(speed) and speed >= 0):
        raise ConfigError(f"speed must be a finite number >= 0 (0: as fast as it runs), "
                          f"got {speed!r}")
    folder = _folder(out, name, overwrite)
    head = {"scenario": name, "robot": robot or ("ur5" if scenario.kind == "arm"
                                                 else "free-flying"),
            "controller": controller, "status": "running",
            "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "folder": str(folder.path.resolve())}
    folder.write_summary(head, provisional=True)
    server = None
    if not headless:  # the viewer first: its address before the teaching phase
        from armservo.viewer.server import start_loopback_server

        server = start_loopback_server()
        print(f"Meshcat viewer: {server[2]}", flush=True)
    with Interrupts(on_abort=lambda s: _aborted(folder, head, s)) as intr, \
            CompileWatch(_say(verbose)) as compiling:
        try:
            built = scenario.build(options, progress=progress)
        except FeasibilityError as err:
            _stop_server(server)
            return _infeasible(folder, head, motion_scale, err, verbose)
        except RunInterrupted as err:
            _stop_server(server)
            summary = {**head, "status": "interrupted", "signal": _signame(err.signum),
                       "phase": "teaching", "files": {"summary": "summary.json"}}
            folder.write_summary(summary)
            return summary
        return run_built(built, folder, headless=headless, progress=progress, replay=replay,
                         verbose=verbose, compiling=compiling, speed=speed,
                         interrupts=intr, server=server, wait=wait, head=head,
                         plots=plots)


def _signame(signum: int) -> str:
    import signal

    return signal.Signals(signum).name


def _stop_server(server) -> None:
    if server is not None:
        from armservo.viewer.server import stop_process

        stop_process(server[0])


def _aborted(folder: RunFolder, head: dict, signum: int) -> None:
    folder.write_summary({**head, "status": "aborted", "signal": _signame(signum),
                          "note": "a second signal ended the process at once; the signals "
                                  "written so far are in signals/"})


def _infeasible(folder: RunFolder, head: dict, motion_scale: float, err: FeasibilityError,
                verbose: bool) -> dict:
    """The folder of a scenario that cannot run on this robot and camera."""
    summary = {**head, "status": f"infeasible: FeasibilityError: {err}", "phase": err.phase,
               "time_s": err.time, "quantity": err.quantity, "remedy": err.remedy,
               "motion_scale": motion_scale, "files": {"summary": "summary.json"}}
    folder.write_summary(summary)
    if verbose:
        print(f"{head['scenario']}: {summary['status']}")
        print(f"results: {folder.path.resolve()}")
    return summary


def run_built(built, out: str | Path | RunFolder | None = None, headless: bool = True,
              progress: bool = True, replay: bool = True, verbose: bool = False,
              compiling: CompileWatch | None = None, overwrite: bool = False,
              speed: float = 1.0, interrupts: Interrupts | None = None, server=None,
              wait: bool = False, head: dict | None = None, plots: bool = True) -> dict:
    """Run an already built scenario and write its folder (see :func:`run_scenario`).

    ``compiling``: the watch whose compile seconds the summary reports; ``interrupts``:
    the signal handling of the caller (else one is installed here); ``server``: a
    running loopback Meshcat server for the live view; ``plots``: write the PNG plots.

    Raises
    ------
    OutputError
        The folder cannot be written; the message says what was kept.
    """
    folder = _folder(out, built.name, overwrite)
    if head is None:
        head = {"scenario": built.name, "robot": built.robot_name, "status": "running",
                "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
                "folder": str(folder.path.resolve())}
        folder.write_summary(head, provisional=True)
    if interrupts is None:
        with Interrupts(on_abort=lambda s: _aborted(folder, head, s)) as intr:
            return run_built(built, folder, headless, progress, replay, verbose, compiling,
                             False, speed, intr, server, wait, head, plots)
    intr = interrupts
    proto = SignalLog(1, log_shapes(built.plant, built.controller, built.sensor))
    try:
        writer = ChunkWriter(folder / "signals", proto.columns_meta, proto.width)
    except OutputError as err:  # before the run: nothing ran
        folder.write_summary({**head, "status": f"stopped: OutputError: {err}", "ticks": 0})
        raise

    viewer = None
    if replay or not headless:
        from armservo.viewer.session import ViewerSession

    files = {"summary": "summary.json", "signals": "signals/"}
    lost: list[str] = []
    if replay or not headless:
        try:
            viewer = ViewerSession(built, live=not headless, server=server)
        except Exception as err:  # a viewer that cannot draw must not cost the run
            if not headless:
                raise
            print(f"armservo: the replay viewer failed ({type(err).__name__}: {err}); "
                  "running without it", file=sys.stderr)
            lost.append("replay")
    failure: OutputError | None = None
    try:
        t0 = time.perf_counter()
        intr.in_loop = True
        try:
            if built.sensor is not None and built.sensor.options.features != "exact":
                built.sensor.record(folder.path / "camera.mp4")
            result = run_closed_loop(built.plant, built.camera, built.controller,
                                     built.duration, built.dt,
                                     on_tick=viewer.on_tick if viewer else None,
                                     progress=progress, label=built.name, sink=writer.write,
                                     should_stop=intr.pending,
                                     speed=speed if not headless else None,
                                     sensor=built.sensor)
        finally:
            intr.in_loop = False
            if built.sensor is not None:
                built.sensor.close()
        wall = time.perf_counter() - t0
        if isinstance(result.error, OutputError):
            failure = result.error
        ex = built.extra_summary
        target = ex.get("target_points_world")
        stats = RunStats(built.feature_rows, built.dt,
                         None if built.collision is None else built.collision.pair_names,
                         None if target is None else np.mean(target, axis=0),
                         ex.get("image_size"))
        sampled = None
        try:
            sampled = _post(built, result, writer, stats)
        except OutputError as err:
            failure = failure or err
            lost += ["truth (V, true errors)", "plots"]
        except RunInterrupted:
            lost += ["truth (V, true errors)", "plots"]
        resolver = getattr(built.plant.body, "resolver", None)
        if resolver is not None:
            result.extra.update(solver=resolver.solver,
                                solver_fallback_ticks=resolver.fallback_ticks,
                                singularity_threshold=resolver.singularity_threshold)
            if hasattr(resolver, "report"):
                result.extra["resolver_report"] = resolver.report()
        if built.sensor is not None:
            result.extra.update(built.sensor.summary())
        summary = {**head, "robot": built.robot_name, "status": result.status,
                   "dt_s": result.dt, "wall_time_s": wall,
                   **stats.summary(), "initial_pixels": built.initial_pixels,
                   **built.extra_summary, **result.extra, "converge_px": built.converge_px}
        summary["ticks"] = writer.rows  # what the signals hold, whatever the post-step did
        if writer.rows:
            summary["duration_s"] = (writer.rows - 1) * built.dt
        if isinstance(result.error, RunInterrupted):
            summary["signal"] = _signame(result.error.signum)
        if result.status == "finished" and summary["final_pixel_error_px"] is not None \
                and summary["final_pixel_error_px"] <= built.converge_px:
            summary["status"] = "converged"
        if "OutOfView" in summary["status"] and "min_image_margin_px" in summary:
            summary["min_image_margin_px"] = 0.0  # the tick that left was not logged
        if built.outcome is not None:
            summary["outcome"] = built.outcome(summary)
        if failure is not None:
            lost.append("plots")
        elif sampled is not None and writer.rows == 0:
            summary["plots"] = []  # stopped at tick 0: nothing to plot
        elif sampled is not None and not plots:
            summary["plots"] = []  # not asked for
        elif sampled is not None:
            try:
                z_star = built.extra_summary.get("z_star_true")
                summary["plots"] = [p.name for p in write_plots(
                    folder.path, sampled, built.pixel_groups,
                    z_star if isinstance(z_star, float) else None)]
            except OSError as err:
                failure = OutputError(f"cannot write the plots: {err}")
                lost.append("plots")
            except RunInterrupted:
                lost.append("plots")
        if viewer is not None and replay:
            if intr.pending() or failure is not None or sampled is None or writer.rows == 0:
                lost.append("replay")
            else:
                try:
                    viewer.export(folder / "replay.html", sampled)
                    files["replay"] = "replay.html"
                except OSError as err:
                    failure = OutputError(f"cannot write the replay: {err}")
                    lost.append("replay")
                except RunInterrupted:
                    lost.append("replay")
        filmed = built.teaching.info.get("desired_video_file")
        if filmed is not None:
            try:
                shutil.move(str(filmed), folder.path / Path(filmed).name)
                files["desired_video"] = Path(filmed).name
            except OSError:
                lost.append("desired video")
        for k in ("desired_video", "desired_video_residual_px"):
            if k in built.teaching.info:
                summary[k] = built.teaching.info[k]
        video = getattr(built.sensor, "video_path", None)
        if video is not None:
            files["camera_video"] = str(Path(video).relative_to(folder.path))
        summary["files"] = files
        if lost:
            summary["lost"] = lost
        if compiling is not None:
            summary["compile_s"] = round(compiling.seconds, 3)  # 0 once the kernels are cached
            if verbose and compiling.count:
                print(f"compiled {compiling.count} kernels in {compiling.seconds:.1f} s",
                      file=sys.stderr)
        if failure is not None:
            summary["output_error"] = str(failure)
        folder.write_summary(summary)  # never missing: in place on a full disk
        if failure is not None:
            raise OutputError(f"{failure}; kept in {folder.path}: summary.json and the "
                              f"signals ({kept_ticks(writer.rows)}); lost: "
                              f"{', '.join(dict.fromkeys(lost)) or 'nothing else'}") from failure
        if verbose:
            px = summary["final_pixel_error_px"]
            print(f"{built.name}: {summary['status']}; final pixel error "
                  f"{'n/a' if px is None else f'{px:.4g}'} px")
            if summary.get("twist_shortfall_ticks"):
                print(f"the resolver gave up part of the twist on "
                      f"{summary['twist_shortfall_ticks']} ticks (twist_shortfall_ratio "
                      f"{summary['twist_shortfall_ratio']:.3g}; joint bounds or obstacles)")
            print(f"results: {folder.path.resolve()}")
            if "replay" in files:
                print(f"replay:  {(folder / 'replay.html').resolve()}")
        if viewer is not None and not headless:
            viewer.show_recording()
            if wait and sys.stdin.isatty() and not intr.pending():
                _wait_for_enter(viewer.url)
        return summary
    finally:
        if viewer is not None:
            viewer.close()


def _wait_for_enter(url: str | None) -> None:
    print(f"The viewer at {url} shows the final state and the recorded animation; "
          "press Enter (or Ctrl-C) to close it.", flush=True)
    try:
        input()
    except (EOFError, KeyboardInterrupt, RunInterrupted):
        pass


def _sigma_min(arm, q: np.ndarray) -> np.ndarray:
    """The smallest singular value of the controlled frame's body Jacobian at each q."""
    import pinocchio as pin

    robot, data, fid = arm
    J = np.array([pin.computeFrameJacobian(robot.model, data, qk, fid, pin.LOCAL) for qk in q])
    return np.linalg.svd(J, compute_uv=False)[:, -1] if len(q) else np.zeros(0)


def _closest(model, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The smallest signed distance between the robot and the obstacles (and its own
    links) at each q, and the index of the pair (``model.pairs``) that reached it."""
    d, idx = np.empty(len(q)), np.empty(len(q))
    for k, qk in enumerate(q):
        dist = model.distances(qk)
        i = int(np.argmin(dist))
        d[k], idx[k] = dist[i], i
    return d, idx


def _post(built, result: RunResult, writer: ChunkWriter, stats: RunStats) -> _Sampled:
    """Ground truth, chunk by chunk, after the run: written beside the log, folded into
    the summary's numbers and sampled for the plots."""
    meta = SignalLog(1, log_shapes(built.plant, built.controller, built.sensor)).columns_meta
    sampled = _Sampled(math.ceil(max(writer.rows, 1) / _PLOT_POINTS))
    body = built.plant.body
    arm = (body.robot, body.robot.model.createData(), body.frame_id) \
        if hasattr(body, "robot") else None
    truth_writer, base, prev = None, 0, {}
    chunks = list(range(writer.chunks))
    for i, rows in zip(chunks, iter_chunks(writer.folder), strict=False):
        log = SignalLog.of_rows(rows, meta, base)
        log.prev = prev
        for key, values in built.truth(log).items():  # ground truth, checks only
            log.add(key, values)
        if arm is not None:
            log.add("sigma_min", _sigma_min(arm, log["q"]))
            log.add("joint_limit_margin", np.array([joint_limit_margin(body.robot, q)
                                                    for q in log["q"]]))
        if built.collision is not None:
            d, pair = _closest(built.collision, log["q"])
            log.add("collision_distance", d)
            log.add("collision_pair", pair)
        if log.extra:
            block = np.column_stack([v.reshape(log.n, -1) for v in log.extra.values()])
            if truth_writer is None:
                cols, c = {}, 0
                for k, v in log.extra.items():
                    cols[k] = (c, v.shape[1:])
                    c += math.prod(v.shape[1:])
                truth_writer = ChunkWriter(writer.folder, cols, c, prefix="truth")
            truth_writer.write(block, base)
            prev = {k: v[-1] for k, v in log.extra.items()}
        stats.add(log)
        sampled.add(log, last=i == writer.chunks - 1)
        base += log.n
    return sampled.close()
