"""Joint-space integration that keeps positions within their limits."""

from __future__ import annotations

import numpy as np
import pinocchio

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
    q_next = pinocchio.integrate(robot.model, q, qd * dt)
    idx = robot.bounded_q_idx
    if idx.size == robot.nq:  # every joint bounded: one clamp, no fancy indexing
        np.clip(q_next, robot.q_min, robot.q_max, out=q_next)
    elif idx.size:
        q_next[idx] = np.clip(q_next[idx], robot.q_min[idx], robot.q_max[idx])
    if out is None:
        return q_next
    np.copyto(out, q_next)
    return out
