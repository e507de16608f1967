"""The compiled tick of the closed loop: :class:`CompiledTick` runs the kernels of
:mod:`armservo.sim.tick` (and of :mod:`armservo.sim.sensor_tick` for a sensor) around
Pinocchio's kinematics and the QP solver, block by block; :func:`armservo.sim.loop.
run_closed_loop` drives it and replays a failing tick through the Python path.
"""

from __future__ import annotations

import math
from time import perf_counter

import numpy as np
import pinocchio as pin

from armservo import status as st
from armservo._jit import entry_point, preload
from armservo.control.quaternion_tracking import step_3_3
from armservo.errors import ConfigError, ResolverError
from armservo.robot.qp_kernels import ramp_in
from armservo.sim import sensor_tick as SK
from armservo.sim import tick as K
from armservo.sim.log import SignalLog
from armservo.sim.plants import ArmBody, FreeBody, ServoPlant
from armservo.sim.sensor import Sensor

__all__ = ["CompiledTick"]


class CompiledTick:
    """The fast path: the compiled kernels of :mod:`armservo.sim.tick` around Pinocchio's
    kinematics and the QP solver."""

    @staticmethod
    def supports(plant, camera, controller) -> bool:
        return (isinstance(plant, ServoPlant) and type(plant.body) in (ArmBody, FreeBody)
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
        self._ep = self._gep = None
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

    def _generic_entry_points(self, k: int, t: float, dt: float, M_body, M_cam, J):
        """The generic path's kernels bound to the types of the first tick's arguments, as
        :meth:`_entry_points` (the same buffers every tick; Pinocchio's arrays keep their
        layout)."""
        if self._gep is None:
            c, buf = self.controller, self.log.buffer
            self._gep = (
                entry_point(self.sense, buf, k, t, self.lay, M_body, M_cam, self.pts,
                            self.cam, self.p, self.q, self.q_lim),
                entry_point(ramp_in, self.qp[1]),
                entry_point(c.kernel, self.p, t, dt, *c.kernel_args),
                entry_point(K.command, buf, k, self.lay, c.out, J, self.q, *self.qp),
                None if self.held is None else
                entry_point(SK.hold, buf, k, t, self.lay, self.p, *self.held.arrays))
        return self._gep

    def _measure_and_command(self, k: int, t: float, dt: float, M_body, M_cam, J) -> int:
        """The generic path: sense, the controller's own kernel, command (three calls)."""
        log, c = self.log, self.controller
        sense, ramp, law, command, hold = self._generic_entry_points(k, t, dt, M_body, M_cam,
                                                                     J)
        s = sense(log.buffer, k, t, self.lay, M_body, M_cam, self.pts, self.cam, self.p,
                  self.q, self.q_lim)
        if s != st.OK:
            return s
        exposed = False
        if self.held is not None:
            if self.held.rendered and self.held.due(t):
                self._expose(t, M_body)
                exposed = True
            s = hold(log.buffer, k, t, self.lay, self.p, *self.held.arrays)
            if s != st.OK:
                return s
        s = law(self.p, t, dt * ramp(self.qp[1]), *c.kernel_args)  # as the twist
        if s != st.OK:
            return s
        if not command(log.buffer, k, self.lay, c.out, J, self.q, *self.qp):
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
            from armservo.vision.render_homography import load_kernel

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
        preload(ramp_in, self.qp[1])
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
