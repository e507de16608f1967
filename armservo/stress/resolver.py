"""Stress episodes of the QP velocity resolver: randomized starts, twists and steps,
integrated with the limit-keeping integrator, and what went wrong counted.

Each episode draws a control period ``dt`` in [1e-4, 1e-2] s, the controlled frame (the
camera's or the end effector's), a start and a twist schedule, then runs ``steps`` ticks
of :meth:`~armservo.robot.VelocityResolver.solve` and
:func:`~armservo.robot.integrate`. Starts: uniform within the limits; with a random
subset of the joints exactly on a position limit; near-singular (the smallest
``sigma_min(J)`` of 32 uniform draws, ~1e-3 on the UR5 and the Panda); ``q = 0`` clipped
into the limits (exactly singular on the UR5). Twists: ``|twist| = 10^u v_bar`` with
``u`` uniform in [-10, 8] (``v_bar`` the smallest joint speed limit: from far below what
the joints can do to 1e8 times beyond), held constant, redrawn each tick, or along the
start's singular direction ``u_min`` (the hardest case for the damping). Everything is
deterministic per seed.

Counted (per tick unless said): ``position_violations`` (q outside ``[q_min, q_max]`` by
more than 0 after the integrator's clamp: it guarantees 0), ``velocity_violations``
(``|qd| > v_max`` for some joint, exactly), ``untyped_errors`` (an exception that is not an
:class:`~armservo.errors.ArmservoError`; it ends the episode), ``typed_errors`` (an
``ArmservoError``; it ends the episode), ``nan_outputs`` (a non-finite ``qd`` or achieved
twist), ``fallback_ticks`` (daqp solved a tick the chosen solver failed,
``VelocityResolver.fallback_ticks``), ``singular_ticks`` (below the singularity
threshold).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from armservo.errors import ArmservoError
from armservo.robot import ResolverResult, Robot, VelocityResolver, integrate, load_robot

__all__ = ["resolver_episodes"]

_COUNTS = ("episodes", "steps", "position_violations", "velocity_violations",
           "untyped_errors", "typed_errors", "nan_outputs", "fallback_ticks",
           "singular_ticks")


def _jacobian(robot: Robot, q: np.ndarray, frame_id: int) -> np.ndarray:
    data = robot.model.createData()
    return pin.computeFrameJacobian(robot.model, data, q, frame_id, pin.LOCAL)


def _start(robot: Robot, frame_id: int, rng: np.random.Generator) -> np.ndarray:
    """A start configuration within the limits (see the module docstring)."""
    lo, hi = robot.q_min, robot.q_max
    kind = rng.integers(4)
    q = rng.uniform(lo, hi)
    if kind == 1:  # some joints exactly on a position limit
        on = rng.random(robot.nq) < 0.4
        q[on] = np.where(rng.random(int(on.sum())) < 0.5, lo[on], hi[on])
    elif kind == 2:  # near-singular: the smallest sigma_min(J) of 32 draws
        best = math.inf
        for _ in range(32):
            x = rng.uniform(lo, hi)
            s = np.linalg.svd(_jacobian(robot, x, frame_id), compute_uv=False)
            if s[min(6, robot.nv) - 1] < best:
                best, q = s[min(6, robot.nv) - 1], x
    elif kind == 3:  # q = 0 into the limits (the UR5's stretched arm)
        q = np.clip(np.zeros(robot.nq), lo, hi)
    b = robot.bounded_q_idx
    q[b] = np.clip(q[b], lo[b], hi[b])
    return q


def _twists(robot: Robot, frame_id: int, q0: np.ndarray, steps: int,
            rng: np.random.Generator) -> np.ndarray:
    """The episode's twists, ``(steps, 6)``."""
    v_bar = float(np.min(robot.v_max))
    scale = 10.0 ** rng.uniform(-10, 8) * v_bar
    kind = rng.integers(3)
    if kind == 2:  # along the start's singular direction, held
        U = np.linalg.svd(_jacobian(robot, q0, frame_id))[0]
        return np.tile(scale * U[:, min(6, robot.nv) - 1], (steps, 1))
    unit = rng.normal(size=(steps if kind == 1 else 1, 6))
    unit /= np.linalg.norm(unit, axis=1, keepdims=True)
    return np.broadcast_to(scale * unit, (steps, 6)).copy()


def resolver_episodes(robot_name: str, solver: str, n_episodes: int, seed: int = 0,
                      steps: int = 100) -> dict[str, int]:
    """Run randomized resolver episodes and count what went wrong.

    Parameters
    ----------
    robot_name : str
        A shipped robot (``armservo.robot.load_robot``).
    solver : str
        The resolver's QP solver (``"daqp"``, ``"osqp"``, ...).
    n_episodes : int
        Number of episodes.
    seed : int
        Seed of everything random: the same seed gives the same counts.
    steps : int
        Ticks per episode.

    Returns
    -------
    dict
        ``episodes``, ``steps`` (ticks run) and the counts of the module docstring.
    """
    robot = load_robot(robot_name)
    rng = np.random.default_rng(seed)
    counts = dict.fromkeys(_COUNTS, 0)
    out = ResolverResult.empty(robot.nv)
    frames = (robot.camera_frame_id, robot.ee_frame_id)
    for _ in range(int(n_episodes)):
        dt = float(rng.uniform(1e-4, 1e-2))
        frame_id = frames[int(rng.integers(2))]
        q = _start(robot, frame_id, rng)
        twists = _twists(robot, frame_id, q, steps, rng)
        res = VelocityResolver(robot, frame_id, dt, solver=solver)
        counts["episodes"] += 1
        for k in range(steps):
            try:
                res.solve(q, twists[k], True, out)
            except ArmservoError:
                counts["typed_errors"] += 1
                break
            except Exception:  # anything else: counting them is the point
                counts["untyped_errors"] += 1
                break
            counts["steps"] += 1
            counts["singular_ticks"] += out.below_threshold
            if not (np.isfinite(out.qd).all() and np.isfinite(out.achieved_twist).all()):
                counts["nan_outputs"] += 1
                break
            counts["velocity_violations"] += bool(np.any(np.abs(out.qd) > robot.v_max))
            q = integrate(robot, q, out.qd, dt)
            counts["position_violations"] += robot.limit_violation(q) > 0.0
        counts["fallback_ticks"] += res.fallback_ticks
    return counts
