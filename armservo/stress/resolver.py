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

__all__ = ["fuzz_robot_inputs", "resolver_episodes"]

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


# --- fuzzing of the robot layer's public calls ------------------------------------------
_FUZZ_COUNTS = ("cases", "rejected", "untyped_errors", "nan_outputs", "poisoned")


def _mutations(v: np.ndarray, rng: np.random.Generator) -> list:
    """Bad (and a few odd but valid) variants of a valid vector ``v``."""
    n = v.size
    i = int(rng.integers(n))
    nan, inf = v.copy(), v.copy()
    nan[i], inf[i] = np.nan, (np.inf if rng.random() < 0.5 else -np.inf)
    huge = v.copy()
    huge[i] = 10.0 ** rng.uniform(100.5, 308)
    return ["abc", "1, 2, 3", None, {"q": 1}, 0.5, np.array(0.5), v[:-1], np.append(v, 0.0),
            v.reshape(1, -1), np.zeros(0), v + 0j, v > 0, v.astype(str), v.astype(object),
            [v.tolist(), 1.0], nan, inf, huge, v * 1e200, list(v), v.astype(np.float32),
            v * 1e-300, np.round(v).astype(int), v[::-1].copy()[::-1]]


def _dts(rng: np.random.Generator) -> list:
    return ["0.01", None, 0.0, -1e-3, math.nan, math.inf, True, np.array([1e-3]), 1e300,
            1e-3 * (1.0 + rng.random())]


def _snapshot(robot: Robot) -> list[np.ndarray]:
    d = robot.data
    return [np.array(d.J), np.array([M.homogeneous for M in d.oMf])]


def fuzz_robot_inputs(robot_name: str, solver: str, n_cases: int, seed: int = 0,
                      examples: int = 8) -> dict:
    """Call the robot layer's public entry points with bad and odd inputs and count what
    went wrong.

    The entry points: :meth:`VelocityResolver.solve` (q, twist, ``out``),
    :meth:`VelocityResolver.bounds`, :func:`~armservo.robot.integrate` (q, qd, dt,
    ``out``), :meth:`Robot.forward`, :meth:`Robot.limit_violation`,
    :meth:`Robot.joint_angles` and :meth:`Robot.q_from_angles`. Each case replaces one
    argument of a valid call by a mutation (a string, None, a short, long or 2-D array,
    complex, booleans, a ragged list, NaN, inf, a huge value, a list, float32, ints, ...;
    for ``dt`` also 0, negative, a bool, 1e300) and classifies what happens:

    - an exception that is not an :class:`~armservo.errors.ArmservoError`: *untyped*;
    - an accepted call whose result has NaN or inf: a *NaN output*;
    - a rejected call that changed anything (the robot's data, ``out``, ``q``), or after
      which the resolver answers the next valid tick differently from its twin, which
      never saw the bad call (bit-identical outputs required): *poisoned*.

    Parameters
    ----------
    robot_name : str
        A shipped robot.
    solver : str
        The resolver's QP solver (``"daqp"``, ``"osqp"``: its warm start is state).
    n_cases : int
        Number of calls.
    seed : int
        Seed: the same seed gives the same counts.
    examples : int
        How many findings to describe.

    Returns
    -------
    dict
        ``cases``, ``rejected`` (typed errors), ``untyped_errors``, ``nan_outputs``,
        ``poisoned`` and ``examples`` (a list of strings).
    """
    from armservo.errors import ArmservoError as _Typed

    rng = np.random.default_rng(seed)
    robot, twin_robot = load_robot(robot_name), load_robot(robot_name)
    dt0 = 1e-3
    res = VelocityResolver(robot, robot.camera_frame_id, dt0, solver=solver)
    twin = VelocityResolver(twin_robot, twin_robot.camera_frame_id, dt0, solver=solver)
    counts: dict = dict.fromkeys(_FUZZ_COUNTS, 0)
    found: list[str] = []
    lo, hi = robot.q_min.copy(), robot.q_max.copy()
    b = robot.bounded_q_idx
    lo[b], hi[b] = lo[b] + 0.05 * (hi[b] - lo[b]), hi[b] - 0.05 * (hi[b] - lo[b])

    def note(what: str) -> None:
        if len(found) < examples:
            found.append(what)

    def valid_state() -> tuple[np.ndarray, np.ndarray]:
        q = np.clip(robot.q_home + rng.normal(scale=0.2, size=robot.nq), lo, hi)
        if robot.nq != robot.nv:  # keep the unit parts valid
            q = pin.integrate(robot.model, robot.q_home, rng.normal(scale=0.2, size=robot.nv))
            q[b] = np.clip(q[b], lo[b], hi[b])
        tw = rng.normal(size=6) * 10.0 ** rng.uniform(-6, 2)
        return q, tw

    for case in range(int(n_cases)):
        counts["cases"] += 1
        q, tw = valid_state()
        qd = rng.normal(size=robot.nv)
        entry = int(rng.integers(7))
        out_R = ResolverResult.empty(robot.nv)
        out_q = q.copy()
        if entry == 0:  # solve: q, twist or out
            which = int(rng.integers(3))
            args = [q, tw, True, out_R]
            if which < 2:
                muts = _mutations(args[which], rng)
                args[which] = muts[int(rng.integers(len(muts)))]
            else:
                args[3] = [np.zeros(3), "x", ResolverResult.empty(robot.nv + 1)][
                    int(rng.integers(3))]
            call = ("solve", lambda a=args: res.solve(*a), lambda a=args: twin.solve(*a))
        elif entry == 1:
            muts = _mutations(q, rng) + [q + 10.0]  # and far outside the limits
            arg = muts[int(rng.integers(len(muts)))]
            call = ("bounds", lambda a=arg: res.bounds(a), lambda a=arg: twin.bounds(a))
        elif entry == 2:  # integrate: q, qd, dt or out
            which = int(rng.integers(4))
            args = [q, qd, dt0, out_q]
            if which == 0:
                m = _mutations(q, rng)
            elif which == 1:
                m = _mutations(qd, rng) + [qd * 1e99]
            elif which == 2:
                m = _dts(rng)
            else:
                m = [np.zeros(robot.nq, dtype=np.float32), list(q), q[:-1].copy()]
            args[which] = m[int(rng.integers(len(m)))]
            call = ("integrate", lambda a=args: integrate(robot, *a), None)
        else:
            name = ("forward", "limit_violation", "joint_angles", "q_from_angles")[entry - 3]
            v = q if name != "q_from_angles" else np.zeros(len(robot.joint_names))
            muts = _mutations(v, rng)
            arg = muts[int(rng.integers(len(muts)))]
            fn = getattr(robot, name)
            twin_fn = getattr(twin_robot, name)
            call = (name, lambda a=arg, f=fn: f(a), lambda a=arg, f=twin_fn: f(a))
        what, act, act_twin = call
        before = _snapshot(robot)
        q_before, out_before = out_q.copy(), out_R.R.copy()
        try:
            r = act()
        except _Typed:
            counts["rejected"] += 1
            if not all(np.array_equal(x, y, equal_nan=True)
                       for x, y in zip(before, _snapshot(robot), strict=True)) or \
                    not np.array_equal(out_q, q_before) or \
                    not np.array_equal(out_R.R, out_before, equal_nan=True):
                counts["poisoned"] += 1
                note(f"case {case}: {what} rejected but changed the robot's data or out")
        except Exception as exc:  # noqa: BLE001 - counting them is the point
            counts["untyped_errors"] += 1
            note(f"case {case}: {what}: untyped {type(exc).__name__}: {exc}")
            continue
        else:
            # a result's sigma_min is NaN when not computed (documented): not counted
            vals = [r.qd, r.achieved_twist, r.twist_error] if isinstance(r, ResolverResult) \
                else list(r) if isinstance(r, tuple) else [] if r is None else [r]
            try:
                finite = all(np.isfinite(np.asarray(x, dtype=float)).all() for x in vals)
            except (TypeError, ValueError):
                finite = True
            if not finite:
                counts["nan_outputs"] += 1
                note(f"case {case}: {what} returned non-finite values")
            if act_twin is not None:
                try:
                    act_twin()  # the twin sees what was accepted
                except Exception as exc:  # noqa: BLE001
                    counts["poisoned"] += 1
                    note(f"case {case}: the twin rejected an accepted {what}: {exc}")
        # the next valid tick: bit-identical to the twin's
        q1, tw1 = valid_state()
        a, b2 = res.solve(q1, tw1), twin.solve(q1, tw1)
        if not np.array_equal(a.R, b2.R, equal_nan=True):
            counts["poisoned"] += 1
            note(f"case {case}: after {what}, the next tick differs from the twin's")
    counts["examples"] = found
    return counts
