"""Secondary objectives in the null space of the twist task (arms with more than 6 joints).

The objective is a reference joint velocity ``qd_ref(q)``; the backends realize the part of
it that does not change the achieved twist:

- ``posture``: towards home, ``qd_ref = k (q_home - q)`` (``pinocchio.difference``);
- ``margin``: towards the middle of each limited joint's range, hardest on the joints
  nearest a limit, ``qd_ref_i = k w_i (q_mid,i - q_i)`` with
  ``w_i = min((r_i / m_i)^2, 100)``, ``r_i`` the half range and ``m_i`` the joint's
  margin (a 1-D null space then moves mostly for the joint of the smallest margin);
- ``none``: nothing (the resolver's 1e-9 damping picks the minimum-norm ``qd``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from armservo.errors import ConfigError
from armservo.robot.model import Robot
from armservo.robot.specs import SECONDARY_OBJECTIVES

__all__ = ["SECONDARY_KINDS", "TASK_RANK", "SecondaryObjective", "joint_limit_margin"]

SECONDARY_KINDS = SECONDARY_OBJECTIVES  # "posture", "margin", "none"
TASK_RANK = 6  # the twist's rank: a secondary objective needs more joints than this


@dataclass(frozen=True)
class SecondaryObjective:
    """A null-space objective.

    Attributes
    ----------
    kind : str
        One of :data:`SECONDARY_KINDS`.
    gain : float
        ``k`` > 0, 1/s.
    """

    kind: str = "posture"
    gain: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in SECONDARY_KINDS:
            raise ConfigError(f"unknown secondary objective {self.kind!r}; expected one of "
                              f"{list(SECONDARY_KINDS)}")
        if not (math.isfinite(self.gain) and self.gain > 0):
            raise ConfigError(f"secondary objective gain must be > 0, got {self.gain!r}")

    @property
    def active(self) -> bool:
        """Whether there is an objective (``kind != "none"``)."""
        return self.kind != "none"

    def target(self, robot: Robot) -> np.ndarray:
        """The configuration the objective pulls towards (length nq): home, or the
        middle of the range of every limited joint (home elsewhere)."""
        if self.kind == "margin":
            q = robot.q_home.copy()
            b = robot.bounded_q_idx
            q[b] = 0.5 * (robot.q_min[b] + robot.q_max[b])
            return q
        return robot.q_home.copy()

    def reference(self, robot: Robot, q: np.ndarray, q_target: np.ndarray | None = None
                  ) -> np.ndarray:
        """``qd_ref = k (q_target (-) q)``, length nv (zeros for ``none``).

        Parameters
        ----------
        robot : Robot
        q : numpy.ndarray
            Configuration, length nq.
        q_target : numpy.ndarray, optional
            :meth:`target` precomputed.
        """
        if not self.active:
            return np.zeros(robot.nv)
        qt = self.target(robot) if q_target is None else q_target
        ref = self.gain * pin.difference(robot.model, q, qt)
        if self.kind == "margin":
            bq, bv = robot.bounded_q_idx, robot.bounded_v_idx
            half = 0.5 * (robot.q_max[bq] - robot.q_min[bq])
            m = np.maximum(half - np.abs(np.asarray(q)[bq] - qt[bq]), 1e-9)
            ref[bv] *= np.minimum((half / m) ** 2, 100.0)
        return ref


def joint_limit_margin(robot: Robot, q: np.ndarray) -> float:
    """The smallest distance of a limited joint to its nearest limit at ``q`` (rad or m;
    inf without limited joints)."""
    b = robot.bounded_q_idx
    if len(b) == 0:
        return math.inf
    qb = np.asarray(q)[b]
    return float(min(np.min(qb - robot.q_min[b]), np.min(robot.q_max[b] - qb)))
