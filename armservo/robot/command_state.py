"""The dynamics limits' command state of the velocity resolver: the previous command
the acceleration and jerk limits count from, the ramp-in after a (re)start and the
controlled stop.

:class:`CommandState` is a part of :class:`~armservo.robot.resolver.VelocityResolver`: it
keeps its state in the last ``DYN_ROWS`` rows of the resolver's packed workspace ``P``
(the kernels of :mod:`armservo.robot.command_limits`).
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from armservo.errors import InvalidResolverInputError
from armservo.robot.command_limits import commit_command, ramp_in
from armservo.robot.inputs import check_vector
from armservo.robot.model import Robot
from armservo.robot.qp_kernels import stop_command

__all__ = ["DYN_MARGIN", "RAMP_IN_S", "CommandState"]

# the limits the bounds use are this much inside the stated ones (rounding never
# reads as a limit exceeded)
DYN_MARGIN = 1e-6
# the ramp-in of the desired twist after a start (with the dynamics limits), s
RAMP_IN_S = 1.0


class CommandState:
    """The previous command of the dynamics limits, in the resolver's ``P`` (``_dyn``, its
    last ``DYN_ROWS`` rows)."""

    def _setup_dynamics(self, robot: Robot, dynamics_limits: bool, ramp_in: float) -> None:
        """The dynamics limits' rows of ``_dyn``: ``a_max``, ``j_max`` (inf: off) and the
        ramp-in's ticks."""
        nv = self.nv
        self.dynamics_limits = bool(dynamics_limits)
        self._dyn[0] = robot.a_max * (1.0 - DYN_MARGIN) if dynamics_limits else np.inf
        self._dyn[1] = robot.j_max * (1.0 - DYN_MARGIN) if dynamics_limits else np.inf
        self.ramp_in = float(ramp_in) if dynamics_limits else 0.0
        self.ramp_ticks = round(self.ramp_in / self.dt) if nv >= 2 else 0
        if nv >= 2:  # the ramp-in's ticks (ramp_in, the kernel)
            self._dyn[4, 1] = self.ramp_ticks

    @property
    def previous_command(self) -> np.ndarray:
        """The last committed joint velocity (:meth:`commit`), length nv (a copy)."""
        return self._dyn[2].copy()

    @property
    def previous_acceleration(self) -> np.ndarray:
        """The acceleration of the last committed command, ``(qd - qd_prev) / dt``."""
        return self._dyn[3].copy()

    def commit(self, qd: np.ndarray) -> None:
        """``qd`` was sent: the next tick's acceleration and jerk are counted from it.

        :meth:`solve` does not commit (a solve is a question, a command is sent): the
        caller commits what it applied. Without ``dynamics_limits`` it is only recorded.

        Raises
        ------
        InvalidResolverInputError
            ``qd`` not nv finite numbers (nothing changes).
        """
        qd = check_vector(qd, self.nv, "qd", InvalidResolverInputError)
        commit_command(self.P, np.ascontiguousarray(qd, dtype=float), self.hold)

    @property
    def hold(self) -> float:
        """The robot time the next command is held for, s: the acceleration and jerk
        limits count over it (the bounds of :meth:`solve` and :meth:`stop_step`, the
        acceleration :meth:`commit` records). ``dt`` unless a loop on a robot's clock sets
        the time since its previous command (a late tick: the robot held that one
        longer)."""
        return float(self.wd[8])

    @hold.setter
    def hold(self, h: float) -> None:
        if isinstance(h, bool) or not (isinstance(h, numbers.Real) and math.isfinite(h)
                                       and h > 0.0):
            raise InvalidResolverInputError(f"hold must be a time > 0 s, got {h!r}")
        self.wd[8] = float(h)

    def ramp_scale(self) -> float:
        """The share of the desired twist the next :meth:`solve` realizes: the ramp-in's
        smoothstep after a (re)start (:func:`~armservo.robot.command_limits.ramp_in`), 1 after
        it and without ``dynamics_limits``. A law's estimates advance by the same share of
        ``dt`` (the loop passes ``dt * ramp_scale()``)."""
        return float(ramp_in(self.P))

    def reset_motion(self, qd: np.ndarray | None = None) -> None:
        """The arm is at ``qd`` (default at rest) with no acceleration: a new start."""
        v = np.zeros(self.nv) if qd is None else check_vector(
            qd, self.nv, "qd", InvalidResolverInputError)
        self._dyn[2], self._dyn[3] = v, 0.0
        if self.nv >= 2:
            self._dyn[4, 0] = 0.0  # the ramp-in starts again

    def stop_step(self, q: np.ndarray) -> np.ndarray:
        """One tick of a controlled stop at ``q``: every joint decelerates toward zero
        speed as fast as its acceleration and jerk limits allow (at once without
        ``dynamics_limits``), within the position bounds; committed. Call it every tick
        until it returns zeros.

        Returns
        -------
        numpy.ndarray
            The tick's joint velocity command, length nv.

        Raises
        ------
        InvalidResolverInputError
            ``q`` not nq finite numbers (nothing changes).
        """
        q = self._as_q(q)
        qd = np.zeros(self.nv)
        stop_command(np.ascontiguousarray(q, dtype=float), self.wd, self.P, qd)
        return qd
