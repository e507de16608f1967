"""The servo's tick: the law on the measured pixels, the resolver at the measured ``q``,
the command committed (the acceleration and jerk limits count from it).

One source for :meth:`armservo.Servo.step` on a robot and for ``armservo run``'s loop
on a plant (:func:`armservo.sim.loop.run_closed_loop`); the run's compiled tick
(:mod:`armservo.sim.tick`) is the same calls in one kernel, tested equal.
"""

from __future__ import annotations

import numpy as np

__all__ = ["servo_tick"]


def servo_tick(law, resolver, q: np.ndarray, p: np.ndarray, t: float, dt: float,
               forward: bool = True):
    """One tick of the servo.

    Parameters
    ----------
    law : Controller
        ``update(p, t, dt)``: pixels to a body twist of the controlled frame.
    resolver : VelocityResolver
        The twist to joint velocities within the limits.
    q : numpy.ndarray
        Measured configuration, length nq.
    p : numpy.ndarray
        Measured pixels, ``(N + M, 2)``.
    t, dt : float
        Robot time and the step since the last tick, s. The law's estimates advance by
        the ramp-in's share of ``dt``, as its twist does.
    forward : bool
        Compute the kinematics at ``q`` first (False: already done at ``q`` this tick).

    Returns
    -------
    out : ControllerOutput
        The law's output (the twist, the errors, the estimates).
    res : ResolverResult
        The resolved command, committed.

    Raises
    ------
    ArmservoError
        The law rejects the sample (its state unchanged) or the resolver fails (nothing
        committed).
    """
    out = law.update(p, t, dt * resolver.ramp_scale())
    res = resolver.solve(q, out.twist, forward=forward)
    resolver.commit(res.qd)  # sent: the limits count from it
    return out, res
