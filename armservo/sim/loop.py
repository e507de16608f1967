"""The closed loop: camera pose, synthetic projection, controller, plant.

Each tick ``k`` (``t = k dt``): the plant's kinematics, the pixels of the feature
points (then of the vanishing points) in the camera, the controller from those pixels
only, then the plant realises the twist over ``[t, t + dt]``. Row ``k`` of the log holds
the state of tick ``k`` and the command applied from it; the last row holds the final
state with a zero command.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from tqdm import tqdm

from armservo.errors import ArmservoError
from armservo.sim.log import SignalLog

__all__ = ["RunResult", "run_closed_loop", "measure", "se3_to_vec"]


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


def run_closed_loop(plant, camera, controller, duration: float, dt: float,
                    on_tick: Callable[[float, object], None] | None = None,
                    progress: bool = True, label: str = "servo") -> RunResult:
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
        ``on_tick(t, plant)`` after each tick (viewer updates).
    progress : bool
        Show a progress bar.
    label : str
        Progress-bar label.
    """
    n_steps = int(round(duration / dt))
    T_wc, X, D = plant.sense(0.0)
    N = X.shape[0] + (0 if D is None else D.shape[0])
    shapes = {"t": (), "p": (N, 2), "p_d": (N, 2), "e": (3,), "q_tilde": (4,), "twist": (6,),
              "z_hat": (), "camera_pose": (7,), "body_pose": (7,)}
    shapes.update(plant.log_shapes())
    shapes.update(controller.log_shapes())
    log = SignalLog(n_steps + 1, shapes)
    status, error = "finished", None
    bar = tqdm(total=n_steps, desc=label, disable=not progress, unit="tick", mininterval=0.5,
               leave=False)
    k = 0
    try:
        for k in range(n_steps + 1):
            t = k * dt
            T_wc, X, D = plant.sense(t)  # forward kinematics, camera pose
            p = measure(camera, T_wc, X, D)  # synthetic projection
            out = controller.update(p, t, dt)  # pixels only
            row = {"t": t, "p": p, "p_d": out.p_d, "e": out.e, "q_tilde": out.q_tilde,
                   "twist": out.twist, "z_hat": out.z_hat, "camera_pose": se3_to_vec(T_wc),
                   "body_pose": se3_to_vec(plant.body_pose()), **out.extra, **plant.state()}
            row.update(plant.apply(out.twist, dt) if k < n_steps else plant.idle())
            log.append(**row)
            if on_tick is not None:
                on_tick(t, plant)
            if k % 256 == 0:
                bar.update(min(256, n_steps - bar.n))
    except ArmservoError as err:
        plant.stop()
        status, error = f"stopped: {type(err).__name__}: {err}", err
    finally:
        bar.close()
    return RunResult(log, status, k, dt, error)
