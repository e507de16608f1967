"""Run a scenario and write its folder: ``summary.json``, ``signals/``, plots, replay.

Everything a run needs is validated and built (the teaching phase included) before its
folder is created or an earlier run in it removed. From then on the folder is written so
that a fault loses as little as possible (:mod:`armservo.sim.record`): a provisional
summary first, the log in chunks during the run, the ground truth and the summary after
it. SIGINT and SIGTERM are only recorded while the folder exists: the loop stops the
arm, the post-processing stops, and the summary says ``"interrupted"`` and what was kept
(:mod:`armservo.interrupts`); every other exit finalizes the summary too (``error: ...``).
"""

from __future__ import annotations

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
from armservo.run_finalize import (
    _aborter,
    _check_folder,
    _finalizing,
    _folder,
    _head,
    _infeasible,
)
from armservo.run_limits import check_run_options
from armservo.scenarios import REGISTRY, ScenarioOptions
from armservo.sim.log import SignalLog
from armservo.sim.loop import load_kernels, log_shapes
from armservo.sim.run import loop_and_post, report
from armservo.sim.run_folder import RunFolder
from armservo.sim.sensor import SensorOptions
from armservo.sim.signals import ChunkWriter
from armservo.sim.stats import RunStats

__all__ = ["run_scenario", "run_built", "warm_kernels", "RunStats"]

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


def _say(verbose: bool):
    return (lambda msg: print(msg, file=sys.stderr, flush=True)) if verbose else None


def _checked(name: str, robot, duration, dt, solver, quaternion_sign, motion_scale,
             resolver, secondary, collision, scene, sensor, desired_video, controller,
             start_scale, calibration_error, gains, speed: float = 1.0,
             dynamics_limits: bool = True, plant: str = "kinematic") -> tuple:
    """The scenario and its :class:`ScenarioOptions`, every option checked (see
    :func:`run_scenario`)."""
    if name not in REGISTRY:
        raise UnknownScenarioError(
            f"unknown scenario {name!r}; known: {', '.join(sorted(REGISTRY))}")
    scenario = REGISTRY[name]
    check_run_options(scenario.default_duration if duration is None else duration, dt,
                      sensor, speed, motion_scale, start_scale, calibration_error, gains)
    options = _options(robot, duration, dt, solver, quaternion_sign, motion_scale,
                       resolver=resolver, secondary=secondary, collision=collision,
                       scene=None if scene is None else str(scene), sensor=sensor,
                       desired_video=None if desired_video is None else str(desired_video),
                       controller=controller, start_scale=start_scale,
                       calibration_error=calibration_error, gains=freeze_gains(gains),
                       dynamics_limits=bool(dynamics_limits), plant=plant)
    scenario.validate(options)
    return scenario, options


WARM_S = 0.05
"""Seconds of the short run :func:`warm_kernels` makes (the kernels' types do not depend
on the duration)."""


def warm_kernels(name: str, robot: str | None = None, duration: float | None = None,
                 dt: float = 1e-3, solver: str = "daqp", quaternion_sign: int = 1,
                 motion_scale: float = 1.0, resolver: str | None = None,
                 secondary: str | None = None, collision: bool = True,
                 scene: str | Path | None = None, sensor: SensorOptions | None = None,
                 desired_video: str | Path | None = None, controller: str = "hu",
                 start_scale: float = 1.0, calibration_error: float | None = None,
                 gains: dict | None = None, dynamics_limits: bool = True,
                 plant: str = "kinematic") -> int:
    """Compile, or load from the disk cache, every kernel that a run of scenario ``name``
    with these options calls: it is built (taught) as :func:`run_scenario` builds it for
    :data:`WARM_S` seconds (at least one tick), its loop's kernels loaded
    (:func:`armservo.sim.loop.load_kernels`, whatever the sensor's latency and rate), and
    it runs in a temporary folder, removed after, for the post-step's kernels. A sweep
    does it once before its workers start, so that they load the kernels instead of
    compiling them side by side.

    Parameters
    ----------
    name : str
        A key of :data:`armservo.scenarios.REGISTRY`.
    robot, duration, dt, solver, quaternion_sign, motion_scale, resolver, secondary
        As :func:`run_scenario` (``duration``: checked, then shortened).
    collision, scene, sensor, desired_video, controller, start_scale, calibration_error
        As :func:`run_scenario`.
    gains, dynamics_limits, plant
        As :func:`run_scenario`.

    Returns
    -------
    int
        Kernels compiled (0: all were on disk).

    Raises
    ------
    ConfigError, FeasibilityError
        As :func:`run_scenario`'s checks and build.
    RunInterrupted
        SIGINT or SIGTERM during it.
    """
    import tempfile
    from dataclasses import replace

    scenario, options = _checked(name, robot, duration, dt, solver, quaternion_sign,
                                 motion_scale, resolver, secondary, collision, scene, sensor,
                                 desired_video, controller, start_scale, calibration_error,
                                 gains, dynamics_limits=dynamics_limits, plant=plant)
    full = scenario.default_duration if duration is None else float(duration)
    options = replace(options, duration=min(full, max(WARM_S, float(dt))))
    with CompileWatch() as compiling:
        built = scenario.build(options, progress=False)
        load_kernels(built.plant, built.camera, built.controller, built.sensor, built.dt)
        with tempfile.TemporaryDirectory(prefix="armservo-warm-") as tmp:
            summary = run_built(built, Path(tmp) / "run", headless=True, progress=False,
                                replay=False, plots=False)
    if summary.get("status") in ("interrupted", "aborted"):
        import signal

        raise RunInterrupted(signal.Signals[summary.get("signal", "SIGINT")])
    return compiling.count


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
                 gains: dict | None = None, plots: bool = True,
                 dynamics_limits: bool = True, plant: str = "kinematic") -> dict:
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
        Show progress bars (teaching, run) on a terminal (none in a log file or a pipe).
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
    dynamics_limits : bool
        Bound every joint command by the robot config's acceleration and jerk limits
        (default); False: the dissertation's kinematic setting (``--no-dynamics-limits``).
    plant : str
        What moves an arm: ``"kinematic"`` (default) or ``"mujoco"`` (a dynamic plant,
        :class:`~armservo.drivers.MujocoDriver`).

    Returns
    -------
    dict
        The summary also written to ``summary.json``. A scenario that cannot run on
        this robot and camera has ``status = "infeasible: ..."`` and the phase, time,
        quantity and remedy of the :class:`~armservo.errors.FeasibilityError`; a run
        stopped by SIGINT or SIGTERM (in the loop, or after it: the post-processing
        stops and the summary lists what was ``kept``) has ``status = "interrupted"``.

    Raises
    ------
    ConfigError
        Invalid options (a :class:`~armservo.errors.WorkLimitError` for too much work),
        found before the folder is created or emptied; one found later is raised after
        the summary says ``status: "error: <Type>: <message>"``.
    RunInterrupted
        A signal before the folder was created (nothing written, nothing removed).
    OutputError
        The folder cannot be created or written (the message says what was kept).
    """
    scenario, options = _checked(name, robot, duration, dt, solver, quaternion_sign,
                                 motion_scale, resolver, secondary, collision, scene, sensor,
                                 desired_video, controller, start_scale, calibration_error,
                                 gains, speed, dynamics_limits, plant)
    _check_folder(out, name, overwrite)
    started = time.strftime("%Y-%m-%dT%H:%M:%S")
    ctx: dict = {}
    server = None
    with Interrupts(on_abort=_aborter(ctx)) as intr, \
            CompileWatch(_say(verbose)) as compiling:
        try:  # a signal here raises RunInterrupted: nothing is written yet
            intr.check()  # one received before (during the imports) and swallowed
            if not headless:  # the viewer first: its address before the teaching phase
                from armservo.viewer.server import start_loopback_server

                server = start_loopback_server()
                print(f"Meshcat viewer: {server[2]}", flush=True)
            infeasible = None
            try:  # builds and checks all of it: robot, frames, scene, solver, law, gains
                built = scenario.build(options, progress=progress)
            except FeasibilityError as err:
                built, infeasible = None, err
            intr.check()
            intr.in_loop = True  # from here on a signal is only recorded
            folder = _folder(out, name, overwrite)
        except BaseException:
            _stop_server(server)
            raise
        head = {"scenario": name, "robot": robot or ("ur5" if scenario.kind == "arm"
                                                     else "free-flying"),
                "controller": controller, "status": "running", "started": started,
                "folder": str(folder.path.resolve())}
        ctx.update(folder=folder, head=head)
        if infeasible is not None:
            _stop_server(server)
            with _finalizing(folder, head):
                return _infeasible(folder, head, motion_scale, infeasible, verbose)
        try:
            folder.write_summary(head, provisional=True)
        except BaseException:
            _stop_server(server)
            raise
        return run_built(built, folder, headless=headless, progress=progress, replay=replay,
                         verbose=verbose, compiling=compiling, speed=speed,
                         interrupts=intr, server=server, wait=wait, head=head,
                         plots=plots)


def _stop_server(server) -> None:
    if server is not None:
        from armservo.viewer.server import stop_process

        stop_process(server[0])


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
    if interrupts is None:
        ctx: dict = {}
        with Interrupts(on_abort=_aborter(ctx)) as intr:
            intr.in_loop = True
            folder = _folder(out, built.name, overwrite)
            if head is None:
                head = _head(built, folder)
            ctx.update(folder=folder, head=head)
            return run_built(built, folder, headless, progress, replay, verbose, compiling,
                             False, speed, intr, server, wait, head, plots)
    interrupts.in_loop = True  # the folder exists: a signal is only recorded
    try:
        folder = _folder(out, built.name, overwrite)
        if head is None:
            head = _head(built, folder)
    except BaseException:
        _stop_server(server)
        raise
    with _finalizing(folder, head):
        return _run(built, folder, head, headless, progress, replay, verbose, compiling,
                    speed, interrupts, server, wait, plots)


def _run(built, folder: RunFolder, head: dict, headless: bool, progress: bool,
         replay: bool, verbose: bool, compiling: CompileWatch | None, speed: float,
         intr: Interrupts, server, wait: bool, plots: bool) -> dict:
    viewer = None
    try:
        proto = SignalLog(1, log_shapes(built.plant, built.controller, built.sensor))
        try:
            writer = ChunkWriter(folder / "signals", proto.columns_meta, proto.width)
        except OutputError as err:  # before the run: nothing ran
            folder.write_summary({**head, "status": f"stopped: OutputError: {err}",
                                  "ticks": 0})
            raise OutputError(f"{err}; kept in {folder.path}: summary.json (no tick ran)"
                              ) from err
        files = {"summary": "summary.json", "signals": "signals/"}
        lost: list[str] = []
        if (replay or not headless) and not intr.pending():
            from armservo.viewer.session import ViewerSession

            try:
                viewer = ViewerSession(built, live=not headless, server=server)
            except Exception as err:  # a viewer that cannot draw must not cost the run
                if not headless:
                    raise
                print(f"armservo: the replay viewer failed ({type(err).__name__}: {err}); "
                      "running without it", file=sys.stderr)
                lost.append("replay")
        elif server is not None:
            _stop_server(server)  # interrupted before the viewer was drawn
        summary = loop_and_post(built, folder, head, writer, viewer, files, lost, headless,
                                progress, replay, compiling, speed, intr, plots)
        if verbose:
            report(built, folder, summary, files, compiling)
        if viewer is not None and not headless:
            viewer.show_recording()
            if wait and sys.stdin.isatty() and not intr.pending():
                intr.in_loop = False  # Ctrl-C (or SIGTERM) ends the wait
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
