"""The QP solvers of the velocity resolver: daqp (direct), OSQP (direct, set up once,
warm started) and any ``qpsolvers`` solver, with daqp as the fallback of the other two.

:class:`QPSolvers` is a part of :class:`~armservo.robot.resolver.VelocityResolver`: it
solves the tick's QP held in the resolver's ``H``, ``f`` and bounds.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from armservo.errors import InfeasibleQPError, ResolverError

__all__ = ["GENERIC_PREFIX", "OSQP_DEFAULTS", "QPSolvers", "available_solvers", "daqp_error"]

# OSQP settings used unless overridden (its defaults, eps 1e-3, are too coarse here)
OSQP_DEFAULTS: dict[str, Any] = {
    "eps_abs": 1e-8,
    "eps_rel": 1e-8,
    "polishing": False,  # it prints even when not verbose
    "warm_starting": True,
    "max_iter": 10000,
    "verbose": False,
}
GENERIC_PREFIX = "qpsolvers:"


def available_solvers() -> list[str]:
    """Return the solver names :class:`VelocityResolver` accepts.

    Returns
    -------
    list of str
        ``"daqp"`` and ``"osqp"`` (direct interfaces), every solver of
        ``qpsolvers.available_solvers``, and each of those as ``"qpsolvers:<name>"`` to
        force the generic ``qpsolvers.solve_qp`` path.
    """
    import qpsolvers

    names = ["daqp", "osqp"]
    names += [s for s in qpsolvers.available_solvers if s not in names]
    names += [GENERIC_PREFIX + s for s in qpsolvers.available_solvers]
    return names


def daqp_error(flag: int, message: str) -> ResolverError:
    """The error of daqp's exit ``flag`` (< 1): InfeasibleQPError for -1, else
    ResolverError."""
    return (InfeasibleQPError if flag == -1 else ResolverError)(message)


class QPSolvers:
    """The solver of a :class:`~armservo.robot.resolver.VelocityResolver`: set up by
    :meth:`_setup_solver`, called as ``_solve_qp(lb, ub)`` on the tick's ``H`` and ``f``.

    Attributes
    ----------
    fallback_ticks : int
        Ticks on which the chosen solver (OSQP, or a ``qpsolvers`` one) gave no solution,
        after its retry, and daqp solved the QP instead.
    """

    H: np.ndarray
    f: np.ndarray
    nv: int
    solver_options: dict[str, Any]

    def _setup_solver(self, solver: str) -> None:
        import daqp

        nv = self.nv
        self.fallback_ticks = 0
        # the fallback when another solver fails (not named _daqp: sim.loop calls a
        # resolver's _daqp directly when it has one)
        self._fallback_daqp = daqp.solve
        self._fallback_args = (np.zeros((0, nv)), np.zeros(nv, dtype=np.int32))
        if solver == "daqp":
            self._daqp = daqp.solve
            self.A0 = np.zeros((0, nv))
            self.sense = np.zeros(nv, dtype=np.int32)
            self._daqp_args = (self.H, self.f, self.A0, self.ub, self.lb, self.sense)
            self._solve_qp = self._solve_daqp
        elif solver == "osqp":
            self._setup_osqp()
            self._solve_qp = self._solve_osqp
        else:
            import qpsolvers

            self._qpsolvers = qpsolvers.solve_qp
            self._generic_name = solver.removeprefix(GENERIC_PREFIX)
            self._solve_qp = self._solve_generic

    def _setup_osqp(self) -> None:
        import osqp
        import scipy.sparse as sp

        nv = self.nv
        rows, cols = np.triu_indices(nv)
        order = np.lexsort((rows, cols))  # CSC order: by column, then row
        self._triu_rows, self._triu_cols = rows[order], cols[order]
        self._Px = np.zeros(rows.size)
        # any positive definite matrix with the dense upper-triangular pattern will do
        vals = np.where(self._triu_rows == self._triu_cols, 1.0, 1e-6)
        P = sp.csc_matrix((vals, (self._triu_rows, self._triu_cols)), shape=(nv, nv))
        P.sort_indices()
        if P.nnz != rows.size:
            raise ResolverError("internal error: OSQP sparsity pattern is not dense")
        A = sp.identity(nv, format="csc")
        settings = {**OSQP_DEFAULTS, **self.solver_options}
        self._osqp = osqp.OSQP()
        self._zeros = np.zeros(nv)
        self._osqp.setup(P, np.zeros(nv), A, -np.ones(nv), np.ones(nv), **settings)
        # anything else (inaccurate, infeasible, maximum iterations, ...): retry, then daqp
        self._osqp_solved = osqp.SolverStatus.OSQP_SOLVED

    def _solve_daqp(self, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
        x, _, flag, _ = self._daqp(self.H, self.f, self.A0, ub, lb, self.sense,
                                   **self.solver_options)
        if flag < 1:
            raise daqp_error(flag, f"daqp failed with exit flag {flag}")
        return x

    def _fallback(self, lb: np.ndarray, ub: np.ndarray, why: str) -> np.ndarray:
        """daqp on this tick's QP after ``why`` (the other solver's failure); counted in
        ``fallback_ticks``. Raises InfeasibleQPError if daqp finds the QP infeasible too,
        ResolverError if it fails otherwise."""
        A0, sense = self._fallback_args
        x, _, flag, _ = self._fallback_daqp(self.H, self.f, A0, ub, lb, sense)
        if flag < 1:
            raise daqp_error(flag, f"{why}; the daqp fallback failed too (exit flag {flag})")
        self.fallback_ticks += 1
        return x

    def _solve_osqp(self, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
        # a NaN would poison OSQP's warm start for every later call: refuse it here
        if not (math.isfinite(self.f.dot(self.f)) and math.isfinite(self.H.sum())):
            raise ResolverError("non-finite QP data (twist or Jacobian)")
        np.copyto(self._Px, self.H[self._triu_rows, self._triu_cols])
        self._osqp.update(Px=self._Px, q=self.f, l=lb, u=ub)
        res = self._osqp.solve(raise_error=False)
        status = res.info.status_val
        if status != self._osqp_solved:
            # a warm start from a very different problem can stall ADMM (seen near
            # singularities): retry once from zero
            self._osqp.warm_start(x=self._zeros, y=self._zeros)
            res = self._osqp.solve(raise_error=False)
            status = res.info.status_val
        if status != self._osqp_solved:
            # still not solved (e.g. "maximum iterations reached" on an ill-conditioned
            # H): daqp solves this tick; a fresh start for the next one
            self._osqp.warm_start(x=self._zeros, y=self._zeros)
            return self._fallback(lb, ub, f"osqp failed: {res.info.status} (status {status})")
        return np.array(res.x, dtype=float)  # own copy: the solver reuses its memory

    def _solve_generic(self, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
        x = self._qpsolvers(
            self.H, self.f, lb=lb, ub=ub, solver=self._generic_name, **self.solver_options
        )
        if x is None or not np.isfinite(x).all():
            return self._fallback(lb, ub, f"qpsolvers solver {self._generic_name!r} found no"
                                  " solution")
        return np.array(x, dtype=float)
