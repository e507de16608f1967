"""The kinematic driver: the commanded joint velocity is realised exactly.

``q <- integrate(robot, q, qd, dt)`` (exact on the configuration manifold, clamped into
the position limits), what :class:`~armservo.sim.plants.ArmBody` does.
"""

from __future__ import annotations

import numpy as np

from armservo.robot import Robot, integrate
from armservo.robot.inputs import check_dt, check_start, check_vector

__all__ = ["KinematicDriver"]


class KinematicDriver:
    """A plant without dynamics: the joints move at the commanded velocity.

    Parameters
    ----------
    robot : Robot
    q0 : numpy.ndarray
        Initial configuration, length nq, within the position limits.
    dt : float
        Control period, s.

    Raises
    ------
    InvalidRobotInputError
        ``q0`` not nq finite numbers, or ``dt`` not a finite number > 0.
    JointLimitError
        ``q0`` outside the position limits.
    """

    def __init__(self, robot: Robot, q0: np.ndarray, dt: float) -> None:
        q0 = check_start(robot, q0)
        self.robot = robot
        self.dt = check_dt(dt)
        self.q = np.array(q0, dtype=float)
        self.qd = np.zeros(robot.nv)
        self._n = 0  # commands so far: t = n dt exactly

    @property
    def t(self) -> float:
        """Robot time, s."""
        return self._n * self.dt

    def read_state(self) -> tuple[float, np.ndarray, np.ndarray]:
        """Robot time, q and qd (the last command; copies)."""
        return self.t, self.q.copy(), self.qd.copy()

    def command(self, qd: np.ndarray) -> None:
        """Integrate ``qd`` over one period (limit-clamped).

        Raises
        ------
        InvalidRobotInputError
            ``qd`` not nv finite numbers (or a step that overflows); nothing changed.
        """
        qd = check_vector(qd, self.robot.nv, "qd")
        integrate(self.robot, self.q, qd, self.dt, out=self.q)
        self.qd[:] = qd
        self._n += 1

    def stop(self) -> None:
        """Zero the velocity: the arm stands still at once (no time passes)."""
        self.qd[:] = 0.0
