"""Scripted motions of a frame: the desired motion of a scenario, a camera's path.

Poses are relative to a start pose and come from either a body twist integrated
exactly on SE(3), or a displacement ``delta(t)`` in se(3) mapped by ``exp6``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from armservo.geometry.rotations import rot_x, rot_z

__all__ = ["Motion", "smooth_displacement", "drone_path"]


@dataclass(frozen=True)
class Motion:
    """The desired motion of the controlled frame, relative to its desired start.

    Exactly one of ``twist`` (a body twist ``t -> (v, w)``, integrated exactly on SE(3))
    and ``displacement`` (``t -> delta`` in se(3), the pose ``exp6(delta)`` in the frame
    ``axes``) is given. After ``span`` seconds the frame rests.
    """

    twist: Callable[[float], np.ndarray] | None = None
    displacement: Callable[[float], np.ndarray] | None = None
    span: float = float("inf")
    axes: np.ndarray = field(default_factory=lambda: np.eye(3))

    def poses(self, n: int, dt: float) -> list[pin.SE3]:
        """Relative poses at ``k dt``, ``k = 0..n``, held after ``span``."""
        n_move = n if not np.isfinite(self.span) else min(n, int(round(self.span / dt)))
        out = [pin.SE3.Identity()]
        if self.twist is not None:
            T = pin.SE3.Identity()
            for k in range(n_move):
                T = T * pin.exp6(pin.Motion(np.asarray(self.twist(k * dt), float) * dt))
                out.append(T)
        else:
            X = pin.SE3(self.axes, np.zeros(3))
            for k in range(1, n_move + 1):
                out.append(X * pin.exp6(pin.Motion(self.displacement(k * dt))) * X.inverse())
        out += [out[-1]] * (n - n_move)
        return out


def smooth_displacement(end: np.ndarray, mid: np.ndarray, move_time: float):
    """``delta(t) = end (1 - cos(pi s)) / 2 + mid sin^2(pi s)``, ``s = t / move_time``
    clipped to [0, 1]: at rest at both ends, ``end`` at the end."""
    end, mid = np.asarray(end, float), np.asarray(mid, float)

    def delta(t: float) -> np.ndarray:
        s = min(max(t / move_time, 0.0), 1.0)
        return end * 0.5 * (1.0 - math.cos(math.pi * s)) + mid * math.sin(math.pi * s) ** 2

    return delta


def drone_path(T0: pin.SE3, speed: float, yaw: float, roll: float):
    """A slow scripted path of camera I: translations ``speed [sin 3t, sin 2t, sin t]``
    integrated, and small yaw and roll oscillations."""
    R0, x0 = T0.rotation.copy(), T0.translation.copy()

    def pose(t: float) -> pin.SE3:
        c = speed * np.array(((1.0 - math.cos(3 * t)) / 3.0, (1.0 - math.cos(2 * t)) / 2.0,
                              1.0 - math.cos(t)))
        R = R0 @ rot_z(yaw * math.sin(0.5 * t)) @ rot_x(roll * math.sin(0.7 * t))
        return pin.SE3(R, x0 + R0 @ c)

    return pose
