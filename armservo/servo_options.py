"""The :class:`~armservo.servo.Servo`'s scalar inputs, checked: when it is made, the
control period, the camera's frame period, the watchdog and the plane normal ``n*``; at
each step, the robot time."""

from __future__ import annotations

import math
import numbers

import numpy as np

from armservo.errors import ConfigError, InvalidRobotInputError

__all__ = ["check_timing", "robot_time", "unit_normal"]


def check_timing(dt, frame_period, watchdog_periods) -> tuple[float, float, int]:
    """``dt`` in (0, 0.1] s, ``frame_period`` > 0 s (None: ``dt``), ``watchdog_periods``
    an integer >= 1.

    Raises
    ------
    ConfigError
        Any of them otherwise.
    """
    if isinstance(dt, bool) or not (isinstance(dt, numbers.Real) and math.isfinite(dt)
                                    and 0 < dt <= 0.1):
        raise ConfigError(f"dt must be in (0, 0.1] s, got {dt!r}")
    fp = dt if frame_period is None else frame_period
    if isinstance(fp, bool) or not (isinstance(fp, numbers.Real) and math.isfinite(fp)
                                    and fp > 0):
        raise ConfigError(f"frame_period must be a number > 0 s, got {frame_period!r}")
    if isinstance(watchdog_periods, bool) or not isinstance(watchdog_periods, int) \
            or watchdog_periods < 1:
        raise ConfigError(f"watchdog_periods must be an integer >= 1, got "
                          f"{watchdog_periods!r}")
    return float(dt), float(fp), watchdog_periods


def unit_normal(normal) -> np.ndarray:
    """The plane normal ``n*`` as a unit vector.

    Raises
    ------
    ConfigError
        Not 3 finite numbers, or all 0.
    """
    n = np.array(normal, dtype=float).reshape(-1)
    if n.shape != (3,) or not np.isfinite(n).all() or not np.linalg.norm(n) > 0:
        raise ConfigError(f"normal must be 3 finite numbers, not all 0, got {normal!r}")
    return n / np.linalg.norm(n)


def robot_time(t, t_prev: float | None) -> float:
    """``t`` as a robot time: finite, never before ``t_prev`` (the last step's).

    Raises
    ------
    InvalidRobotInputError
        Not a finite number, or going back.
    """
    if isinstance(t, bool) or not isinstance(t, numbers.Real) or not math.isfinite(t):
        raise InvalidRobotInputError(f"t must be a finite robot time, s, got {t!r}")
    t = float(t)
    if t_prev is not None and t < t_prev:
        raise InvalidRobotInputError(f"t went back: {t} s after {t_prev} s")
    return t
