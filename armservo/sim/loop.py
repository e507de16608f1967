"""The closed loop: camera pose, synthetic projection, controller, plant.

A *plant* realises the commanded body twist of the camera: exactly on SE(3) for a
free-flying camera (the dissertation's setting), or through the QP resolver and
the integrator on a robot arm.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import pinocchio as pin
from tqdm import tqdm

from armservo.errors import ArmservoError
from armservo.sim.log import SignalLog
from armservo.sim.scene import points_in_frame

__all__ = ["Plant", "FreeFlyingCamera", "FreeFlyingPatch", "RunResult", "run_closed_loop",
           "se3_to_vec", "tick"]


class Plant(Protocol):
    """What the loop needs from whatever moves the camera or the patch."""

    def sense(self, t: float) -> tuple[pin.SE3, np.ndarray | None]:
        """Kinematics at time ``t``: the camera pose ``T_world_camera`` and the world
        feature points if they move (None: the scenario's static points)."""

    def camera_pose(self) -> pin.SE3:
        """Pose of the camera in the world at the last :meth:`sense`."""

    def apply(self, twist: np.ndarray, dt: float) -> dict[str, np.ndarray | float]:
        """Realise a body twist of the controlled frame for one step; return log signals."""

    def stop(self) -> None:
        """Stop moving (zero velocity)."""

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """Shapes of the signals :meth:`apply` returns."""


class FreeFlyingCamera:
    """A camera whose body twist is realised exactly: ``T <- T exp(xi dt)`` on SE(3).

    Parameters
    ----------
    T_world_camera : pinocchio.SE3
        Initial pose.
    """

    def __init__(self, T_world_camera: pin.SE3):
        self.T = pin.SE3(T_world_camera)

    def sense(self, t: float) -> tuple[pin.SE3, None]:
        """The camera pose; the points are the scenario's static ones."""
        return self.T, None

    def camera_pose(self) -> pin.SE3:
        """Current pose of the camera in the world."""
        return self.T

    def apply(self, twist: np.ndarray, dt: float) -> dict[str, np.ndarray | float]:
        """Integrate the body twist ``(v, w)`` exactly over ``dt`` (zero-order hold)."""
        self.T = self.T * pin.exp6(pin.Motion(twist * dt))
        return {}

    def stop(self) -> None:
        """Nothing to stop: the free-flying camera has no velocity state."""

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """No extra signals."""
        return {}


class FreeFlyingPatch:
    """A fixed camera and a patch whose body twist is realised exactly on SE(3).

    The camera-to-hand setting of Section 3.4 without a robot: the controlled frame
    is the patch frame F.

    Parameters
    ----------
    T_world_camera : pinocchio.SE3
        Pose of the fixed camera.
    T_world_patch : pinocchio.SE3
        Initial pose of the patch frame.
    patch_points : numpy.ndarray, shape (N, 3)
        Feature points ``s_i`` in the patch frame.
    """

    def __init__(self, T_world_camera: pin.SE3, T_world_patch: pin.SE3,
                 patch_points: np.ndarray):
        self.T_wc = pin.SE3(T_world_camera)
        self.T = pin.SE3(T_world_patch)
        self.s = np.asarray(patch_points, dtype=float)
        self._points = np.empty_like(self.s)

    def sense(self, t: float) -> tuple[pin.SE3, np.ndarray]:
        """The fixed camera's pose and the patch points in the world."""
        np.matmul(self.s, self.T.rotation.T, out=self._points)
        self._points += self.T.translation
        return self.T_wc, self._points

    def camera_pose(self) -> pin.SE3:
        """The fixed camera's pose."""
        return self.T_wc

    def patch_pose(self) -> pin.SE3:
        """Current pose of the patch frame."""
        return self.T

    def apply(self, twist: np.ndarray, dt: float) -> dict[str, np.ndarray | float]:
        """Integrate the patch's body twist ``(v_e, w_e)`` exactly over ``dt``."""
        self.T = self.T * pin.exp6(pin.Motion(twist * dt))
        return {"patch_pose": pin.SE3ToXYZQUAT(self.T)}

    def stop(self) -> None:
        """Nothing to stop."""

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """The patch pose is logged."""
        return {"patch_pose": (7,)}


def se3_to_vec(T: pin.SE3) -> np.ndarray:
    """``[x, y, z, qx, qy, qz, qw]`` of a pose (pinocchio's storage order)."""
    return pin.SE3ToXYZQUAT(T)


@dataclass
class RunResult:
    """Outcome of a closed-loop run.

    Attributes
    ----------
    log : SignalLog
    status : str
        ``"finished"`` or ``"stopped: <reason>"`` (set to ``"converged"`` by the caller).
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


def tick(plant: Plant, camera, points_world: np.ndarray, controller, t: float, dt: float,
         pts_c: np.ndarray, apply: bool = True, directions_world: np.ndarray | None = None):
    """One control tick: camera pose, projection, controller from pixels, plant.

    ``directions_world`` are points at infinity (vanishing points): they are seen
    through the camera's rotation only, and their pixels follow the points' pixels.

    Returns ``(T_world_camera, pixels, ServoOutput, plant signals)``.
    """
    T_wc, moving = plant.sense(t)  # forward kinematics and camera pose
    T_cw = T_wc.inverse()
    points_in_frame(T_cw, points_world if moving is None else moving, out=pts_c)
    p = camera.project(pts_c)  # synthetic projection
    if directions_world is not None:
        p = np.vstack((p, camera.project(directions_world @ T_cw.rotation.T)))
    out = controller.update(p, t, dt)  # pixels only
    signals = plant.apply(out.twist, dt) if apply else {}  # resolver and integrator
    return T_wc, p, out, signals


def run_closed_loop(plant: Plant, camera, points_world: np.ndarray, controller,
                    duration: float, dt: float,
                    truth: Callable[[float, object], dict] | None = None,
                    truth_shapes: dict[str, tuple[int, ...]] | None = None,
                    on_tick: Callable[[float, object], None] | None = None,
                    progress: bool = True, label: str = "servo",
                    directions_world: np.ndarray | None = None) -> RunResult:
    """Run the visual servo loop for ``duration`` seconds at step ``dt``.

    Each tick: the camera pose, the synthetic projection of the feature points,
    the controller (from pixels only), the plant. A typed error (features leaving
    the image, points behind the camera, an infeasible QP, ...) stops the plant and
    ends the run with ``status = "stopped: <reason>"``; the log is kept.

    Parameters
    ----------
    plant : Plant
    camera : PinholeCamera or a camera with the same ``project`` method
    points_world : numpy.ndarray, shape (N, 3)
        Feature points in the world frame.
    controller
        Has ``update(p, t, dt) -> ServoOutput``.
    duration, dt : float
        Seconds.
    truth : callable, optional
        ``truth(t, plant) -> dict`` of ground-truth signals, for checks only.
    truth_shapes : dict, optional
        Shapes of the truth signals.
    on_tick : callable, optional
        ``on_tick(t, plant)`` after each tick (viewer updates).
    progress : bool
        Show a progress bar.
    label : str
        Progress-bar label.
    directions_world : numpy.ndarray, shape (M, 3), optional
        Directions of vanishing points (points at infinity) in the world; their pixels
        are appended to the points' pixels.
    """
    n_steps = int(round(duration / dt))
    N = points_world.shape[0] + (0 if directions_world is None else len(directions_world))
    shapes = {
        "t": (), "p": (N, 2), "p_d": (N, 2), "e": (3,), "q_tilde": (4,), "twist": (6,),
        "z_hat": (), "camera_pose": (7,),
    }
    shapes.update(plant.log_shapes())
    if hasattr(controller, "log_shapes"):
        shapes.update(controller.log_shapes())
    shapes.update(truth_shapes or {})
    log = SignalLog(n_steps + 1, shapes)
    status, error = "finished", None
    pts_c = np.empty((points_world.shape[0], 3))
    bar = tqdm(total=n_steps, desc=label, disable=not progress, unit="tick", mininterval=0.5,
               leave=False)
    k = 0
    try:
        for k in range(n_steps + 1):
            t = k * dt
            T_wc, p, out, _ = tick(plant, camera, points_world, controller, t, dt, pts_c,
                                   apply=False, directions_world=directions_world)
            row = {"t": t, "p": p, "p_d": out.p_d, "e": out.e, "q_tilde": out.q_tilde,
                   "twist": out.twist, "z_hat": out.z_hat, "camera_pose": se3_to_vec(T_wc)}
            row.update(out.extra)
            if truth is not None:  # ground truth at the sensed state, for checks only
                row.update(truth(t, plant))
            if k < n_steps:
                row.update(plant.apply(out.twist, dt))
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
