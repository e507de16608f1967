"""Stage 2 of :class:`~armservo.robot.constrained.ConstrainedResolver`: the joint velocity
closest to a reference among those with stage 1's twist, ``qd = qd1 + N z`` with ``N`` an
orthonormal basis of the null space of J (see :mod:`armservo.robot.constrained`)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from armservo._jit import kernel

__all__ = ["DAQP_INF", "null_basis", "null_space_step", "stage2_line"]

DAQP_INF = 1e30  # daqp's infinity


@kernel
def null_basis(J: np.ndarray, N: np.ndarray) -> None:
    """An orthonormal basis of the null space of the m x nv ``J`` (m < nv) into the rows of
    ``N`` (nv - m, nv): the last columns of ``Q`` of a Householder QR of ``J^T``
    (orthogonal to J's rows, so ``J N^T = 0`` to rounding, whatever J's rank)."""
    nv = J.shape[1]
    m = J.shape[0]
    V = np.empty((nv, m))  # J^T, reduced in place
    for i in range(nv):
        for j in range(m):
            V[i, j] = J[j, i]
    U = np.zeros((m, nv))  # the reflectors' vectors
    beta = np.zeros(m)
    for j in range(m):
        s = 0.0
        for i in range(j, nv):
            s += V[i, j] * V[i, j]
        norm = math.sqrt(s)
        if norm == 0.0:
            continue  # a zero column: no reflection
        alpha = -norm if V[j, j] >= 0.0 else norm
        for i in range(j, nv):
            U[j, i] = V[i, j]
        U[j, j] -= alpha
        vv = 0.0
        for i in range(j, nv):
            vv += U[j, i] * U[j, i]
        if vv == 0.0:
            continue
        beta[j] = 2.0 / vv
        for c in range(j, m):  # V = (I - beta u u^T) V
            t = 0.0
            for i in range(j, nv):
                t += U[j, i] * V[i, c]
            t *= beta[j]
            for i in range(j, nv):
                V[i, c] -= t * U[j, i]
    k = nv - m
    for c in range(k):  # Q e_{m + c} = H_0 ... H_{m-1} e_{m + c}
        x = np.zeros(nv)
        x[m + c] = 1.0
        for j in range(m - 1, -1, -1):
            if beta[j] == 0.0:
                continue
            t = 0.0
            for i in range(j, nv):
                t += U[j, i] * x[i]
            t *= beta[j]
            for i in range(j, nv):
                x[i] -= t * U[j, i]
        for i in range(nv):
            N[c, i] = x[i]


@kernel
def _line_step(n: np.ndarray, qd1: np.ndarray, ref: np.ndarray, lb: np.ndarray,
               ub: np.ndarray, A: np.ndarray, upper: np.ndarray, out: np.ndarray) -> float:
    """Stage 2 along one null direction ``n``: ``z`` minimizing ``|qd1 + n z - ref|``
    within ``lb <= qd1 + n z <= ub`` and ``A n z <= upper`` (``upper >= 0``, so z = 0 is
    feasible), ``out = qd1 + n z``. Returns z."""
    nv = n.shape[0]
    z = 0.0
    for i in range(nv):
        z += n[i] * (ref[i] - qd1[i])  # unconstrained: n^T (ref - qd1), |n| = 1
    lo, hi = -math.inf, math.inf
    for i in range(nv):
        g = n[i]
        if g > 0.0:
            hi = min(hi, (ub[i] - qd1[i]) / g)
            lo = max(lo, (lb[i] - qd1[i]) / g)
        elif g < 0.0:
            hi = min(hi, (lb[i] - qd1[i]) / g)
            lo = max(lo, (ub[i] - qd1[i]) / g)
    for r in range(A.shape[0]):
        g = 0.0
        for i in range(nv):
            g += A[r, i] * n[i]
        if g > 0.0:
            hi = min(hi, upper[r] / g)
        elif g < 0.0:
            lo = max(lo, upper[r] / g)
    lo, hi = min(lo, 0.0), max(hi, 0.0)  # z = 0 stays feasible whatever the rounding
    z = min(max(z, lo), hi)
    for i in range(nv):
        out[i] = qd1[i] + n[i] * z
    return z


@kernel
def stage2_line(J: np.ndarray, x: np.ndarray, ref: np.ndarray, lb: np.ndarray,
                ub: np.ndarray, A: np.ndarray, b: np.ndarray, Nt: np.ndarray,
                qd1: np.ndarray, out: np.ndarray) -> float:
    """Stage 2 of a tick with one null direction (nv = 7), fused: ``qd1`` = ``x`` clipped
    into the bounds, the null direction of ``J`` into ``Nt`` (1, nv), then
    :func:`_line_step` with the rows ``A qd <= max(b, A qd1)`` into ``out``. Returns z."""
    nv = x.shape[0]
    for i in range(nv):
        qd1[i] = min(max(x[i], lb[i]), ub[i])
    null_basis(J, Nt)
    m = A.shape[0]
    upper = np.empty(m)
    for r in range(m):
        s = 0.0
        for i in range(nv):
            s += A[r, i] * qd1[i]
        upper[r] = max(b[r] - s, 0.0)
    return _line_step(Nt[0], qd1, ref, lb, ub, A, upper, out)


def null_space_step(J: np.ndarray, qd1: np.ndarray, ref: np.ndarray, lb: np.ndarray,
                    ub: np.ndarray, A: np.ndarray | None = None, upper: np.ndarray | None = None,
                    *, use_qp: bool = False, solve: Any = None) -> np.ndarray | None:
    """Stage 2: ``qd1 + N z`` closest to ``ref`` within the bounds and rows (the module
    docstring).

    Parameters
    ----------
    J : numpy.ndarray
        (6, nv), nv > 6.
    qd1 : numpy.ndarray
        Stage 1's answer within ``[lb, ub]``.
    ref : numpy.ndarray
        ``qd_ref``.
    lb, ub : numpy.ndarray
        The velocity bounds.
    A, upper : numpy.ndarray, optional
        Rows ``A N z <= upper`` (upper >= 0: ``max(b, A qd1) - A qd1``).
    use_qp : bool
        Solve with daqp also for a single null direction (for testing; more than one
        always does).
    solve : callable, optional
        ``daqp.solve``.

    Returns
    -------
    numpy.ndarray or None
        ``qd2``; None if daqp failed.
    """
    nv = J.shape[1]
    k = nv - J.shape[0]
    Nt = np.empty((k, nv))
    null_basis(J, Nt)
    N = Nt.T
    if A is None:
        A, upper = np.zeros((0, nv)), np.zeros(0)
    out = np.empty(nv)
    if k == 1 and not use_qp:
        _line_step(Nt[0], qd1, ref, lb, ub, A, upper, out)
        return out
    if solve is None:
        import daqp

        solve = daqp.solve
    G = np.vstack((N, A @ N))
    hi = np.concatenate((ub - qd1, upper))
    lo = np.concatenate((lb - qd1, np.full(len(upper), -DAQP_INF)))
    z, _, flag, _ = solve(np.eye(k), N.T @ (qd1 - ref), G, hi, lo,
                          np.zeros(len(hi), dtype=np.int32))
    if flag < 1 or not np.all(np.isfinite(z)):
        return None
    g = G @ z
    t = 1.0  # back inside the rows if a tolerance left it out (z = 0 is feasible)
    over, under = g > hi, g < lo
    if over.any():
        t = min(t, float(np.min(hi[over] / g[over])))
    if under.any():
        t = min(t, float(np.min(lo[under] / g[under])))
    np.add(qd1, N @ (max(t, 0.0) * z), out=out)
    return out
