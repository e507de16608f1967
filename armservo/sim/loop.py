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

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from time import perf_counter

import numpy as np
import pinocchio as pin
from tqdm import tqdm

from armservo import status as st
from armservo._jit import entry_point, preload
from armservo.control.quaternion_tracking import step_3_3
from armservo.errors import (
    ArmservoError,
    ConfigError,
    InfeasibleQPError,
    OutputError,
    ResolverError,
    RunInterrupted,
)
from armservo.sim import sensor_tick as SK
from armservo.sim import tick as K
from armservo.sim.log import SignalLog
from armservo.sim.plants import ArmBody, FreeBody, ServoPlant
from armservo.sim.sensor import Sensor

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
    out = controller.update(p, t, dt)  # pixels only
    if sensor is not None:
        sensor.desired = out.p_d
    row = {"t": t, "p": p, "p_d": out.p_d, "e": out.e, "q_tilde": out.q_tilde,
           "twist": out.twist, "z_hat": out.z_hat, "camera_pose": T_wc.homogeneous[:3],
           "body_pose": plant.body_pose().homogeneous[:3], **out.extra, **plant.state(),
           **seen}
    row.update(plant.idle() if last else plant.apply(out.twist, dt))
    log.append(**row)


class CompiledTick:
    """The fast path: the compiled kernels of :mod:`armservo.sim.tick` around Pinocchio's
    kinematics and the QP solver."""

    @staticmethod
    def supports(plant, camera, controller) -> bool:
        return (isinstance(plant, ServoPlant) and isinstance(plant.body, ArmBody | FreeBody)
                and getattr(camera, "model", "") in ("pinhole", "catadioptric")
                and hasattr(controller, "kernel") and hasattr(controller, "kernel_args"))

    @staticmethod
    def senses(sensor) -> bool:
        """Whether the compiled tick does what ``sensor`` does: none, or a sensor whose
        frame rate, latency and (exact features') pixel noise
        :mod:`armservo.sim.sensor_tick` runs, rendered frames exposed in Python."""
        return sensor is None or (
            isinstance(sensor, Sensor) and type(sensor).__call__ is Sensor.__call__
            and type(sensor)._expose is Sensor._expose)

    def __init__(self, plant: ServoPlant, camera, controller, log: SignalLog, sensor=None):
        self.plant, self.controller, self.log = plant, controller, log
        body, mount = plant.body, plant.mount
        parts = [x for x in (plant.body_points, plant.world_points, plant.directions)
                 if x is not None]
        counts = [0 if x is None else len(x) for x in (plant.body_points, plant.world_points,
                                                       plant.directions)]
        self.pts = np.ascontiguousarray(np.vstack(parts))
        self.lay = np.concatenate((log.offsets(K.SIGNALS),
                                   [*counts, int(mount.on_body is not None), 0],
                                   _extra_columns(log, controller))).astype(np.int64)
        if camera.model == "catadioptric":  # the unified model (5-4), (5-17)
            self.sense = K.sense_5_17
            self.cam = np.vstack((camera.A, [*camera.resolution, camera.min_denominator],
                                  [camera.xi, camera._cos_rim, 0.0]))
        else:
            self.sense = K.sense
            self.cam = np.vstack((camera.A, [*camera.resolution, camera.min_depth]))
        self.p = np.empty((sum(counts), 2))
        # the sensor's schedule, delay queue, noise and held measurement, compiled
        self.held = None if sensor is None else SK.HeldSensor(sensor, log, sum(counts))
        self.path = mount.path if mount.on_body is None else None
        self.M_cam = (mount.on_body if mount.on_body is not None else
                      mount.path(0.0)).homogeneous.copy()
        self.arm = isinstance(body, ArmBody)
        self.J0 = np.zeros((6, 0))
        self.fused = controller.kernel is step_3_3 and self.sense is K.sense
        self._ep = None
        self._closed_inline = False
        if self.arm:
            robot, res = body.robot, body.resolver
            self.robot, self.res = robot, res
            self.q = body.q
            self.q_lim = robot.q_lim
            self.qd, self.v = body.qd, np.zeros(robot.nv)
            self.R = np.zeros(res.result_size)
            self.wd = res.wd  # shared: solve_qp reads the tick's twist and damping there
            self.qp = (self.wd, res.P)
            # the QP's closed form called here (the lean tick of the resolver)
            self._closed_inline = bool(getattr(res, "_plain_daqp", False)
                                       and getattr(res, "_lean_tick", False))
        else:
            self.M_body = body.T.homogeneous.copy()
            self.q, self.q_lim = np.zeros(0), np.zeros((3, 0))
            self.wd = np.zeros(16)
            self.qp = (self.wd, np.zeros((13, 0)))

    def sync(self) -> None:
        """Bring the plant's Python state up to the kernels' (before a Python tick)."""
        if not self.arm:
            self.plant.body.T = pin.SE3(self.M_body)
        if self.held is not None:
            self.held.sync()

    def _measure_and_command(self, k: int, t: float, dt: float, M_body, M_cam, J) -> int:
        """The generic path: sense, the controller's own kernel, command (three calls)."""
        log, c = self.log, self.controller
        s = self.sense(log.buffer, k, t, self.lay, M_body, M_cam, self.pts, self.cam, self.p,
                    self.q, self.q_lim)
        if s != st.OK:
            return s
        exposed = False
        if self.held is not None:
            if self.held.rendered and self.held.due(t):
                self._expose(t, M_body)
                exposed = True
            s = SK.hold(log.buffer, k, t, self.lay, self.p, *self.held.arrays)
            if s != st.OK:
                return s
        s = c.kernel(self.p, t, dt, *c.kernel_args)
        if s != st.OK:
            return s
        if not K.command(log.buffer, k, self.lay, c.out, J, self.q, *self.qp):
            return st.DEGENERATE
        if exposed:  # the frame's video overlay: this tick's desired pixels
            n = self.p.shape[0]
            self.held.sensor.desired = c.out[14:14 + 2 * n].reshape(n, 2).copy()
        return st.OK

    def _expose(self, t: float, M_body) -> None:
        """A rendered frame exposed at ``t`` by the sensor, in Python (after
        :func:`~armservo.sim.tick.sense`: ``p`` holds the exact pixels)."""
        T_body = pin.SE3(np.array(M_body))
        self.held.expose(t, self.plant.mount.pose(t, T_body), T_body, self.p.copy())

    def run(self, k0: int, k1: int, n: int, dt: float,
            timer: np.ndarray | None = None) -> tuple[int, int]:
        """Ticks ``k0 .. k1 - 1``; returns ``(k, status)`` of the first that failed, or
        ``(k1, OK)``. ``timer`` (length ``k1 - k0``) receives each tick's duration, s."""
        self.wd[8] = dt
        run = self._run_arm if self.arm else self._run_free
        if self.held is None:
            return run(k0, k1, n, dt, timer)
        while True:  # the sensor's noise drawn ahead, block by block
            self.held.refill(k1 - k0)
            k, s = run(k0, k1, n, dt, timer)
            if s != SK.NEED_NOISE:
                return k, s
            if timer is not None:
                timer = timer[k - k0:]
            k0 = k

    def _run_free(self, k0, k1, n, dt, timer):
        log, M_body, M_cam, path = self.log, self.M_body, self.M_cam, self.path
        out, clock = self.controller.out, perf_counter
        for k in range(k0, k1):
            t0 = clock()
            t = k * dt
            if path is not None:
                M_cam = path(t).homogeneous
            s = self._measure_and_command(k, t, dt, M_body, M_cam, self.J0)
            if s != st.OK:
                return k, s
            if k < n:
                K.se3_integrate(M_body, out[0:6], dt)
            log.n = k + 1 - log.base
            if timer is not None:
                timer[k - k0] = clock() - t0
        return k1, st.OK

    def _entry_points(self):
        """The arm tick's kernels bound to the types of this run's buffers (no numba type
        dispatch per call): every array passed is owned here or fresh from Pinocchio and
        daqp, C-contiguous float64."""
        if self._ep is None:
            nv, c = self.robot.nv, self.controller
            J, M, x = np.zeros((6, nv)), np.eye(4), np.zeros(nv)
            buf, lay, q = self.log.buffer, self.lay, self.q
            wd, P = self.qp
            args = (buf, 0, lay, M, self.M_cam, self.pts, self.cam, self.p, q, self.q_lim,
                    *c.kernel_args[:6], c.out, J, wd, P)
            if not self.fused:
                tick = None
            elif self.held is None:
                tick = entry_point(K.tick_3_3, *args)
            else:
                tick = entry_point(SK.tick_3_3_held, *args, *self.held.arrays)
            self._ep = (tick,
                        entry_point(K.apply, buf, 0, lay, x, P, wd, self.R, self.qd, self.v,
                                    q, self.q_lim, True),
                        entry_point(K.clamp, np.zeros(q.shape[0]), q, self.q_lim),
                        entry_point(K.apply_closed, buf, 0, lay, P, wd, self.res.C, self.R,
                                    self.qd, self.v, q, self.q_lim, True)
                        if self._closed_inline else None)
        return self._ep

    def load(self) -> None:
        """Compile, or load from the cache, every kernel :meth:`run` calls, for the types
        of this run's buffers (nothing is called: no state changes)."""
        log, c, lay, k, t = self.log, self.controller, self.lay, 0, 0.0
        buf = log.buffer
        if self.path is not None:
            self.path(0.0)  # the camera's path: whatever it evaluates
        if self.held is not None and self.held.rendered:
            from armservo.vision.render import load_kernel

            load_kernel()
        if self.arm:
            self._entry_points()
            preload(K.idle, buf, k, lay, self.q.shape[0])
            if self.fused and (self.held is None or not self.held.rendered):
                return
            J, M_body = np.zeros((6, self.robot.nv)), np.eye(4)
        else:
            J, M_body = self.J0, self.M_body
            preload(K.se3_integrate, M_body, c.out[0:6], t)
        preload(self.sense, buf, k, t, lay, M_body, self.M_cam, self.pts, self.cam, self.p,
                self.q, self.q_lim)
        if self.held is not None:
            preload(SK.hold, buf, k, t, lay, self.p, *self.held.arrays)
        preload(c.kernel, self.p, t, t, *c.kernel_args)
        preload(K.command, buf, k, lay, c.out, J, self.q, *self.qp)

    def _run_arm(self, k0, k1, n, dt, timer):
        log, lay, pts, cam, p, q, q_lim = self.log, self.lay, self.pts, self.cam, self.p, \
            self.q, self.q_lim
        buf, res, M_cam, path = log.buffer, self.res, self.M_cam, self.path
        model, data, fid = self.robot.model, self.robot.data, res.frame_id
        wd, P = self.qp
        H, f, lb, ub, A0, sense = res.H, res.f, res.lb, res.ub, getattr(res, "A0", None), \
            getattr(res, "sense", None)
        qd, R, v = self.qd, self.R, self.v
        daqp = res._daqp if getattr(res, "_plain_daqp", False) else None  # inline call
        C = res.C if self._closed_inline else None
        euclidean = self.robot.euclidean
        ctrl = self.controller
        out, kargs = ctrl.out, ctrl.kernel_args
        fused, J0, clock = self.fused, self.J0, perf_counter
        geo, m_ref, times, coef, par, state = kargs[:6] if fused else (None,) * 6
        LOCAL = pin.LOCAL
        tick, apply, clamp, apply_closed = self._entry_points()
        held = self.held is not None
        rendered = held and self.held.rendered  # frames exposed in Python when due
        if held:  # noise: this block's array
            sf, si, ring_t, ring_m, ring_p, cur, noise = self.held.arrays
            due = self.held.due
        for k in range(k0, k1):
            t0 = clock()
            pin.computeJointJacobians(model, data, q)  # kinematics
            M_body = pin.updateFramePlacement(model, data, fid).homogeneous
            J = pin.getFrameJacobian(model, data, fid, LOCAL) if k < n else J0
            if path is not None:
                M_cam = path(k * dt).homogeneous
            if fused and held and not (rendered and due(k * dt)):
                s = tick(buf, k, lay, M_body, M_cam, pts, cam, p, q, q_lim, geo, m_ref,
                         times, coef, par, state, out, J, wd, P, sf, si, ring_t, ring_m,
                         ring_p, cur, noise)
            elif fused and not held:
                s = tick(buf, k, lay, M_body, M_cam, pts, cam, p, q, q_lim, geo, m_ref,
                         times, coef, par, state, out, J, wd, P)
            else:
                s = self._measure_and_command(k, k * dt, dt, M_body, M_cam, J)
            if s != st.OK:
                return k, s
            if k < n:
                # no bound binds: the closed form, applied in the same call
                if apply_closed is None or not apply_closed(buf, k, lay, P, wd, C, R, qd, v,
                                                            q, q_lim, euclidean):
                    if daqp is not None:
                        x, _, flag, _ = daqp(H, f, A0, ub, lb, sense)
                        if flag < 1:
                            return k, st.DEGENERATE
                    else:
                        try:
                            x = res.solve_qp(q, wd[10:16], lb, ub)
                        except ResolverError:
                            return k, st.DEGENERATE
                    apply(buf, k, lay, x, P, wd, R, qd, v, q, q_lim, euclidean)
                if not euclidean:
                    clamp(pin.integrate(model, q, v), q, q_lim)
            else:
                K.idle(buf, k, lay, q.shape[0])
            log.n = k + 1 - log.base
            if timer is not None:
                timer[k - k0] = clock() - t0
        return k1, st.OK


def _extra_columns(log: SignalLog, controller) -> tuple[int, int]:
    """The first column and the size of a compiled law's own signals (``extra_signals``,
    logged by :func:`armservo.sim.tick.command`): adjacent columns, in their order."""
    signals = getattr(controller, "extra_signals", ())
    if not signals:
        return -1, 0
    first, size = log.columns[signals[0][0]], 0
    for name, shape in signals:
        if log.columns[name] != first + size or log.shapes[name] != tuple(shape):
            raise ConfigError(f"the law's signal {name!r} is not logged after the previous one")
        size += math.prod(shape)
    return first, size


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
    if CompiledTick.senses(sensor) and CompiledTick.supports(plant, camera, controller):
        CompiledTick(plant, camera, controller,
                     SignalLog(1, log_shapes(plant, controller, sensor)), sensor).load()
        return
    if getattr(sensor, "target", None) is not None:  # rendered frames
        from armservo.vision.render import load_kernel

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
        Show a progress bar.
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
    else:
        load_kernels(plant, camera, controller, sensor, dt)
    every = max(1, int(round(on_tick_every / dt)))
    block = every if (on_tick is not None or speed) else 256
    status, error = "finished", None
    bar = tqdm(total=n_steps, desc=label, disable=not progress, unit="tick", mininterval=0.5,
               leave=False)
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
        plant.stop()
        status, error = "interrupted", err
    except ArmservoError as err:
        plant.stop()
        status, error = f"stopped: {type(err).__name__}: {err}", err
    finally:
        bar.close()
        if fast is not None:
            fast.sync()
    if sink is not None:
        try:
            log.flush(keep=True)  # the last chunk
        except OutputError as err:
            if error is None or isinstance(error, RunInterrupted):
                status, error = f"stopped: OutputError: {err}", err
    return RunResult(log, status, log.ticks, dt, error)
