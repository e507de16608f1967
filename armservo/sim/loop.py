"""The closed loop: camera pose, synthetic projection, controller, plant.

Each tick ``k`` (``t = k dt``): the plant's kinematics, the pixels of the feature
points (then of the vanishing points) in the camera, the controller from those pixels
only, then the plant realises the twist over ``[t, t + dt]``. Row ``k`` of the log holds
the state of tick ``k`` and the command applied from it; the last row holds the final
state with a zero command.

A controller with a compiled step (``kernel``, ``kernel_args``, ``out``), a pinhole
camera and a camera on the body or fixed run the compiled tick of
:mod:`armservo.sim.tick`; everything else runs the same kernels one Python call at a
time. A tick that fails is replayed through the Python path, which raises the typed
error with its detail.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from time import perf_counter

import numpy as np
import pinocchio as pin
from tqdm import tqdm

from armservo import status as st
from armservo.errors import ArmservoError, InfeasibleQPError, ResolverError
from armservo.robot.resolver import ACTIVE_TOLERANCE
from armservo.sim import tick as K
from armservo.sim.log import SignalLog
from armservo.sim.plants import ArmBody, FreeBody, ServoPlant

__all__ = ["RunResult", "CompiledTick", "run_closed_loop", "measure", "se3_to_vec",
           "log_shapes"]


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
                 last: bool) -> None:
    T_wc, X, D = plant.sense(t)  # forward kinematics, camera pose
    p = measure(camera, T_wc, X, D)  # synthetic projection
    out = controller.update(p, t, dt)  # pixels only
    row = {"t": t, "p": p, "p_d": out.p_d, "e": out.e, "q_tilde": out.q_tilde,
           "twist": out.twist, "z_hat": out.z_hat, "camera_pose": T_wc.homogeneous[:3],
           "body_pose": plant.body_pose().homogeneous[:3], **out.extra, **plant.state()}
    row.update(plant.idle() if last else plant.apply(out.twist, dt))
    log.append(**row)


class CompiledTick:
    """The fast path: the compiled kernels of :mod:`armservo.sim.tick` around Pinocchio's
    kinematics and the QP solver."""

    @staticmethod
    def supports(plant, camera, controller) -> bool:
        return (isinstance(plant, ServoPlant) and isinstance(plant.body, ArmBody | FreeBody)
                and getattr(camera, "model", "") == "pinhole"
                and hasattr(controller, "kernel") and hasattr(controller, "kernel_args"))

    def __init__(self, plant: ServoPlant, camera, controller, log: SignalLog):
        self.plant, self.controller, self.log = plant, controller, log
        body, mount = plant.body, plant.mount
        parts = [x for x in (plant.body_points, plant.world_points, plant.directions)
                 if x is not None]
        counts = [0 if x is None else len(x) for x in (plant.body_points, plant.world_points,
                                                       plant.directions)]
        self.pts = np.ascontiguousarray(np.vstack(parts))
        self.rows = counts[0] + counts[1] + counts[2]
        self.lay = np.concatenate((log.offsets(K.SIGNALS),
                                   [*counts, int(mount.on_body is not None)])).astype(np.int64)
        self.A = camera.A
        self.cam = np.array([*camera.resolution, camera.min_depth], dtype=float)
        self.p = np.empty((self.rows, 2))
        self.path = mount.path if mount.on_body is None else None
        self.M_cam = (mount.on_body if mount.on_body is not None else
                      mount.path(0.0)).homogeneous.copy()
        self.arm = isinstance(body, ArmBody)
        if self.arm:
            robot, res = body.robot, body.resolver
            self.robot, self.res = robot, res
            self.q = body.q
            self.q_lim = np.vstack((robot.q_min, robot.q_max))
            self.bq = robot.bounded_q_idx.astype(np.int64)
            self.qd, self.achieved, self.v = body.qd, np.zeros(6), np.zeros(robot.nv)
        else:
            self.M_body = body.T.homogeneous.copy()
            self.q, self.q_lim, self.bq = np.zeros(0), np.zeros((2, 0)), np.zeros(0, np.int64)
        self.J0 = np.zeros((6, 0))

    def sync(self) -> None:
        """Bring the plant's Python state up to the kernels' (before a Python tick)."""
        if not self.arm:
            self.plant.body.T = pin.SE3(self.M_body)

    def run(self, k0: int, k1: int, n: int, dt: float,
            timer: np.ndarray | None = None) -> tuple[int, int]:
        """Ticks ``k0 .. k1 - 1``; returns ``(k, status)`` of the first that failed, or
        ``(k1, OK)``. ``timer`` (length ``k1 - k0``) receives each tick's duration, s."""
        log, lay, pts, A, cam, p = self.log, self.lay, self.pts, self.A, self.cam, self.p
        buf, q, q_lim, bq, rows = log.buffer, self.q, self.q_lim, self.bq, self.rows
        kern, kargs, out = self.controller.kernel, self.controller.kernel_args, \
            self.controller.out
        M_cam, path, arm = self.M_cam, self.path, self.arm
        if arm:
            robot, res = self.robot, self.res
            model, data, fid = robot.model, robot.data, res.frame_id
            lim, idx, w, damping, gain, H, fb = res.lim, res.idx, res.weights, res.damping, \
                res.k, res.H, res.fb
            qd, achieved, v = self.qd, self.achieved, self.v
            daqp = getattr(res, "_daqp", None) if not res.solver_options else None
            J = self.J0
        else:
            M_body, J = self.M_body, self.J0
        clock = perf_counter
        for k in range(k0, k1):
            t0 = clock()
            t = k * dt
            if arm:  # kinematics, the controlled frame's pose and Jacobian
                pin.computeJointJacobians(model, data, q)
                M_body = pin.updateFramePlacement(model, data, fid).homogeneous
                J = pin.getFrameJacobian(model, data, fid, pin.LOCAL)
            if path is not None:
                M_cam = path(t).homogeneous
            s = K.sense(buf, k, t, lay, M_body, M_cam, pts, A, cam, p, q, q_lim, bq)
            if s != st.OK:
                return k, s
            s = kern(p, t, dt, *kargs)
            if s != st.OK:
                return k, s
            last = k == n
            if not K.command(buf, k, lay, out, rows, self.J0 if last else J, q,
                             lim if arm else q_lim, idx if arm else q_lim.astype(np.int64),
                             w if arm else cam, damping if arm else 0.0,
                             gain if arm else 0.0, H if arm else q_lim, fb if arm else q_lim):
                return k, st.DEGENERATE
            if last:
                K.idle(buf, k, lay, q.shape[0] if arm else 0)
            elif arm:
                if daqp is not None:
                    x, _, flag, _ = daqp(H, fb[0], res.A0, fb[2], fb[1], res.sense)
                    if flag < 1:
                        return k, st.DEGENERATE
                else:
                    try:
                        x = res._solve_qp(fb[1], fb[2])
                    except ResolverError:
                        return k, st.DEGENERATE
                K.apply(buf, k, lay, x, fb, J, out[0:6], qd, achieved, dt, v, ACTIVE_TOLERANCE)
                K.clamp(pin.integrate(model, q, v), q, q_lim, bq)
            else:
                K.se3_integrate(M_body, out[0:6], dt)
            log.n = k + 1
            if timer is not None:
                timer[k - k0] = clock() - t0
        return k1, st.OK


def log_shapes(plant, controller) -> dict[str, tuple[int, ...]]:
    """The signals of a run and their shapes."""
    _, X, D = plant.sense(0.0)
    N = X.shape[0] + (0 if D is None else D.shape[0])
    shapes = {"t": (), "p": (N, 2), "p_d": (N, 2), "e": (3,), "q_tilde": (4,), "twist": (6,),
              "z_hat": (), "camera_pose": (7,), "body_pose": (7,)}
    shapes.update(plant.log_shapes())
    shapes.update(controller.log_shapes())
    return shapes


def run_closed_loop(plant, camera, controller, duration: float, dt: float,
                    on_tick: Callable[[float, object], None] | None = None,
                    progress: bool = True, label: str = "servo",
                    on_tick_every: float = 1.0 / 30.0) -> RunResult:
    """Run the visual servo loop for ``duration`` seconds at step ``dt``.

    A typed error (features leaving the image, points behind the camera, an infeasible
    QP, ...) stops the plant and ends the run with ``status = "stopped: <reason>"``; the
    log is kept.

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
    """
    n_steps = int(round(duration / dt))
    log = SignalLog(n_steps + 1, log_shapes(plant, controller))
    fast = CompiledTick(plant, camera, controller, log) \
        if CompiledTick.supports(plant, camera, controller) else None
    every = max(1, int(round(on_tick_every / dt)))
    block = every if on_tick is not None else 256
    status, error = "finished", None
    bar = tqdm(total=n_steps, desc=label, disable=not progress, unit="tick", mininterval=0.5,
               leave=False)
    k = 0
    try:
        while k <= n_steps:
            k1 = min(n_steps + 1, k + block)
            if fast is not None:
                k, s = fast.run(k, k1, n_steps, dt)
                if s != st.OK:  # replay the tick in Python: the typed error and its detail
                    fast.sync()
                    _python_tick(plant, camera, controller, log, k, k * dt, dt, k == n_steps)
                    if s == st.DEGENERATE:
                        raise InfeasibleQPError(f"the QP of tick {k} failed")
                    st.raise_for(s, f"tick {k}")
            else:
                for j in range(k, k1):
                    _python_tick(plant, camera, controller, log, j, j * dt, dt, j == n_steps)
                k = k1
            if on_tick is not None:
                if fast is not None:
                    fast.sync()
                    plant.sense((k - 1) * dt)
                on_tick((k - 1) * dt, plant)
            bar.update(min(k, n_steps) - bar.n)
    except ArmservoError as err:
        plant.stop()
        status, error = f"stopped: {type(err).__name__}: {err}", err
    finally:
        bar.close()
        if fast is not None:
            fast.sync()
    return RunResult(log, status, log.n, dt, error)
