"""The compiled kernels of one resolver tick: the checks, the QP's set-up and the step
after the solver (see :mod:`armservo.robot.resolver` for the QP).

The resolver's packed workspace ``P`` (nv + 13 + m, nv), m = min(nv, 6): rows
``0 .. nv-1`` hold H, then f, lb, ub, then the limits k q_min, k q_max and v_max, the q
index of each velocity's joint when it has position limits (else -1), then the tick's
J (6 rows), then m rows of scratch for the singularity test (m x m used).

``wd`` (``WD_SIZE`` = 22): the weights W (6), damping, k = gain / dt, dt, the active
tolerance, then the tick's desired twist (6) [10:16]; the singularity damping's
parameters eps^2 [16], lambda_max^2 [17], 1 / (4 v_bar^2) [18] (0: no speed term); what
it did this tick: the damping added lambda^2 [19], 1 if sigma_min < eps [20], sigma_min
[21] (NaN when not computed).

The closed form (:func:`qp_unconstrained`) works in its own scratch ``C``
(:func:`unconstrained_scratch`): the factor in ``C[:m, :m]``, the minimizer in ``C[m]``
and the right-hand side in ``C[m + 1]``.

A result buffer ``R`` (3 nv + ``R_EXTRA``): qd, lb, ub, the achieved twist (6), the twist
error, the number of active bounds [3 nv + 7], then wd[19:22]: the singularity damping
added, the below-threshold flag and sigma_min [3 nv + 8 : 3 nv + 11].
"""

from __future__ import annotations

import math

import numpy as np

from armservo._jit import kernel
from armservo.geometry.linalg3 import matvec
from armservo.robot.command_limits import (
    ACTIVE_TOLERANCE,
    DYN_ROWS,
    commit_command,
    dynamics_bounds,
    ramp_in,
    rate_limited,
    stopping_speed,
    viable_acceleration,
)
from armservo.robot.inputs import MAX_MAGNITUDE
from armservo.robot.singularity import (
    WD_OUT,
    above_threshold,
    cholesky_pd,
    llt_solve,
    singularity_damping,
)

__all__ = ["ACTIVE_TOLERANCE", "DYN_ROWS", "LEAN_INFEASIBLE", "LEAN_REJECTED", "LEAN_SET_UP",
           "LEAN_SOLVED", "R_EXTRA",
           "check_tick", "cholesky_solve", "commit_command", "dynamics_bounds",
           "normal_equations", "qp_bounds", "qp_lean", "ramp_in", "rate_limited",
           "qp_post", "qp_setup", "qp_unconstrained", "stop_command", "stopping_speed",
           "unconstrained_scratch", "viable_acceleration"]

R_EXTRA = 11  # R has 3 nv + R_EXTRA slots

# check_tick's codes
OK, BAD_Q, BAD_TWIST, INFEASIBLE = 0, 1, 2, 3


@kernel
def check_inputs(q: np.ndarray, twist: np.ndarray) -> int:
    """The first two checks of :func:`check_tick`: 1 if ``q`` is not finite (or beyond
    ``MAX_MAGNITUDE``), 2 the same for ``twist``, else 0."""
    for i in range(q.shape[0]):
        if not -MAX_MAGNITUDE <= q[i] <= MAX_MAGNITUDE:  # NaN too
            return BAD_Q
    for r in range(6):
        if not -MAX_MAGNITUDE <= twist[r] <= MAX_MAGNITUDE:
            return BAD_TWIST
    return OK


@kernel
def check_tick(q: np.ndarray, twist: np.ndarray, wd: np.ndarray, P: np.ndarray) -> int:
    """Whether a tick can be set up, writing nothing: 1 if ``q`` is not finite (or
    beyond ``MAX_MAGNITUDE``), 2 the same for ``twist``, 3 if the bounds of
    :func:`qp_bounds` would be infeasible (``lb > ub``), else 0."""
    status = check_inputs(q, twist)
    if status != OK:
        return status
    nv = P.shape[1]
    if not bounds_into(q, wd, P, np.empty(nv), np.empty(nv)):  # scratch: writes nothing
        return INFEASIBLE
    return OK


@kernel
def normal_equations(J: np.ndarray, w: np.ndarray, twist: np.ndarray, damping: float,
                     H: np.ndarray, f: np.ndarray) -> None:
    """The cost ``|W (J qd - twist)|^2 + damping |qd|^2`` as ``qd^T H qd / 2 + f^T qd``
    (halved): ``H = J^T W^2 J + damping I`` and ``f = -J^T W^2 twist``, in place."""
    nv = J.shape[1]
    # W^2 as scalars, not a new array: no allocation, the same products as w * w
    w2 = (w[0] * w[0], w[1] * w[1], w[2] * w[2], w[3] * w[3], w[4] * w[4], w[5] * w[5])
    for a in range(nv):
        for b in range(a, nv):
            s = 0.0
            for r in range(6):
                s += J[r, a] * w2[r] * J[r, b]
            H[a, b] = H[b, a] = s
        H[a, a] += damping
        s = 0.0
        for r in range(6):
            s += J[r, a] * w2[r] * twist[r]
        f[a] = -s


@kernel
def qp_bounds(q: np.ndarray, wd: np.ndarray, P: np.ndarray) -> bool:
    """The velocity bounds at ``q`` into ``P``'s lb and ub rows. Returns whether they are
    feasible (``lb <= ub``; False for NaN as well)."""
    nv = P.shape[1]
    ok = bounds_into(q, wd, P, P[nv + 1], P[nv + 2])
    static_bounds_into(q, wd, P)
    return ok


@kernel
def static_bounds(q: np.ndarray, wd: np.ndarray, P: np.ndarray, a: int
                  ) -> tuple[float, float]:
    """Joint ``a``'s velocity bounds from its speed and position limits alone:
    ``max(-v_max, k q_min - k q)``, ``min(v_max, k q_max - k q)``."""
    nv = P.shape[1]
    k = wd[7]
    lo, hi = -P[nv + 5, a], P[nv + 5, a]  # -v_max, v_max
    i = int(P[nv + 6, a])  # q index, -1 without position limits
    if i >= 0:
        lo = max(lo, P[nv + 3, a] - k * q[i])
        hi = min(hi, P[nv + 4, a] - k * q[i])
    return lo, hi


@kernel
def static_bounds_into(q: np.ndarray, wd: np.ndarray, P: np.ndarray) -> None:
    """:func:`static_bounds` of every joint into ``P``'s rows of them (what
    :func:`rate_limited` reads)."""
    D = P.shape[0] - DYN_ROWS
    for a in range(P.shape[1]):
        P[D + 5, a], P[D + 6, a] = static_bounds(q, wd, P, a)


@kernel
def bounds_into(q: np.ndarray, wd: np.ndarray, P: np.ndarray, lb: np.ndarray,
                ub: np.ndarray) -> bool:
    """:func:`qp_bounds` into ``lb`` and ``ub`` (length nv): the velocity and position
    bounds, then on the joints with a finite a_max the dynamics limits
    (:func:`dynamics_bounds`). Feasible means the velocity and position bounds are."""
    nv = P.shape[1]
    k = wd[7]
    ok = True
    D = P.shape[0] - DYN_ROWS
    for a in range(nv):
        lo, hi = static_bounds(q, wd, P, a)
        i = int(P[nv + 6, a])  # q index, -1 without position limits
        ok = ok and lo <= hi
        if P[D, a] < math.inf:
            if i >= 0:  # room to the position limits, m or rad
                lo, hi = dynamics_bounds(lo, hi, q[i] - P[nv + 3, a] / k,
                                         P[nv + 4, a] / k - q[i], P[D, a], P[D + 1, a],
                                         P[D + 2, a], P[D + 3, a], wd[8])
            else:
                lo, hi = dynamics_bounds(lo, hi, math.inf, math.inf, P[D, a], P[D + 1, a],
                                         P[D + 2, a], P[D + 3, a], wd[8])
        lb[a], ub[a] = lo, hi
    return ok


@kernel
def stop_command(q: np.ndarray, wd: np.ndarray, P: np.ndarray, qd: np.ndarray) -> float:
    """One step of a controlled stop at ``q``, into ``qd`` and committed: each joint
    decelerates as hard as its limits allow without passing zero speed
    (:func:`viable_acceleration` toward 0, within :func:`bounds_into`'s bounds).
    Without dynamics limits (inf a_max) the command is zero at once. Returns the
    largest ``|qd|``."""
    nv = P.shape[1]
    D = P.shape[0] - DYN_ROWS
    lb, ub = np.empty(nv), np.empty(nv)
    bounds_into(q, wd, P, lb, ub)
    dt, top = wd[8], 0.0
    for a in range(nv):
        v = P[D + 2, a]
        if P[D, a] < math.inf:
            s = -viable_acceleration(abs(v), dt, P[D + 1, a]) if v >= 0.0 else \
                viable_acceleration(abs(v), dt, P[D + 1, a])
            qd[a] = min(max(v + s * dt, lb[a]), ub[a])
            if abs(qd[a]) < 1e-12:  # rounding's remainder of zero speed
                qd[a] = 0.0
        else:
            qd[a] = 0.0
        top = max(top, abs(qd[a]))
    commit_command(P, qd, dt)
    return top


@kernel
def qp_setup(J: np.ndarray, twist: np.ndarray, q: np.ndarray, wd: np.ndarray,
             P: np.ndarray) -> bool:
    """The QP of one tick into ``P`` (and the tick's ``J`` and ``twist`` kept for
    :func:`qp_post`), with the singularity damping of :func:`singularity_damping` added
    to H's diagonal when the tick is below the threshold (:func:`above_threshold`).

    Returns whether the bounds are feasible (``lb <= ub``; False for NaN as well).
    """
    qp_cost(J, twist, wd, P)
    return qp_bounds(q, wd, P)


@kernel
def qp_cost(J: np.ndarray, twist: np.ndarray, wd: np.ndarray, P: np.ndarray) -> None:
    """The cost part of :func:`qp_setup`: ``J`` and ``twist`` kept, ``H`` and ``f``, the
    singularity damping."""
    nv = J.shape[1]
    P[nv + 7:nv + 13] = J
    r = ramp_in(P)
    for i in range(6):
        wd[10 + i] = r * twist[i]  # the twist the resolver realizes
    twist = wd[10:16]
    H, f = P[:nv], P[nv]
    normal_equations(J, wd[:6], twist, wd[6], H, f)
    wd[WD_OUT], wd[WD_OUT + 1], wd[WD_OUT + 2] = 0.0, 0.0, math.nan
    m = min(nv, 6)
    if not above_threshold(J, wd, H, P[nv + 13:nv + 13 + m]):
        lam2 = singularity_damping(J, twist, wd)
        for a in range(nv):
            H[a, a] += lam2  # H = J^T W^2 J + (damping + lambda^2) I


@kernel
def qp_post(x: np.ndarray, P: np.ndarray, wd: np.ndarray, R: np.ndarray) -> float:
    """After the solver, into ``R``: ``qd`` = ``x`` clipped into ``[lb, ub]`` (a tolerance
    never breaks a bound), the bounds, the achieved twist ``J qd``, the twist error
    ``|J qd - twist|`` (returned), the number of bounds active within ``wd[9]``, then the
    singularity damping of the tick, its flag and ``sigma_min`` from ``wd[19:22]``."""
    nv = x.shape[0]
    lb, ub, J, tol, twist = P[nv + 1], P[nv + 2], P[nv + 7:nv + 13], wd[9], wd[10:16]
    qd, achieved = R[:nv], R[3 * nv:3 * nv + 6]
    active = 0
    for a in range(nv):
        qd[a] = min(max(x[a], lb[a]), ub[a])
        active += qd[a] <= lb[a] + tol or qd[a] >= ub[a] - tol
    R[nv:2 * nv] = lb
    R[2 * nv:3 * nv] = ub
    matvec(J, qd, achieved)  # J qd
    err = 0.0
    for r in range(6):
        err += (achieved[r] - twist[r]) ** 2
    R[3 * nv + 6] = math.sqrt(err)
    R[3 * nv + 7] = active
    R[3 * nv + 8:3 * nv + 11] = wd[WD_OUT:WD_OUT + 3]
    return R[3 * nv + 6]


def unconstrained_scratch(nv: int) -> np.ndarray:
    """The scratch ``C`` of :func:`qp_unconstrained` for ``nv`` velocities."""
    return np.zeros((min(nv, 6) + 2, max(nv, 6)))


@kernel
def cholesky_solve(G: np.ndarray, b: np.ndarray) -> bool:
    """``G y = b`` for a symmetric positive definite ``G`` (m, m), in place: ``G``'s
    lower triangle becomes its Cholesky factor ``L`` (``G = L L^T``,
    :func:`~armservo.robot.singularity.cholesky_pd`) and ``b`` becomes ``y``. Returns
    False, ``b`` untouched, when a pivot is not positive (or NaN)."""
    m = G.shape[0]
    if not cholesky_pd(G, m):
        return False
    llt_solve(G, b, m)
    return True


@kernel
def qp_unconstrained(P: np.ndarray, wd: np.ndarray, C: np.ndarray) -> bool:
    """The minimizer of the QP that :func:`qp_setup` put in ``P`` when no bound binds,
    ``x = -H^-1 f``, into ``C[m]`` (m = min(nv, 6)). Returns whether it is finite and
    within ``[lb, ub]``: then it is the QP's solution (the cost is strictly convex), else
    a QP solver must find the active set.

    ``nv <= 6``: Cholesky of ``H = J^T W^2 J + d I`` itself. ``nv > 6``: the same minimizer
    from the 6 x 6 system of the push-through identity, with ``B = W J`` and ``d`` the
    damping plus the singularity damping of the tick (``wd[6] + wd[19]``)::

        x = (B^T B + d I)^-1 B^T W twist = B^T (B B^T + d I)^-1 W twist

    whose conditioning is that of ``J`` (``H``'s is about ``1 / d`` on a redundant arm).
    """
    nv = P.shape[1]
    m = min(nv, 6)
    G, x, b = C[:m, :m], C[m, :nv], C[m + 1, :m]
    if nv <= 6:
        G[:, :] = P[:nv]
        for a in range(nv):
            b[a] = -P[nv, a]
        if not cholesky_solve(G, b):
            return False
        x[:] = b
    else:
        J, w, twist, d = P[nv + 7:nv + 13], wd[:6], wd[10:16], wd[6] + wd[WD_OUT]
        for r in range(6):
            for s in range(r + 1):
                acc = 0.0
                for a in range(nv):
                    acc += J[r, a] * J[s, a]
                G[r, s] = G[s, r] = w[r] * w[s] * acc  # B B^T
            G[r, r] += d
            b[r] = w[r] * twist[r]  # W twist
        if not cholesky_solve(G, b):
            return False
        for a in range(nv):
            acc = 0.0
            for r in range(6):
                acc += J[r, a] * w[r] * b[r]
            x[a] = acc  # B^T y
    lb, ub = P[nv + 1], P[nv + 2]
    for a in range(nv):
        if not lb[a] <= x[a] <= ub[a]:  # NaN too
            return rate_limited(x, P)
    return True


# qp_lean's codes
LEAN_REJECTED, LEAN_INFEASIBLE, LEAN_SET_UP, LEAN_SOLVED = -1, 0, 1, 2


@kernel
def qp_lean(J: np.ndarray, twist: np.ndarray, q: np.ndarray, wd: np.ndarray, P: np.ndarray,
            C: np.ndarray, R: np.ndarray) -> int:
    """:func:`check_tick` and :func:`qp_setup` (the bounds computed once, in ``C``'s
    scratch rows until they are known feasible), then, when no bound binds, the closed
    form (:func:`qp_unconstrained`) and :func:`qp_post` into ``R``, in one call. Returns
    ``LEAN_REJECTED`` (``q`` or ``twist`` not finite, or the bounds infeasible: nothing
    written), ``LEAN_SOLVED`` (``R`` written) or ``LEAN_SET_UP`` (a QP solver must solve
    ``P``'s QP). ``LEAN_INFEASIBLE`` is not returned (the check refuses first)."""
    if check_inputs(q, twist) != OK:
        return LEAN_REJECTED
    nv = P.shape[1]
    m = min(nv, 6)
    lb, ub = C[m, :nv], C[m + 1, :nv]
    if not bounds_into(q, wd, P, lb, ub):
        return LEAN_REJECTED
    P[nv + 1], P[nv + 2] = lb, ub
    static_bounds_into(q, wd, P)
    qp_cost(J, twist, wd, P)
    if not qp_unconstrained(P, wd, C):
        return LEAN_SET_UP
    if not math.isfinite(qp_post(C[m, :nv], P, wd, R)):
        return LEAN_SET_UP  # an overflow: the solver's path says what it is
    return LEAN_SOLVED
