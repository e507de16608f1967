"""Joint-space integration that keeps positions within their limits."""

from __future__ import annotations

import numpy as np
import pinocchio

from armservo.robot.limits import clamp
from armservo.robot.model import Robot

__all__ = ["integrate"]


def integrate(
    robot: Robot,
    q: np.ndarray,
    qd: np.ndarray,
    dt: float,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Integrate a joint velocity over one step and clamp to the position limits.

    Computes ``pinocchio.integrate(model, q, qd * dt)`` (exact on the configuration
    manifold, so continuous joints stay normalized), then clamps every joint with
    position limits (``robot.bounded_q_idx``) into ``[q_min, q_max]``. The result is
    therefore exactly within the limits, whatever rounding or the QP solver's tolerance
    did to ``qd``; joints without position limits are left as integrated.

    Parameters
    ----------
    robot : Robot
        The robot (its model and limits).
    q : numpy.ndarray
        Configuration, length nq.
    qd : numpy.ndarray
        Joint velocity, length nv.
    dt : float
        Time step, s.
    out : numpy.ndarray, optional
        Array of length nq to write the result into (may be ``q`` itself).

    Returns
    -------
    numpy.ndarray
        The new configuration (``out`` if given).
    """
    q_next = pinocchio.integrate(robot.model, q, np.asarray(qd, dtype=float) * dt)
    out = q_next if out is None else out
    clamp(q_next, out, robot.q_lim)
    return out
