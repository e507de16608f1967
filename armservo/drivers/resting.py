"""The dry run's driver: an arm that stays where it is and keeps what it was sent.

``armservo servo --driver none`` runs the servo on a camera with no arm: the law and the
resolver see the arm at rest at ``q``, every command is recorded (:attr:`commands`) and
none moves anything. The clock advances ``dt`` per command; with ``realtime`` it also
waits for the wall clock (a live camera's frames arrive on it).
"""

from __future__ import annotations

import time

import numpy as np

from armservo.robot import Robot
from armservo.robot.inputs import check_dt, check_start, check_vector

__all__ = ["RestingDriver"]


class RestingDriver:
    """A plant that never moves: ``read_state`` gives ``q`` and zero velocity.

    Parameters
    ----------
    robot : Robot
    q : numpy.ndarray
        The configuration, length nq, within the position limits.
    dt : float
        Control period, s.
    realtime : bool
        Pace each command to the wall clock (for a live camera).

    Raises
    ------
    InvalidRobotInputError
        ``q`` not nq finite numbers, or ``dt`` not a finite number > 0.
    JointLimitError
        ``q`` outside the position limits.
    """

    def __init__(self, robot: Robot, q: np.ndarray, dt: float, realtime: bool = False):
        q = check_start(robot, q, "q")
        self.robot, self.dt, self.realtime = robot, check_dt(dt), bool(realtime)
        self.q = np.array(q, dtype=float)
        self.commands: list[np.ndarray] = []
        self._n = 0
        self._wall0: float | None = None

    @property
    def t(self) -> float:
        """Robot time, s."""
        return self._n * self.dt

    def read_state(self) -> tuple[float, np.ndarray, np.ndarray]:
        """Robot time, q (unchanged) and zero velocity."""
        return self.t, self.q.copy(), np.zeros(self.robot.nv)

    def command(self, qd: np.ndarray) -> None:
        """Record ``qd`` (it moves nothing) and advance the clock by ``dt``.

        Raises
        ------
        InvalidRobotInputError
            ``qd`` not nv finite numbers; nothing recorded.
        """
        qd = check_vector(qd, self.robot.nv, "qd")
        self.commands.append(qd.copy())
        self._n += 1
        if self.realtime:
            now = time.monotonic()
            if self._wall0 is None:
                self._wall0 = now - self.dt
            wait = self._wall0 + self._n * self.dt - now
            if wait > 0:
                time.sleep(wait)

    def stop(self) -> None:
        """Nothing moves: nothing to stop."""
