"""The closed loop: camera pose, synthetic projection, controller, plant.

Each tick ``k`` (``t = k dt``): the plant's kinematics, the pixels of the feature
points (then of the vanishing points) in the camera, the controller from those pixels
only, then the plant realises the twist over ``[t, t + dt]``. Row ``k`` of the log holds
the state of tick ``k`` and the command applied from it; the last row holds the final
state with a zero command.

A controller with a compiled step (``kernel``, ``kernel_args``, ``out``), a pinhole
or a central catadioptric camera and a camera on the body or fixed run the compiled tick
of :mod:`armservo.sim.tick`, with the sensor's frame rate, latency, held measurement and
exact features' pixel noise in :mod:`armservo.sim.sensor_tick` (rendered frames are
exposed in Python, on their ticks only); everything else runs the same kernels one
Python call at a time. A tick that fails is replayed through the Python path, which
raises the typed error with its detail. :func:`load_kernels` (called by
:func:`run_closed_loop` before its first tick) compiles or loads from the cache the
kernels of a run, so that none is loaded inside the loop.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from time import perf_counter

import numpy as np
import pinocchio as pin
from tqdm import tqdm

from armservo import status as st
from armservo._jit import preload
from armservo.errors import (
    ArmservoError,
    InfeasibleQPError,
    OutputError,
    RunInterrupted,
)
from armservo.sim import tick as K
from armservo.sim.compiled import CompiledTick
from armservo.sim.log import SignalLog
from armservo.sim.plants import ramp_share
from armservo.sim.servo_tick import servo_tick

__all__ = ["RunResult", "CompiledTick", "run_closed_loop", "load_kernels", "measure",
           "se3_to_vec", "log_shapes"]


def se3_to_vec(T: pin.SE3) -> np.ndarray:
    """``[x, y, z, qx, qy, qz, qw]`` of a pose (pinocchio's storage order)."""
    return pin.SE3ToXYZQUAT(T)


def measure(camera, T_wc: pin.SE3, points: np.ndarray,
            directions: np.ndarray | None = None) -> np.ndarray:
    """Pixels of world points, then of world directions (points at infinity, seen through
    the camera's rotation only), in the camera at ``T_wc``."""
    R, x = T_wc.rotation, T_wc.translation
    p = camera.project((points - x) @ R)  # R^T (X - x), row-wise
    if directions is None:
        return p
    return np.vstack((p, camera.project(directions @ R)))


@dataclass
class RunResult:
    """Outcome of a closed-loop run.

    Attributes
    ----------
    log : SignalLog
    status : str
        ``"finished"`` or ``"stopped: <reason>"`` (set to ``"converged"`` by the runner).
    steps : int
        Ticks run.
    dt : float
    error : Exception or None
        The error that stopped the run.
    """

    log: SignalLog
    status: str
    steps: int
    dt: float
    error: Exception | None = None
    extra: dict = field(default_factory=dict)


def _python_tick(plant, camera, controller, log: SignalLog, k: int, t: float, dt: float,
                 last: bool, sensor=None) -> None:
    T_wc, X, D = plant.sense(t)  # forward kinematics, camera pose
    p = measure(camera, T_wc, X, D)  # synthetic projection
    seen = {}
    if sensor is not None:  # frames, detection, frame rate, latency, noise
        p, seen = sensor(t, T_wc, plant.body_pose(), p)
    state = plant.state()  # of this tick, before the step
    body = getattr(plant, "body", None)
    resolver = None if last else getattr(body, "resolver", None)
    if resolver is not None:  # an arm: the Servo's tick (pixels only), then the plant's step
        out, res = servo_tick(controller, resolver, plant.q, p, t, dt, forward=False)
        command = body.realise(res, dt)
    else:
        out = controller.update(p, t, dt * ramp_share(plant))  # pixels only
        command = plant.idle() if last else plant.apply(out.twist, dt)
    if sensor is not None:
        sensor.desired = out.p_d
    row = {"t": t, "p": p, "p_d": out.p_d, "e": out.e, "q_tilde": out.q_tilde,
           "twist": out.twist, "z_hat": out.z_hat, "camera_pose": T_wc.homogeneous[:3],
           "body_pose": plant.body_pose().homogeneous[:3], **out.extra, **state, **seen}
    row.update(command)
    log.append(**row)


def log_shapes(plant, controller, sensor=None) -> dict[str, tuple[int, ...]]:
    """The signals of a run and their shapes."""
    _, X, D = plant.sense(0.0)
    N = X.shape[0] + (0 if D is None else D.shape[0])
    shapes = {"t": (), "p": (N, 2), "p_d": (N, 2), "e": (3,), "q_tilde": (4,), "twist": (6,),
              "z_hat": (), "camera_pose": (7,), "body_pose": (7,)}
    shapes.update(plant.log_shapes())
    shapes.update(controller.log_shapes())
    if sensor is not None:
        shapes.update(sensor.log_shapes(N))
    return shapes


def load_stop_kernels(plant) -> None:
    """The kernels of the plant's resolver that run outside the tick: the ramp-in's
    scale and the controlled stop's step (every run ends in a stop)."""
    res = getattr(getattr(plant, "body", None), "resolver", None)
    P = getattr(res, "P", None)
    if P is None or not hasattr(res, "stop_step"):
        return
    from armservo.robot.qp_kernels import ramp_in, stop_command

    preload(ramp_in, P)
    nv = P.shape[1]
    preload(stop_command, np.zeros(res.robot.nq), res.wd, P, np.zeros(nv))


def load_kernels(plant, camera, controller, sensor=None, dt: float = 1e-3) -> None:
    """Compile, or load from the disk cache, the kernels a run of ``plant``, ``camera``
    and ``controller`` calls in its loop, before the loop: the compiled tick's, or on the
    Python path the projection's and the controller's (its own kernel, else one update
    from the exact pixels of tick 0, its state restored as after a rejected sample).
    Leaves every state as it was.

    Parameters
    ----------
    plant, camera, controller, sensor, dt
        As :func:`run_closed_loop`.
    """
    load_stop_kernels(plant)
    if CompiledTick.senses(sensor) and CompiledTick.supports(plant, camera, controller):
        CompiledTick(plant, camera, controller,
                     SignalLog(1, log_shapes(plant, controller, sensor)), sensor).load()
        return
    if getattr(sensor, "target", None) is not None:  # rendered frames
        from armservo.vision.render_homography import load_kernel

        load_kernel()
    T_wc, X, D = plant.sense(0.0)  # as log_shapes: the state of tick 0
    try:
        p = np.ascontiguousarray(measure(camera, T_wc, X, D), dtype=float)
        if hasattr(controller, "kernel") and hasattr(controller, "kernel_args"):
            preload(controller.kernel, p, 0.0, float(dt), *controller.kernel_args)
        elif hasattr(controller, "_snapshot") and hasattr(controller, "_restore"):
            snap = controller._snapshot()
            try:
                controller.update(p, 0.0, float(dt))
            finally:
                controller._restore(snap)
    except ArmservoError:  # the first tick says why, with its detail
        pass


def run_closed_loop(plant, camera, controller, duration: float, dt: float,
                    on_tick: Callable[[float, object], None] | None = None,
                    progress: bool = True, label: str = "servo",
                    on_tick_every: float = 1.0 / 30.0, sink=None, chunk_s: float = 1.0,
                    should_stop: Callable[[], int | None] | None = None,
                    speed: float | None = None, sensor=None) -> RunResult:
    """Run the visual servo loop for ``duration`` seconds at step ``dt``.

    A typed error (features leaving the image, points behind the camera, an infeasible
    QP, a log that cannot be written, ...) stops the plant and ends the run with
    ``status = "stopped: <reason>"``; the log is kept. A stop request ends it with
    ``status = "interrupted"`` after the current tick.

    Parameters
    ----------
    plant : armservo.sim.plants.Plant
    camera : PinholeCamera or CatadioptricCamera
    controller : armservo.control.base.Controller
    duration, dt : float
        Seconds.
    on_tick : callable, optional
        ``on_tick(t, plant)`` every ``on_tick_every`` seconds (viewer updates).
    progress : bool
        Show a progress bar (on a terminal only: none in a log file or a pipe).
    label : str
        Progress-bar label.
    on_tick_every : float
        Period of ``on_tick``, s.
    sink : callable, optional
        ``sink(rows, first_tick)`` (a :class:`~armservo.sim.signals.ChunkWriter`'s
        ``write``): the log is kept in chunks of ``chunk_s`` seconds and each full chunk
        goes to the sink, the last one at the end. Without it the whole run stays in
        memory.
    chunk_s : float
        Seconds of simulated time per chunk.
    should_stop : callable, optional
        Called between blocks of ticks; a non-zero return (a signal number) stops the
        arm and ends the run as ``"interrupted"``.
    speed : float, optional
        Pace the loop to ``speed`` times real time (None or 0: as fast as it runs).
    sensor : armservo.sim.sensor.Sensor, optional
        What the controller receives instead of the exact projection of every tick
        (rendered frames, detection, frame rate, latency, noise): in the compiled tick
        when :meth:`CompiledTick.senses` it (rendered frames exposed in Python), else
        Python ticks.
    """
    n_steps = int(round(duration / dt))
    cap = n_steps + 1 if sink is None else min(n_steps + 1, max(1, int(chunk_s / dt + 1e-9)))
    log = SignalLog(cap, log_shapes(plant, controller, sensor), sink)
    fast = CompiledTick(plant, camera, controller, log, sensor) \
        if CompiledTick.senses(sensor) and CompiledTick.supports(plant, camera, controller) \
        else None
    if fast is not None:
        fast.load()  # no kernel loads inside the loop (nothing to do once loaded)
        load_stop_kernels(plant)
    else:
        load_kernels(plant, camera, controller, sensor, dt)
    every = max(1, int(round(on_tick_every / dt)))
    block = every if (on_tick is not None or speed) else 256
    status, error = "finished", None
    bar = tqdm(total=n_steps, desc=label, disable=None if progress else True, unit="tick",
               mininterval=0.5, leave=False)  # None: on a terminal only
    k, wall0 = 0, perf_counter()
    try:
        while k <= n_steps:
            k1 = min(n_steps + 1, k + block, log.base + log.capacity)
            if fast is not None:
                k, s = fast.run(k, k1, n_steps, dt)
                if s != st.OK:  # replay the tick in Python: the typed error and its detail
                    fast.sync()
                    _python_tick(plant, camera, controller, log, k, k * dt, dt, k == n_steps,
                                 sensor)
                    if s == st.DEGENERATE:
                        raise InfeasibleQPError(f"the QP of tick {k} failed")
                    st.raise_for(s, f"tick {k}")
            else:
                for j in range(k, k1):
                    _python_tick(plant, camera, controller, log, j, j * dt, dt, j == n_steps,
                                 sensor)
                k = k1
            if log.n == log.capacity and k <= n_steps:
                log.flush()  # the chunk to disk
                if fast is not None:
                    fast.lay[K._BASE] = log.base
            if on_tick is not None:
                if fast is not None:
                    fast.sync()
                    plant.sense((k - 1) * dt)
                on_tick((k - 1) * dt, plant)
            bar.update(min(k, n_steps) - bar.n)
            if should_stop is not None and (signum := should_stop()):
                raise RunInterrupted(signum)
            if speed:  # real time: wait for the wall clock to catch up
                lag = wall0 + k * dt / speed - perf_counter()
                if lag > 0:
                    time.sleep(lag)
    except RunInterrupted as err:
        status, error = "interrupted", err
    except ArmservoError as err:
        status, error = f"stopped: {type(err).__name__}: {err}", err
    finally:
        bar.close()
        if fast is not None:
            fast.sync()
        # every run ends in a controlled stop (jerk-limited with the dynamics limits)
        stop = {"reason": status, "t": float(max(log.ticks - 1, 0) * dt),
                **(plant.stop() or {})}
    if sink is not None:
        try:
            log.flush(keep=True)  # the last chunk
        except OutputError as err:
            if error is None or isinstance(error, RunInterrupted):
                status, error = f"stopped: OutputError: {err}", err
    return RunResult(log, status, log.ticks, dt, error, {"stops": [stop]})
