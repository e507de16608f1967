"""``armservo servo``: the servo on a driver, fed by a camera source, into a run folder.

The loop runs on the driver's clock: read ``(t, q)``, poll the camera for the newest
frame, detect the printed target's features in it, :meth:`Servo.step`, send the command.
A frame that loses a feature, a stalled camera (the watchdog), a camera file that ends,
a signal (SIGINT, SIGTERM), a driver error or any exception turn it into the servo's
jerk-limited stop; then the driver's own stop; then the folder: ``summary.json`` (the
status and why, the camera's frames read, delivered, dropped and late, the stops, the
largest joint velocity, acceleration and jerk of the commands over their limits),
``signals/commands.npz`` (every command), the plots and ``camera.mp4``.

``--driver none`` is a dry run: the arm model rests at ``q`` and the commands it would
have been sent are recorded and checked against the limits.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from armservo.errors import ArmservoError, ConfigError

__all__ = ["run_servo", "DRIVERS", "TARGET_HALF_SIDE"]

DRIVERS = ("none", "franky")
"""``--driver``: a dry run, or a Franka through franky (``armservo[franka]``)."""

TARGET_HALF_SIDE = 0.05
"""Default half side of the printed target's square of feature points, m."""

if TYPE_CHECKING:
    import numpy as np

_CODES = {"servoing": 0, "stopping": 1, "stopped": 2}


def _check(driver: str, host: str | None, desired_video, out, overwrite: bool, dt: float,
           duration: float | None, half_side: float, law: str = "hu") -> None:
    from armservo.input_files import check_desired_video
    from armservo.servo_laws import FRAME_LAWS
    from armservo.sim.run_folder import RunFolder

    if law not in FRAME_LAWS:
        raise ConfigError(f"--law must be one of {list(FRAME_LAWS)} (the printed target's "
                          f"detector finds no vanishing points, and the camera is a "
                          f"pinhole on the wrist: no mirror, fixed or moving camera), got "
                          f"{law!r}")
    if driver not in DRIVERS:
        raise ConfigError(f"--driver must be one of {list(DRIVERS)}, got {driver!r}")
    if driver == "franky" and not host:
        raise ConfigError("--driver franky needs --host (the robot's address)")
    if driver == "none" and host:
        raise ConfigError("--host is the robot's address: --driver none drives no robot")
    for name, x, hi in (("dt", dt, 0.1), ("target-half-side", half_side, 10.0)):
        if not (isinstance(x, int | float) and math.isfinite(x) and 0 < x <= hi):
            raise ConfigError(f"--{name} must be a number in (0, {hi:g}], got {x!r}")
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise ConfigError(f"--duration must be a number > 0 s, got {duration!r}")
    if desired_video is None:
        raise ConfigError("--desired-video is required: the desired image sequence")
    check_desired_video(desired_video)
    if out is not None:
        RunFolder.check(out, overwrite)


def _robot_and_driver(driver: str, host, robot, q, dt: float, live: bool,
                      realtime: bool = True):
    import numpy as np

    from armservo.robot import load_robot

    if driver == "franky":
        from armservo.drivers.franky_driver import FrankyDriver

        drv = FrankyDriver(host, None if robot is None else load_robot(robot), dt=dt,
                           realtime=realtime)
        return drv.robot, drv
    from armservo.drivers.resting import RestingDriver

    rob = load_robot(robot or "ur5")
    q0 = rob.q_home if q is None else np.asarray(q, float)
    return rob, RestingDriver(rob, q0, dt, realtime=live)


class _Log:
    """Every tick's command, and the frames for the video."""

    def __init__(self) -> None:
        self.rows: dict[str, list] = {k: [] for k in (
            "t", "q", "qd", "status", "pixel_error_px", "twist", "e", "q_tilde", "frame")}

    def add(self, t: float, q, cmd, frame_index: int) -> None:
        import numpy as np

        r = self.rows
        r["t"].append(t)
        r["q"].append(np.asarray(q, float))
        r["qd"].append(cmd.qd)
        r["status"].append(_CODES[cmd.status.split(":")[0]])
        r["pixel_error_px"].append(cmd.pixel_error_px)
        r["twist"].append(cmd.twist)
        r["e"].append(cmd.e)
        r["q_tilde"].append(cmd.q_tilde)
        r["frame"].append(frame_index)

    def arrays(self) -> dict[str, np.ndarray]:
        import numpy as np

        return {k: np.array(v) for k, v in self.rows.items()}


def _ratios(a: dict, robot, dt: float) -> dict:
    """The commands' largest |qd| / v_max, |qdd| / a_max and |qddd| / j_max, from rest,
    differenced over the robot time between them (``dt`` where it did not advance)."""
    import numpy as np

    if len(a["qd"]) == 0:
        return {"max_joint_velocity_ratio": 0.0, "max_joint_acceleration_ratio": 0.0,
                "max_joint_jerk_ratio": 0.0}
    qd = np.vstack([np.zeros((2, robot.nv)), a["qd"]])  # at rest before the first
    t = np.concatenate(([a["t"][0] - 2 * dt, a["t"][0] - dt], a["t"]))
    h = np.diff(t)
    h = np.where(h > 0.0, h, dt)[:, None]
    acc = np.diff(qd, axis=0) / h
    jerk = np.diff(acc, axis=0) / h[1:]
    return {"max_joint_velocity_ratio": float(np.max(np.abs(qd) / robot.v_max)),
            "max_joint_acceleration_ratio": float(np.max(np.abs(acc) / robot.a_max)),
            "max_joint_jerk_ratio": float(np.max(np.abs(jerk) / robot.j_max))}


def run_servo(*, camera: str, desired_video, driver: str = "none", host: str | None = None,
              robot: str | None = None, q=None, normal=None, law: str = "hu", out=None,
              overwrite: bool = False,
              dt: float = 1e-3, duration: float | None = None,
              target_half_side: float = TARGET_HALF_SIDE, watchdog_periods: int = 5,
              dynamics_limits: bool = True, resolver: str | None = None,
              secondary: str | None = None, video: bool = True, plots: bool = True,
              realtime: bool = True, verbose: bool = True) -> dict:
    """Run the servo on ``driver`` with frames from ``camera`` and write the run folder.

    Parameters
    ----------
    camera : str
        A camera source (:data:`armservo.vision.sources.SOURCE_FORMS`).
    desired_video : path
        The desired image sequence: a video of the target (its frames at its rate).
    driver : str
        ``"none"`` (a dry run: the arm model at rest) or ``"franky"``.
    host : str, optional
        The robot's address (franky).
    robot : str, optional
        A shipped robot or a robot TOML (default ``ur5``; with franky: the FR3 of the URDF
        the robot serves).
    q : array_like, optional
        The dry run's configuration (default the config's home).
    normal : array_like, optional
        The target plane's normal ``n*`` in the desired camera frame (Section 3.3); needed
        when the desired video shows one view (it does not move).
    law : str
        ``"hu"`` (Section 3.3), or a baseline: ``"ibvs"``, ``"2.5d"``, ``"pbvs"`` (its
        known patch: the printed target's square).
    out : path, optional
        The run folder (default ``runs/servo/<time>``).
    dt : float
        Control period, s.
    duration : float, optional
        Robot time after which the servo stops (default: until the camera ends or stalls).
    target_half_side : float
        Half side of the printed target's square of feature points, m.
    watchdog_periods : int
        Frame periods without a new frame before the stop.
    resolver, secondary : str, optional
        The resolver's backend and null-space objective (default the robot config's, as
        ``armservo run``).
    realtime : bool
        franky: require a real-time kernel (libfranka's default); False for a simulator.

    Returns
    -------
    dict
        The summary (also in ``summary.json``).

    Raises
    ------
    ConfigError, VideoIOError, FeatureLostError, OutputError, DriverError
        Found before the folder is created (nothing written): bad options, a camera or
        desired video that cannot be read, a desired video without the target, a
        driver that cannot connect.
    """
    from armservo.geometry.camera import PinholeCamera
    from armservo.interrupts import Interrupts
    from armservo.servo import Servo
    from armservo.sim.run import signame
    from armservo.sim.run_folder import RunFolder
    from armservo.vision.features import CornerDetector
    from armservo.vision.sources import open_source
    from armservo.vision.target import Target

    _check(driver, host, desired_video, out, overwrite, dt, duration, target_half_side, law)
    started = time.strftime("%Y-%m-%dT%H:%M:%S")
    source = open_source(camera)
    try:
        rob, drv = _robot_and_driver(driver, host, robot, q, dt, source.live, realtime)
        try:
            spec = rob.config.camera
            cam = PinholeCamera(spec.A, spec.resolution, lens=spec.lens)
            patch = Target.square_patch(target_half_side)
            detector = CornerDetector(patch, cam)
            period = 1.0 / source.fps if source.fps else dt
            servo = Servo(rob, Path(desired_video), normal=normal, detector=detector, dt=dt,
                          frame_period=period, watchdog_periods=watchdog_periods,
                          dynamics_limits=dynamics_limits, law=law, resolver=resolver,
                          secondary=secondary,
                          target=patch.points if law == "pbvs" else None)
            folder = RunFolder(out, overwrite) if out is not None else \
                RunFolder.fresh("runs", "servo")
        except BaseException:
            drv.stop()
            raise
    except BaseException:
        source.close()
        raise
    head = {"armservo_run": True, "scenario": "servo", "command": "servo", "law": law,
            "driver": driver, "resolver": servo.resolver.backend,
            "secondary_objective": getattr(servo.resolver.secondary, "kind", "none"),
            "robot": rob.config.name, "camera": camera, "desired_video": str(desired_video),
            "status": "running", "started": started, "folder": str(folder.path.resolve())}
    folder.write_summary(head, provisional=True)
    log, status, extra = _Log(), "finished", {}
    writer = None
    if video:
        from armservo.vision.video import VideoWriter

        writer = VideoWriter(folder / "camera.mp4", fps=source.fps or 30.0)
    with Interrupts() as intr:
        intr.in_loop = True
        try:
            status = _loop(servo, drv, source, detector, cam, log, writer, duration, intr)
            if intr.pending() is not None:
                extra["signal"] = signame(intr.pending())
        except BaseException as err:  # the arm first, then the folder
            status = f"error: {type(err).__name__}: {err}"
            with contextlib.suppress(BaseException):
                servo.halt(drv, f"{type(err).__name__}: {err}")
        finally:
            with contextlib.suppress(BaseException):
                drv.stop()
            source.close()
            if writer is not None:
                with contextlib.suppress(Exception):
                    writer.close()
        summary = _finish(folder, head, status, extra, log, servo, source, rob, dt, writer,
                          plots)
    if verbose:
        print(f"servo: {summary['status']}", file=sys.stderr)
        print(f"results: {folder.path.resolve()}", file=sys.stderr)
    return summary


def _loop(servo, drv, source, detector, cam, log: _Log, writer, duration, intr) -> str:
    """Servo until stopped; the status of the run."""
    from armservo.sim.run import signame
    from armservo.vision.video import overlay

    t, q, _ = drv.read_state()
    t0, cmd, index, why = t, None, -1, None
    while True:
        frame = None if servo.stopping else source.poll(t)
        if intr.pending() is not None and not servo.stopping:
            why = f"interrupted ({signame(intr.pending())})"
            cmd = servo.stop(q, t, why)
        elif frame is not None:
            index = frame.index
            uv = None
            try:
                uv = detector.detect(frame.image)
            except ArmservoError as err:  # features lost in this frame
                cmd = servo.stop(q, t, f"{type(err).__name__}: {err}")
            else:
                cmd = servo.step(q, uv, t)
            if writer is not None:
                desired = cmd.p_d
                if desired is not None and cam.lens is not None:
                    desired = cam.lens.distort(desired, cam.A)
                writer.write(overlay(frame.image, uv, desired,
                                     text=f"t = {t - t0:.3f} s  {cmd.status[:60]}"))
        elif source.ended and not servo.stopping:
            why = "the camera's file ended" if not source.live else \
                f"the camera ended: {getattr(source, 'error', '')}"
            cmd = servo.stop(q, t, why)
        elif duration is not None and t - t0 >= duration and not servo.stopping:
            why = f"duration reached ({duration:g} s)"
            cmd = servo.stop(q, t, why)
        else:
            cmd = servo.step(q, None, t)  # held, or the watchdog's stop
        log.add(t, q, cmd, index)
        drv.command(cmd.qd)
        if cmd.stopped:
            break
        t, q, _ = drv.read_state()
    reason = cmd.status.partition(": ")[2]
    if intr.pending() is not None:
        return "interrupted"
    if reason == why and (why == "the camera's file ended" or why.startswith("duration")):
        return "finished"
    return f"stopped: {reason}"


def _finish(folder, head: dict, status: str, extra: dict, log: _Log, servo, source, rob,
            dt: float, writer, plots: bool) -> dict:
    import numpy as np

    a = log.arrays()
    files = {"summary": "summary.json"}
    with contextlib.suppress(OSError):
        (folder / "signals").mkdir(exist_ok=True)
        np.savez(folder / "signals" / "commands.npz", **a)
        files["signals"] = "signals/commands.npz"
    serv = a["status"] == 0 if len(a["t"]) else np.zeros(0, bool)
    err = a["pixel_error_px"][serv] if len(a["t"]) else np.zeros(0)
    summary = {**head, "status": status, **extra,
               "duration_s": float(a["t"][-1] - a["t"][0]) if len(a["t"]) else 0.0,
               "ticks": int(len(a["t"])), "servoing_ticks": int(serv.sum()),
               "final_pixel_error_px": float(err[-1]) if len(err) else None,
               "min_pixel_error_px": float(np.min(err)) if len(err) else None,
               "stops": servo.stops, **source.stats(), **_ratios(a, rob, dt),
               "dt_s": dt}
    r = summary
    summary["commands_within_limits"] = bool(
        r["max_joint_velocity_ratio"] <= 1 + 1e-9 and r["max_joint_acceleration_ratio"]
        <= 1 + 1e-9 and r["max_joint_jerk_ratio"] <= 1 + 1e-9)
    if writer is not None and writer.count:
        files["camera_video"] = str(Path(writer.path).relative_to(folder.path))
    if plots and len(a["t"]):
        with contextlib.suppress(Exception):
            files.update(_plots(folder, a))
    summary["files"] = files
    return folder.write_summary(summary)


def _plots(folder, a: dict) -> dict:
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = a["t"] - a["t"][0]
    out = {}
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.semilogy(t, np.where(a["status"] == 0, a["pixel_error_px"], np.nan))
    ax.set(xlabel="t (s)", ylabel="largest pixel error (px)", title="servo: pixel error")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(folder / "pixel_error.png", dpi=100)
    plt.close(fig)
    out["pixel_error_plot"] = "pixel_error.png"
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(t, a["qd"])
    ax.set(xlabel="t (s)", ylabel="qd (rad/s)", title="servo: joint velocity commands")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(folder / "joint_velocity.png", dpi=100)
    plt.close(fig)
    out["joint_velocity_plot"] = "joint_velocity.png"
    return out
