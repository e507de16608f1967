"""One run of a built scenario, once its folder exists: the loop, the ground truth, the
plots, the replay and the final summary (what :func:`armservo.runner.run_built` does
between the folder's creation and its return). A signal is only recorded here: the loop
stops the arm; after the loop the post-processing stops and the summary says
``interrupted``, what was ``kept`` and what was ``lost``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from armservo._jit import CompileWatch
from armservo.errors import OutputError, RunInterrupted
from armservo.interrupts import Interrupts
from armservo.sim.loop import load_kernels, run_closed_loop
from armservo.sim.plots import E_UNITS, write_plots
from armservo.sim.post import post_process
from armservo.sim.run_folder import RunFolder
from armservo.sim.signals import ChunkWriter, kept_ticks
from armservo.sim.stats import RunStats

__all__ = ["loop_and_post", "report", "e_units", "signame",
           "SHORTFALL_NOTE_RATIO"]

SHORTFALL_NOTE_RATIO = 1e-4
"""The run's message mentions the twist the resolver gave up above this ratio."""


def signame(signum: int) -> str:
    """``"SIGINT"`` for 2, ..."""
    import signal

    return signal.Signals(signum).name


def e_units(built) -> tuple[str, str, str] | None:
    """Units of the run's translation error ``e`` for its plot (None: not known)."""
    controller = built.extra_summary.get("controller", "hu")
    if controller == "pbvs":
        return E_UNITS["metric"]
    if controller == "2.5d" or built.name.startswith(
            ("ch4", "ch5", "ch6", "arm-daisy", "arm-catadioptric", "arm-calibration")):
        return E_UNITS["normalized"]
    return E_UNITS["pixels"] if controller == "hu" else None


def loop_and_post(built, folder: RunFolder, head: dict, writer: ChunkWriter, viewer,
                  files: dict, lost: list[str], headless: bool, progress: bool,
                  replay: bool, compiling: CompileWatch | None, speed: float,
                  intr: Interrupts, plots: bool) -> dict:
    """The loop, the ground truth, the plots, the replay and the final summary."""
    result, wall = _loop(built, folder, writer, viewer, headless, progress, speed, intr)
    in_loop = intr.pending()  # a signal in the loop (or before it)
    failure = result.error if isinstance(result.error, OutputError) else None
    stats, sampled, truth_ticks, err = _truth(built, result, writer, intr, in_loop, lost)
    failure = failure or err
    summary = _summary(built, head, result, stats, writer, wall)
    written: list[Path] = []
    failure = _plots(built, folder, summary, sampled, writer, lost, written, intr, in_loop,
                     plots, failure)
    failure = _replay(folder, viewer, replay, sampled, writer, files, lost, intr, failure)
    _videos(built, folder, summary, files, lost)
    summary["files"] = files
    if compiling is not None:
        summary["compile_s"] = round(compiling.seconds, 3)  # 0 once the kernels are cached
    if failure is not None:
        summary["output_error"] = str(failure)
    if viewer is not None and headless:  # nothing left for it: closed before the summary
        viewer.close()
    summary = _final(folder, summary, lost, truth_ticks, written, intr, in_loop)
    if failure is not None:
        raise OutputError(f"{failure}; kept in {folder.path}: summary.json and the "
                          f"signals ({kept_ticks(writer.rows)}); lost: "
                          f"{', '.join(dict.fromkeys(summary.get('lost', []))) or 'nothing else'}"
                          ) from failure
    return summary


def _loop(built, folder: RunFolder, writer: ChunkWriter, viewer, headless: bool,
          progress: bool, speed: float, intr: Interrupts):
    """The closed loop, its log written chunk by chunk; its result and wall time."""
    load_kernels(built.plant, built.camera, built.controller, built.sensor, built.dt)  # untimed
    t0 = time.perf_counter()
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
        if built.sensor is not None:
            built.sensor.close()
    return result, time.perf_counter() - t0


def _truth(built, result, writer: ChunkWriter, intr: Interrupts, in_loop, lost: list[str]):
    """The ground truth after the loop (:func:`post_process`), folded into the run's
    numbers: the stats, the sampled rows, the ticks with truth and a write failure."""
    ex = built.extra_summary
    target = ex.get("target_points_world")
    stats = RunStats(built.feature_rows, built.dt,
                     None if built.collision is None else built.collision.pair_names,
                     None if target is None else np.mean(target, axis=0),
                     ex.get("image_size"),
                     getattr(getattr(built.plant.body, "resolver", None), "ramp_ticks", 0))
    robot = getattr(built.plant.body, "robot", None)
    if robot is not None:  # the commands' acceleration and jerk against the arm's limits
        stats.dynamics, stats.rows = (robot.a_max, robot.j_max), writer.rows
    sampled, truth_ticks, failure = None, 0, None
    try:  # a signal in the loop still gets the truth; one after it stops it
        sampled, truth_ticks, _ = post_process(
            built, result, writer, stats,
            should_stop=(lambda: None) if in_loop else intr.pending)
    except OutputError as err:
        failure = err
        lost += ["truth (V, true errors)", "plots"]
    if truth_ticks < writer.rows and "truth (V, true errors)" not in lost:
        lost.append(f"truth (V, true errors) after {kept_ticks(truth_ticks)}")
    return stats, sampled, truth_ticks, failure


def _summary(built, head: dict, result, stats: RunStats, writer: ChunkWriter,
             wall: float) -> dict:
    """The summary's numbers: the run's status, stats, resolver and sensor, the gains."""
    resolver = getattr(built.plant.body, "resolver", None)
    if resolver is not None:
        result.extra.update(solver=resolver.solver,
                            solver_fallback_ticks=resolver.fallback_ticks,
                            singularity_threshold=resolver.singularity_threshold)
        if hasattr(resolver, "report"):
            result.extra["resolver_report"] = resolver.report()
    if built.sensor is not None:
        result.extra.update(built.sensor.summary())
    ex = built.extra_summary
    summary = {**head, "robot": built.robot_name, "status": result.status,
               "dt_s": result.dt, "wall_time_s": wall,
               **stats.summary(), "initial_pixels": built.initial_pixels,
               **ex, **result.extra, "converge_px": built.converge_px}
    summary["gain_overrides"] = dict(ex.get("gains") or {})
    summary["gains"] = built.gains
    summary["ticks"] = writer.rows  # what the signals hold, whatever the post-step did
    if writer.rows:
        summary["duration_s"] = (writer.rows - 1) * built.dt
    if isinstance(result.error, RunInterrupted):
        summary["signal"] = signame(result.error.signum)
    if result.status == "finished" and summary["final_pixel_error_px"] is not None \
            and summary["final_pixel_error_px"] <= built.converge_px:
        summary["status"] = "converged"
    if "OutOfView" in summary["status"] and "min_image_margin_px" in summary:
        summary["min_image_margin_px"] = 0.0  # the tick that left was not logged
    if built.outcome is not None:
        summary["outcome"] = built.outcome(summary)
    return summary


def _plots(built, folder: RunFolder, summary: dict, sampled, writer: ChunkWriter,
           lost: list[str], written: list[Path], intr: Interrupts, in_loop, plots: bool,
           failure: OutputError | None) -> OutputError | None:
    """Write the PNG plots (their names in ``summary["plots"]``); the run's failure."""
    if failure is not None:
        lost.append("plots")
    elif sampled is None or writer.rows == 0:
        summary["plots"] = []  # stopped at tick 0: nothing to plot
    elif not plots:
        summary["plots"], summary["plots_skipped"] = [], "not asked for (--no-plots)"
    elif intr.pending() and not in_loop:
        summary["plots"] = []
        lost.append("plots")
    else:
        try:
            z_star = built.extra_summary.get("z_star_true")
            write_plots(folder.path, sampled, built.pixel_groups,
                        z_star if isinstance(z_star, float) else None, e_units(built),
                        should_stop=None if in_loop else intr.pending, written=written)
        except OSError as err:
            failure = OutputError(f"cannot write the plots: {err}")
            lost.append("plots")
        except RunInterrupted:
            lost.append("plots (the rest)" if written else "plots")
        summary["plots"] = [p.name for p in written]
    return failure


def _replay(folder: RunFolder, viewer, replay: bool, sampled, writer: ChunkWriter,
            files: dict, lost: list[str], intr: Interrupts,
            failure: OutputError | None) -> OutputError | None:
    """Export the replay HTML; the run's failure."""
    if viewer is None or not replay:
        return failure
    if intr.pending() or failure is not None or sampled is None or writer.rows == 0:
        lost.append("replay")
        return failure
    try:
        viewer.export(folder / "replay.html", sampled)
        files["replay"] = "replay.html"
    except OSError as err:
        failure = OutputError(f"cannot write the replay: {err}")
        lost.append("replay")
    return failure


def _videos(built, folder: RunFolder, summary: dict, files: dict, lost: list[str]) -> None:
    """The filmed desired video (saved from memory) and the camera's video, as files."""
    filmed = built.teaching.info.get("desired_video_file")
    if filmed is not None:
        try:
            files["desired_video"] = filmed.save(folder.path).name  # from memory
        except OSError:
            lost.append("desired video")
    for k in ("desired_video", "desired_video_residual_px"):
        if k in built.teaching.info:
            summary[k] = built.teaching.info[k]
    video = getattr(built.sensor, "video_path", None)
    if video is not None:
        files["camera_video"] = str(Path(video).relative_to(folder.path))


def _final(folder: RunFolder, summary: dict, lost: list[str], truth_ticks: int,
            written: list[Path], intr: Interrupts, in_loop) -> dict:
    """Write the final summary; a signal after the loop makes it ``interrupted`` with
    what was kept (checked again after the write, for a signal during it)."""
    for _ in range(2):
        signum = intr.pending()
        if signum and summary["status"] != "interrupted":
            summary.update(status="interrupted", signal=signame(signum),
                           interrupted_during="post-processing")
            summary.pop("outcome", None)
        if signum:
            files = summary.get("files", {})
            summary["kept"] = ["summary.json", f"signals/ ({kept_ticks(summary['ticks'])})",
                               f"truth ({kept_ticks(truth_ticks)})",
                               *[p.name for p in written],
                               *(["replay.html"] if "replay" in files else [])]
        if lost:
            summary["lost"] = list(dict.fromkeys(lost))
        summary = folder.write_summary(summary)  # never missing: in place on a full disk
        if intr.pending() == signum:
            break
    return summary


def report(built, folder: RunFolder, summary: dict, files: dict,
           compiling: CompileWatch | None = None) -> None:
    """Print the run's outcome and where its results are."""
    if compiling is not None and compiling.count:
        print(f"compiled {compiling.count} kernels in {compiling.seconds:.1f} s",
              file=sys.stderr)
    px = summary["final_pixel_error_px"]
    print(f"{built.name}: {summary['status']}; final pixel error "
          f"{'n/a' if px is None else f'{px:.4g}'} px")
    ratio = summary.get("twist_shortfall_ratio") or 0.0
    if summary.get("twist_shortfall_ticks") and ratio > SHORTFALL_NOTE_RATIO:
        print(f"the resolver gave up part of the twist on {summary['twist_shortfall_ticks']}"
              f" ticks (twist_shortfall_ratio {ratio:.3g} > {SHORTFALL_NOTE_RATIO:g}): a "
              "joint's position, velocity, acceleration or jerk bound, or an obstacle "
              "(active_bounds in the signals)")
    print(f"results: {folder.path.resolve()}")
    if "replay" in files:
        print(f"replay:  {(folder / 'replay.html').resolve()}")


