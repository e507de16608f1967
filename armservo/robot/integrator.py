"""Joint-space integration that keeps positions within their limits."""

from __future__ import annotations

import numpy as np
import pinocchio

from armservo.errors import InvalidRobotInputError
from armservo.robot.inputs import bounded, check_dt, check_vector, describe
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
    manifold, so continuous joints stay normalized; ``q + qd dt`` when every joint is
    Euclidean, ``robot.euclidean``), then clamps every joint with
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

    Raises
    ------
    InvalidRobotInputError
        If ``q`` (nq) or ``qd`` (nv) is not an array of finite numbers of the right
        shape, ``dt`` is not a finite number > 0, ``out`` is not a writeable float64
        array of shape (nq,), or the step overflows (a non-finite result). Checked before
        anything is written: ``out`` (and ``q``) stay as they were.
    """
    q = check_vector(q, robot.nq, "q")
    qd = check_vector(qd, robot.nv, "qd")
    dt = check_dt(dt)
    if out is not None and not (type(out) is np.ndarray and out.dtype == np.float64
                                and out.shape == (robot.nq,) and out.flags.writeable):
        raise InvalidRobotInputError(
            f"out must be a writeable float64 array of shape ({robot.nq},), got {describe(out)}")
    # q + v dt where every joint is Euclidean (what pinocchio.integrate computes there)
    q_next = q + qd * dt if robot.euclidean else pinocchio.integrate(robot.model, q, qd * dt)
    if not bounded(q_next):  # overflow of qd dt
        raise InvalidRobotInputError(
            f"the step qd dt does not give a finite configuration (max |qd| dt ="
            f" {float(np.max(np.abs(qd))) * dt:.3g}); q was left as it was")
    out = q_next if out is None else out
    clamp(q_next, out, robot.q_lim)
    return out
