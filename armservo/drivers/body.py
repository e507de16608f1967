"""A driver as the controlled body of a servo plant: :class:`~armservo.sim.plants.ArmBody`
whose resolved joint velocity is commanded to a driver, whose measured state is the arm's.
"""

from __future__ import annotations

import math

import numpy as np

from armservo.drivers.base import Driver
from armservo.errors import ArmservoError, ConfigError
from armservo.robot import VelocityResolver
from armservo.sim.plants import STOP_LIMIT_S, ArmBody, command_signals, stop_ratios

__all__ = ["DriverBody"]


class DriverBody(ArmBody):
    """A frame of a robot arm moved through a driver.

    Parameters
    ----------
    driver : Driver
    frame_id : int
        The controlled frame (the camera frame, or a patch frame).
    resolver : VelocityResolver
        Built for ``frame_id`` and the driver's robot.

    Attributes
    ----------
    q, qd : numpy.ndarray
        The configuration measured at the last :meth:`forward` and the last command.
    qd_measured : numpy.ndarray
        The joint velocity measured at the last :meth:`forward`.
    """

    def __init__(self, driver: Driver, frame_id: int, resolver: VelocityResolver):
        _, q, qd = driver.read_state()
        super().__init__(driver.robot, frame_id, q, resolver)
        self.driver = driver
        self.qd_measured = np.array(qd, dtype=float)

    def forward(self) -> None:
        """Read the driver's state; forward kinematics and Jacobians at its ``q``."""
        _, q, qd = self.driver.read_state()
        self.q[:], self.qd_measured[:] = q, qd
        self.robot.forward(self.q)

    def state(self) -> dict[str, np.ndarray | float]:
        """The measured configuration, its limit violation and the measured velocity."""
        return {**super().state(), "qd_measured": self.qd_measured.copy()}

    def apply(self, twist: np.ndarray, dt: float) -> dict[str, np.ndarray | float]:
        """Resolve ``twist`` on the kinematics of the last :meth:`forward` and command the
        joint velocity for one control period; return the command of the step.

        Raises
        ------
        ConfigError
            ``dt`` is not the driver's control period (nothing changes).
        """
        self._check_period(dt)
        return super().apply(twist, dt)

    def realise(self, res, dt: float) -> dict[str, np.ndarray | float]:
        """Command the resolved joint velocity ``res.qd`` to the driver for one control
        period; return the command signals of the step.

        Raises
        ------
        ConfigError
            ``dt`` is not the driver's control period.
        """
        self._check_period(dt)
        self.driver.command(res.qd)
        self.qd[:] = res.qd
        return command_signals(res)

    def _check_period(self, dt: float) -> None:
        if not math.isclose(dt, self.driver.dt, rel_tol=1e-9, abs_tol=0.0):
            raise ConfigError(f"the step dt = {dt!r} s is not the driver's control period "
                              f"{self.driver.dt!r} s")

    def stop(self) -> dict:
        """A controlled stop commanded to the driver (the resolver's
        :meth:`~armservo.robot.VelocityResolver.stop_step`, at most ``STOP_LIMIT_S`` of
        robot time), then the driver's own stop. Returns the stop's record (as
        :meth:`ArmBody.stop`, with ``measured_speed`` at the end). A driver that fails
        on the way (a lost connection, a dead simulator) ends it: the record says so in
        ``error``, with ``at_rest`` False."""
        res, dt = self.resolver, self.driver.dt
        q0, ticks, out = self.q.copy(), 0, {}
        try:
            t0 = self.driver.read_state()[0]
            if getattr(res, "dynamics_limits", False):
                cmds = [res.previous_command - res.previous_acceleration * dt,
                        res.previous_command]
                for _ in range(int(STOP_LIMIT_S / dt)):
                    qd = res.stop_step(self.driver.read_state()[1])
                    self.driver.command(qd)
                    cmds.append(qd)
                    if not qd.any():
                        break
                ticks = len(cmds) - 2
                out = stop_ratios(cmds, dt, self.robot)
            self.driver.stop()
            t1, q, qd = self.driver.read_state()
        except ArmservoError as err:  # nothing more can be commanded
            res.reset_motion()
            self.qd[:] = 0.0
            return {"ticks": ticks, "time_s": None, "distance_rad": None, "at_rest": False,
                    "error": f"{type(err).__name__}: {err}", **out}
        res.reset_motion()
        self.q[:], self.qd_measured[:] = q, qd
        self.qd[:] = 0.0
        return {"ticks": ticks, "time_s": float(t1 - t0),
                "distance_rad": float(np.max(np.abs(q - q0))) if q.size else 0.0,
                "at_rest": bool(np.max(np.abs(qd), initial=0.0) < 1e-2),
                "measured_speed": float(np.max(np.abs(qd), initial=0.0)), **out}

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """Joint signals logged every tick, with the measured velocity."""
        return {**super().log_shapes(), "qd_measured": (self.robot.nv,)}
