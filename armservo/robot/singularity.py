"""Singularity-robust damping of the resolver's QP.

Below a threshold ``eps`` of the smallest singular value of J
(the 6th for a redundant arm) the damping grows: the variable damping of S. Chiaverini,
"Singularity-robust task-priority redundancy resolution for real-time kinematic control
of robot manipulators", IEEE Trans. Robot. Automat. 13(3):398-410, 1997 (after
Y. Nakamura and H. Hanafusa, "Inverse kinematic solutions with singularity robustness
for robot manipulator control", ASME J. Dyn. Syst. Meas. Control 108(3):163-171, 1986)::

    lambda^2 = (1 - (sigma_min / eps)^2) lambda_max^2      if sigma_min < eps, else 0
    lambda_max = max(singularity_damping, |P W twist| / (2 v_bar))

is added to ``damping`` on that tick (H's diagonal). ``P W twist`` is the part of the
weighted twist along the left singular vector of ``sigma_min`` (plus, with fewer than 6
joints, along the directions J cannot reach at all) and ``v_bar`` the smallest joint speed
limit. The law is continuous in q: 0 at ``sigma_min = eps``, ``lambda_max^2`` at 0.

- With ``lambda_max = eps`` (the defaults) the damped gain of the singular direction,
  ``s / (s^2 + lambda^2)``, is exactly ``s / eps^2`` below ``eps``: the straight line
  that meets the undamped ``1 / s`` at ``eps``, never above ``1 / eps``.
- The twist term: a twist along a singular direction is unstable under integration with
  any fixed damping. Moving makes a little of it reachable through the well-conditioned
  joints, which then mostly move the frame across the twist, and that motion grows at
  about ``|P twist| / lambda^2`` per second (the UR5 at q = 0 with 100 rad/s along its
  singular direction: at its speed limits within 55 ms, 4.8 m/s of linear velocity that
  nobody asked for). ``lambda >= |P W twist| / (2 v_bar)`` bounds that rate by
  ``4 v_bar^2 / |P W twist|`` and keeps the singular direction's joint speed
  ``s / (s^2 + lambda^2) |P W twist| <= |P W twist| / (2 lambda)`` within ``v_bar``
  without the bounds (exact for W = I). ``singularity_speed_bound=False`` drops it.
- The threshold is on J itself, not W J: a zero weight that drops a twist component does
  not make every configuration "singular".
- Defaults ``eps = lambda_max = 0.02`` (``SINGULARITY_THRESHOLD``,
  ``SINGULARITY_DAMPING``; J's singular values are in m/rad and rad/rad): below every
  ``sigma_min`` met by the shipped arm scenarios on every shipped robot (teaching, IK and
  run; the least 0.0395, UR3 arm-eye-to-hand, then 0.059 on the Bravo 7 and >= 0.11 on
  the others, 0.18 on the UR5), so none of them changes; about a fifth of uniform random
  UR5 configurations and a seventh of the Panda's are below it.

Cost: every tick a Cholesky factorization of ``J^T J - eps^2 I`` (``J J^T`` for more than
6 joints; with W = I and at most 6 joints ``H - (damping + eps^2) I``, the same matrix up
to rounding), which completes with positive pivots exactly when ``sigma_min >= eps``; only
when it fails are ``sigma_min`` and ``P`` computed (``numpy.linalg.eigh`` of ``J J^T``).
Away from singularities nothing is added: the QP is bit-identical to the one without
singularity damping. Where the two tests disagree by a rounding error at the threshold
``lambda^2`` is a rounding error too.
"""

from __future__ import annotations

import math

import numpy as np

from armservo._jit import kernel

__all__ = ["SINGULARITY_DAMPING", "SINGULARITY_THRESHOLD", "WD_OUT", "WD_SIZE",
           "above_threshold", "cholesky_pd", "gram_above", "llt_solve", "singular_part",
           "singularity_damping"]

# the defaults (see the module docstring and VelocityResolver)
SINGULARITY_THRESHOLD = 0.02
SINGULARITY_DAMPING = 0.02
# the resolver's ``wd`` (armservo.robot.qp_kernels): eps^2 [16], lambda_max^2 [17],
# 1 / (4 v_bar^2) [18]; written here: lambda^2 [19], below [20], sigma_min [21]
WD_SIZE = 22
_WD_EPS2, _WD_LMAX2, _WD_SPEED, WD_OUT = 16, 17, 18, 19


@kernel(inline="always")
def _cholesky_step(G: np.ndarray, j: int, m: int) -> bool:
    """Column ``j`` of the Cholesky factor of ``G`` (lower triangle, in place); False if
    its pivot is not positive."""
    d = G[j, j]
    for k in range(j):
        d -= G[j, k] * G[j, k]  # l_jj^2 = g_jj - sum_k l_jk^2
    if not d > 0.0:
        return False
    d = math.sqrt(d)
    G[j, j] = d
    for i in range(j + 1, m):
        s = G[i, j]
        for k in range(j):
            s -= G[i, k] * G[j, k]
        G[i, j] = s / d  # l_ij = (g_ij - sum_k l_ik l_jk) / l_jj
    return True


@kernel
def cholesky_pd(G: np.ndarray, m: int) -> bool:
    """Whether the symmetric ``G[:m, :m]`` (its lower triangle) is positive definite: its
    Cholesky factorization ``G = L L^T`` completes with positive pivots (``L`` overwrites
    the lower triangle). False for NaN."""
    if m == 6:  # the usual size, spelt out: the loops unroll (about 2x faster)
        for j in range(6):
            if not _cholesky_step(G, j, 6):
                return False
        return True
    for j in range(m):
        if not _cholesky_step(G, j, m):
            return False
    return True


@kernel(inline="always")
def llt_solve(L: np.ndarray, b: np.ndarray, m: int) -> None:
    """``b <- (L L^T)^-1 b`` in place, for the lower triangle of ``L[:m, :m]`` (the
    factor :func:`cholesky_pd` leaves)."""
    for i in range(m):  # L z = b
        s = b[i]
        for k in range(i):
            s -= L[i, k] * b[k]
        b[i] = s / L[i, i]
    for i in range(m - 1, -1, -1):  # L^T y = z
        s = b[i]
        for k in range(i + 1, m):
            s -= L[k, i] * b[k]
        b[i] = s / L[i, i]


@kernel(inline="always")
def _jtj_minus(J: np.ndarray, eps2: float, G: np.ndarray, nv: int) -> None:
    """``G = J^T J - eps^2 I`` (lower triangle) of a 6 x nv J. Inlined: a literal ``nv``
    unrolls the loops."""
    for a in range(nv):
        for b in range(a + 1):
            s = 0.0
            for r in range(6):
                s += J[r, a] * J[r, b]  # (J^T J)_ab
            G[a, b] = s
        G[a, a] -= eps2


@kernel(inline="always")
def _jjt_minus(J: np.ndarray, eps2: float, G: np.ndarray, nv: int) -> None:
    """``G = J J^T - eps^2 I`` (lower triangle, 6 x 6) of a 6 x nv J. Inlined: a literal
    ``nv`` unrolls the loops."""
    for a in range(6):
        for b in range(a + 1):
            s = 0.0
            for c in range(nv):
                s += J[a, c] * J[b, c]  # (J J^T)_ab
            G[a, b] = s
        G[a, a] -= eps2


@kernel
def gram_above(J: np.ndarray, eps2: float, G: np.ndarray) -> bool:
    """Whether ``sigma_min(J) >= eps`` for a J of 6 rows: ``J^T J - eps^2 I``
    (``J J^T - eps^2 I`` when J has more than 6 columns), formed in ``G`` (at least
    m x m, m = min(6, nv)), is positive definite (:func:`cholesky_pd`)."""
    nv = J.shape[1]
    if nv == 6:  # the usual sizes spelt out: the loops unroll (about 2x faster)
        _jtj_minus(J, eps2, G, 6)
    elif nv == 7:
        _jjt_minus(J, eps2, G, 7)
    elif nv < 6:
        _jtj_minus(J, eps2, G, nv)
    else:
        _jjt_minus(J, eps2, G, nv)
    return cholesky_pd(G, min(nv, 6))


@kernel
def singular_part(J: np.ndarray, wt: np.ndarray) -> tuple[float, float]:
    """``sigma_min(J)^2`` and ``|P wt|^2``, the squared norm of ``wt``'s part along J's
    left singular vectors of ``sigma_min`` (and of the 6 - nv directions J cannot
    reach at all when it has fewer than 6 columns): from the eigenvectors of the 6 x 6
    ``J J^T`` (ascending eigenvalues ``sigma_i^2``, padded with 6 - nv zeros). NaN, NaN
    if J is not finite."""
    n, nv = J.shape
    for r in range(n):
        for c in range(nv):
            if not math.isfinite(J[r, c]):
                return math.nan, math.nan
    lam, U = np.linalg.eigh(J @ J.T)
    i = max(0, n - nv)  # sigma_min^2 = lam[i]; lam[:i] are the structural zeros
    tp2 = 0.0
    for j in range(i + 1):
        s = 0.0
        for r in range(n):
            s += U[r, j] * wt[r]
        tp2 += s * s  # (u_j . W twist)^2
    return max(lam[i], 0.0), tp2


@kernel(inline="always")
def above_threshold(J: np.ndarray, wd: np.ndarray, H: np.ndarray, G: np.ndarray) -> bool:
    """The test of every tick: whether ``sigma_min(J) >= eps`` (always True when
    ``eps = 0``). ``H`` is the tick's normal matrix, ``G`` an m x m scratch."""
    eps2 = wd[_WD_EPS2]
    if not eps2 > 0.0:
        return True
    nv = J.shape[1]
    if nv <= 6 and wd[0] == wd[1] == wd[2] == wd[3] == wd[4] == wd[5] == 1.0:
        # W = I: H = J^T J + damping I already, so G = H - (damping + eps^2) I
        shift = wd[6] + eps2
        for a in range(nv):
            for b in range(a + 1):
                G[a, b] = H[a, b]
            G[a, a] -= shift
        return cholesky_pd(G, nv)
    return gram_above(J, eps2, G)


@kernel
def singularity_damping(J: np.ndarray, twist: np.ndarray, wd: np.ndarray) -> float:
    """The damping to add on a tick below the threshold (written with the flag and
    ``sigma_min`` into ``wd[19:22]``), Chiaverini's law (see the module docstring)::

        lambda^2 = (1 - sigma_min^2 / eps^2) max(lambda_max^2, |P W twist|^2 / (4 v_bar^2))
    """
    wt = wd[:6] * twist  # W twist
    s2, tp2 = singular_part(J, wt)
    if not s2 == s2:  # a non-finite J: left to the bounds' and solver's checks
        return 0.0
    lmax2 = wd[_WD_LMAX2]
    if math.isfinite(tp2):
        lmax2 = max(lmax2, tp2 * wd[_WD_SPEED])  # lambda_max >= |P W twist| / (2 v_bar)
    lam2 = max(0.0, 1.0 - s2 / wd[_WD_EPS2]) * lmax2  # Chiaverini (1997)
    wd[WD_OUT], wd[WD_OUT + 1], wd[WD_OUT + 2] = lam2, 1.0, math.sqrt(s2)
    return lam2
