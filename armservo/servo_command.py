"""What a :class:`~armservo.servo.Servo` returns each tick: the joint velocity command,
its status, and the law's twist and errors."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Command"]


@dataclass(frozen=True)
class Command:
    """One tick's command.

    Attributes
    ----------
    qd : numpy.ndarray
        Joint velocity to send, length nv (finite; within every limit).
    status : str
        ``"servoing"``, ``"stopping: <reason>"`` (a controlled stop under way) or
        ``"stopped: <reason>"`` (at rest: ``qd`` is zero).
    twist : numpy.ndarray
        The law's body twist of the camera frame ``(v, w)`` (zeros while stopping).
    e : numpy.ndarray
        The law's translation error (3).
    q_tilde : numpy.ndarray
        The law's rotation error quaternion ``(q0, qv)`` (4).
    pixel_error_px : float
        Largest distance of a measured feature to its desired pixel (NaN unknown).
    t : float
        The robot time of the tick, s.
    p_d : numpy.ndarray or None
        The desired pixels of the tick ``(N, 2)``, the pinhole's (None while stopping).
    """

    qd: np.ndarray
    status: str
    twist: np.ndarray = field(default_factory=lambda: np.zeros(6))
    e: np.ndarray = field(default_factory=lambda: np.zeros(3))
    q_tilde: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    pixel_error_px: float = math.nan
    t: float = math.nan
    p_d: np.ndarray | None = None

    @property
    def stopped(self) -> bool:
        """The arm is commanded at rest after a stop."""
        return self.status.startswith("stopped")
