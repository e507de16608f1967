"""``sigma_min`` of the controlled frame's body Jacobian at every tick of a run, after it.

``sigma_min(J)`` is the smallest of the ``min(6, nv)`` singular values of the 6 x nv J
(:mod:`armservo.robot.conditioning`); its square is the smallest eigenvalue ``lambda_1``
of the Gram matrix ``G`` (``J^T J``, or ``J J^T`` for more than 6 joints). Tick to tick J
changes little, so each tick's ``lambda_1`` is found from the previous one:

- ``L L^T = G - s I`` with ``s = (1 - 1e-3) lambda_1(prev)``: it completes with positive
  pivots only if every eigenvalue is above ``s``;
- three steps of inverse iteration ``v <- (G - s I)^-1 v / |.|`` from the previous
  eigenvector; ``mu = |J v|^2`` (or ``|J^T v|^2``), the Rayleigh quotient, is never below
  ``lambda_1``;
- the check: ``G - (1 - 1e-10) mu I`` is positive definite, so ``lambda_1`` lies in
  ``((1 - 1e-10) mu, mu]``: ``mu`` is ``lambda_1`` to ``1e-10`` relative.

A tick that fails a check, the first one, and a nearly singular J (``lambda_1 < 1e-8
trace G``, where the Gram matrix loses digits) take LAPACK's SVD of J instead, in numpy.
"""

from __future__ import annotations

import math

import numpy as np

from armservo._jit import kernel
from armservo.robot.singularity import gram_above, llt_solve

__all__ = ["smallest_singular_values", "sigma_min_from"]

_SHIFT = 1e-3  # s below the previous lambda_1, relative
_CHECK = 1e-10  # the verified bound on lambda_1, relative
_NEAR_SINGULAR = 1e-8  # lambda_1 / trace(G) below which LAPACK's SVD is used


@kernel(inline="always")
def _rayleigh(J: np.ndarray, v: np.ndarray) -> float:
    """``v^T G v``: ``|J v|^2`` (``G = J^T J``, nv <= 6) or ``|J^T v|^2`` (``G = J J^T``)."""
    rows, cols = J.shape
    mu = 0.0
    if cols <= rows:
        for r in range(rows):
            s = 0.0
            for c in range(cols):
                s += J[r, c] * v[c]
            mu += s * s
    else:
        for c in range(cols):
            s = 0.0
            for r in range(rows):
                s += J[r, c] * v[r]
            mu += s * s
    return mu


@kernel
def sigma_min_from(J: np.ndarray, k: int, v: np.ndarray, out: np.ndarray) -> int:
    """``out[i] = sigma_min(J[i])`` for ``i = k, k + 1, ...`` by verified inverse iteration
    from ``out[k - 1]`` and its unit eigenvector ``v`` of the Gram matrix (updated in
    place), as the module docstring says. Returns the first tick it could not verify
    (``len(J)``: all done)."""
    n, rows, cols = J.shape
    m = min(rows, cols)
    L, w = np.empty((m, m)), np.empty(m)
    lam = out[k - 1] ** 2
    for i in range(k, n):
        Ji = J[i]
        trace = 0.0
        for r in range(rows):
            for c in range(cols):
                trace += Ji[r, c] * Ji[r, c]
        if not lam >= _NEAR_SINGULAR * trace or not gram_above(Ji, (1.0 - _SHIFT) * lam, L):
            return i
        for _ in range(3):
            w[:] = v
            llt_solve(L, w, m)  # (G - s I)^-1 v
            nw = 0.0
            for j in range(m):
                nw += w[j] * w[j]
            nw = math.sqrt(nw)
            for j in range(m):
                v[j] = w[j] / nw
        mu = _rayleigh(Ji, v)  # >= lambda_1
        if not gram_above(Ji, (1.0 - _CHECK) * mu, L):  # lambda_1 > (1 - 1e-10) mu
            return i
        out[i] = math.sqrt(mu)
        lam = mu
    return n


def _gram(J: np.ndarray) -> np.ndarray:
    return J.T @ J if J.shape[1] <= J.shape[0] else J @ J.T


def smallest_singular_values(J: np.ndarray) -> np.ndarray:
    """``sigma_min`` of each Jacobian of a run.

    Parameters
    ----------
    J : numpy.ndarray, shape (n, 6, nv)
        The body Jacobians, tick by tick.

    Returns
    -------
    numpy.ndarray, shape (n,)
        The ``min(6, nv)``-th singular value of each: LAPACK's, or verified to ``1e-10``
        relative in ``sigma^2`` (see the module docstring). NaN for a J with NaN.
    """
    J = np.ascontiguousarray(J, dtype=float)
    n = len(J)
    out = np.empty(n)
    if n == 0:
        return out
    v = np.empty(min(J.shape[1:]))
    k = 0
    while k < n:  # LAPACK's tick, then verified ones from it
        if not np.isfinite(J[k]).all():
            out[k] = math.nan
            k += 1
            continue
        out[k] = np.linalg.svd(J[k], compute_uv=False)[-1]
        v[:] = np.linalg.eigh(_gram(J[k]))[1][:, 0]
        k = sigma_min_from(J, k + 1, v, out) if k + 1 < n else n
    return out
