"""QP velocity resolver (differential inverse kinematics).

Each control tick, find the joint velocity ``qd`` whose body twist ``J qd`` best matches a
desired body twist ``(v, w)`` of a frame, within the joint velocity limits and such that
one step of length ``dt`` keeps the joints within their position limits::

    minimize    || W (J qd - twist) ||^2 + damping ||qd||^2
    subject to  lb <= qd <= ub

    lb = max(-v_max, gain (q_min - q) / dt),   ub = min(v_max, gain (q_max - q) / dt)

(position terms only on the joints with position limits). The solution is clipped into
``[lb, ub]`` afterwards, so a solver's tolerance never lets a bound be exceeded.

The accuracy of the twist depends on ``damping``: for a non-singular J the twist error is
about ``damping / sigma_min(J)^2 * |twist|`` (1e-9 / 0.05 = 2e-8 per unit of twist on the
shipped homes), plus the solver's own tolerance.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from armservo._jit import kernel
from armservo.errors import ConfigError, InfeasibleQPError, ResolverError
from armservo.robot.model import Robot

__all__ = ["ACTIVE_TOLERANCE", "ResolverResult", "VelocityResolver", "available_solvers"]

# a bound counts as active when qd is within this of it
ACTIVE_TOLERANCE = 1e-9
# OSQP settings used unless overridden (its defaults, eps 1e-3, are too coarse here)
OSQP_DEFAULTS: dict[str, Any] = {
    "eps_abs": 1e-8,
    "eps_rel": 1e-8,
    "polishing": False,  # it prints even when not verbose
    "warm_starting": True,
    "max_iter": 10000,
    "verbose": False,
}
_GENERIC_PREFIX = "qpsolvers:"


@kernel
def qp_setup(J: np.ndarray, twist: np.ndarray, q: np.ndarray, lim: np.ndarray,
             idx: np.ndarray, w: np.ndarray, damping: float, k: float, H: np.ndarray,
             fb: np.ndarray) -> bool:
    """The QP of one tick: ``H = (W J)^T (W J) + damping I``, ``f = -(W J)^T W twist``,
    ``lb = max(-v_max, k (q_min - q))``, ``ub = min(v_max, k (q_max - q))``.

    ``lim`` (3, nv): ``k q_min``, ``k q_max`` (infinite for unbounded joints) and
    ``v_max``; ``idx`` (2, nb): the q and v indices of the bounded joints; ``fb`` (3, nv)
    receives ``f, lb, ub``. Returns whether the bounds are feasible (``lb <= ub``).
    """
    nv = J.shape[1]
    WJ = J * w.reshape(6, 1)
    Wt = w * twist
    for a in range(nv):
        for b in range(a, nv):
            s = 0.0
            for r in range(6):
                s += WJ[r, a] * WJ[r, b]
            H[a, b] = s
            H[b, a] = s
        H[a, a] += damping
        s = 0.0
        for r in range(6):
            s += WJ[r, a] * Wt[r]
        fb[0, a] = -s
    kq = np.zeros(nv)
    for j in range(idx.shape[1]):
        kq[idx[1, j]] = k * q[idx[0, j]]
    ok = True
    for a in range(nv):
        fb[1, a] = max(-lim[2, a], lim[0, a] - kq[a])
        fb[2, a] = min(lim[2, a], lim[1, a] - kq[a])
        ok = ok and fb[1, a] <= fb[2, a]  # False for NaN as well
    return ok


@kernel
def qp_post(x: np.ndarray, fb: np.ndarray, J: np.ndarray, twist: np.ndarray, qd: np.ndarray,
            achieved: np.ndarray, tol: float) -> tuple[float, int]:
    """After the solver: ``qd`` = ``x`` clipped into ``[lb, ub]`` (a tolerance never breaks a
    bound), the twist it achieves ``J qd``, the twist error and the number of active
    bounds (within ``tol``)."""
    nv = x.shape[0]
    active = 0
    for a in range(nv):
        qd[a] = min(max(x[a], fb[1, a]), fb[2, a])
        if qd[a] <= fb[1, a] + tol or qd[a] >= fb[2, a] - tol:
            active += 1
    err = 0.0
    for r in range(6):
        s = 0.0
        for a in range(nv):
            s += J[r, a] * qd[a]
        achieved[r] = s
        err += (s - twist[r]) ** 2
    return math.sqrt(err), active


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
    names += [_GENERIC_PREFIX + s for s in qpsolvers.available_solvers]
    return names


class ResolverResult:
    """Result of one :meth:`VelocityResolver.solve`.

    Attributes
    ----------
    qd : numpy.ndarray
        Joint velocity, length nv, within ``[lb, ub]``.
    achieved_twist : numpy.ndarray
        ``J qd``, the body twist (v, w) it produces, length 6.
    twist_error : float
        ``|achieved_twist - desired twist|`` (unweighted).
    active_lower, active_upper : numpy.ndarray
        Boolean, length nv: ``qd`` within ``ACTIVE_TOLERANCE`` of ``lb`` / ``ub``
        (computed on first access).
    lb, ub : numpy.ndarray
        The velocity bounds of this tick, length nv.
    """

    __slots__ = ("qd", "achieved_twist", "twist_error", "lb", "ub", "_al", "_au")

    def __init__(
        self,
        qd: np.ndarray,
        achieved_twist: np.ndarray,
        twist_error: float,
        lb: np.ndarray,
        ub: np.ndarray,
    ) -> None:
        self.qd = qd
        self.achieved_twist = achieved_twist
        self.twist_error = twist_error
        self.lb = lb
        self.ub = ub
        self._al: np.ndarray | None = None
        self._au: np.ndarray | None = None

    @classmethod
    def empty(cls, nv: int) -> ResolverResult:
        """Return a zeroed result, to pass as ``out`` to :meth:`VelocityResolver.solve`.

        Parameters
        ----------
        nv : int
            Number of joint velocities.

        Returns
        -------
        ResolverResult
        """
        return cls(np.zeros(nv), np.zeros(6), 0.0, np.zeros(nv), np.zeros(nv))

    @property
    def active_lower(self) -> np.ndarray:
        """Boolean array: the lower bound is active (``qd <= lb + ACTIVE_TOLERANCE``)."""
        if self._al is None:
            self._al = self.qd <= self.lb + ACTIVE_TOLERANCE
        return self._al

    @property
    def active_upper(self) -> np.ndarray:
        """Boolean array: the upper bound is active (``qd >= ub - ACTIVE_TOLERANCE``)."""
        if self._au is None:
            self._au = self.qd >= self.ub - ACTIVE_TOLERANCE
        return self._au

    def __repr__(self) -> str:
        return (
            f"ResolverResult(qd={self.qd!r}, twist_error={self.twist_error:.3g},"
            f" active_lower={self.active_lower!r}, active_upper={self.active_upper!r})"
        )


class VelocityResolver:
    """Resolve a desired body twist of a frame into joint velocities with a QP.

    Parameters
    ----------
    robot : Robot
        The robot.
    frame_id : int
        Frame whose body twist (``pinocchio.LOCAL``, linear part first) is controlled.
    dt : float
        Control period, s; turns position limits into velocity bounds.
    solver : str
        ``"daqp"`` (default, direct call), ``"osqp"`` (direct, set up once, warm started,
        ``eps_abs = eps_rel = 1e-8`` unless ``solver_options`` says otherwise; polishing
        is off because OSQP 1.1 prints a line on every polish it skips), or any name from
        :func:`available_solvers` (through ``qpsolvers.solve_qp``).
    weights : array-like of 6
        Non-negative weights W of the twist components (v, w).
    damping : float
        Tikhonov regularization of ``qd``, > 0. It keeps the QP strictly convex near
        singularities and biases the twist by about ``damping / sigma_min(J)^2``.
    position_limit_gain : float
        In (0, 1]: fraction of the remaining distance to a position limit that one step
        may cover.
    solver_options : mapping, optional
        Extra solver settings: keyword arguments of ``daqp.solve``, OSQP settings (they
        override ``OSQP_DEFAULTS``; ``{"eps_abs": 1e-3, "eps_rel": 1e-3}`` restores
        OSQP's own loose defaults) or ``qpsolvers.solve_qp``.

    Raises
    ------
    ConfigError
        On an unknown solver or an invalid parameter.
    """

    def __init__(
        self,
        robot: Robot,
        frame_id: int,
        dt: float,
        solver: str = "daqp",
        weights: Sequence[float] | np.ndarray | None = None,
        damping: float = 1e-9,
        position_limit_gain: float = 1.0,
        solver_options: Mapping[str, Any] | None = None,
    ) -> None:
        if not 0 <= int(frame_id) < robot.model.nframes:
            raise ConfigError(f"frame id {frame_id} out of range [0, {robot.model.nframes})")
        if not (np.isfinite(dt) and dt > 0):
            raise ConfigError(f"dt must be a positive time step, got {dt!r}")
        if not (np.isfinite(damping) and damping > 0):
            raise ConfigError(f"damping must be positive, got {damping!r}")
        if not (np.isfinite(position_limit_gain) and 0 < position_limit_gain <= 1):
            raise ConfigError(f"position_limit_gain must be in (0, 1], got {position_limit_gain!r}")
        w = np.ones(6) if weights is None else np.array(weights, dtype=float).reshape(-1)
        if w.shape != (6,) or not np.isfinite(w).all() or (w < 0).any():
            raise ConfigError(f"weights must be 6 non-negative numbers, got {weights!r}")
        if solver not in available_solvers():
            raise ConfigError(f"unknown QP solver {solver!r}; available: {available_solvers()}")

        self.robot = robot
        self.frame_id = int(frame_id)
        self.dt = float(dt)
        self.solver = solver
        self.weights = w
        self.damping = float(damping)
        self.position_limit_gain = float(position_limit_gain)
        self.solver_options: dict[str, Any] = dict(solver_options or {})

        nv = robot.nv
        self.nv = nv
        self._qshape = (robot.nq,)
        self.H = np.zeros((nv, nv))
        self.fb = np.zeros((3, nv))  # f, lb, ub
        self.f, self.lb, self.ub = self.fb[0], self.fb[1], self.fb[2]
        # Velocity bounds, k = gain / dt:
        #   lb = max(k q_min - k q, -v_max),  ub = min(k q_max - k q, v_max)
        # on the joints with position limits; the others get k q_min = -inf, k q_max = +inf,
        # hence only the velocity limit.
        k = self.position_limit_gain / self.dt
        bq, bv = robot.bounded_q_idx, robot.bounded_v_idx
        self.k = k
        self.lim = np.vstack((np.full(nv, -np.inf), np.full(nv, np.inf), robot.v_max))
        self.lim[0, bv] = k * robot.q_min[bq]
        self.lim[1, bv] = k * robot.q_max[bq]
        self.idx = np.vstack((bq, bv)).astype(np.int64)
        self._qd = np.zeros(nv)
        self._achieved = np.zeros(6)

        if solver == "daqp":
            import daqp

            self._daqp = daqp.solve
            self.A0 = np.zeros((0, nv))
            self.sense = np.zeros(nv, dtype=np.int32)
            self._solve_qp = self._solve_daqp
        elif solver == "osqp":
            self._setup_osqp()
            self._solve_qp = self._solve_osqp
        else:
            import qpsolvers

            self._qpsolvers = qpsolvers.solve_qp
            self._generic_name = solver.removeprefix(_GENERIC_PREFIX)
            self._solve_qp = self._solve_generic

    # --- solvers -------------------------------------------------------------------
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
        self._osqp_ok = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
        self._osqp_infeasible = (
            osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE,
            osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE,
        )

    def _solve_daqp(self, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
        if self.solver_options:
            x, _, flag, _ = self._daqp(
                self.H, self.f, self.A0, ub, lb, self.sense, **self.solver_options
            )
        else:
            x, _, flag, _ = self._daqp(self.H, self.f, self.A0, ub, lb, self.sense)
        if flag < 1:
            cls = InfeasibleQPError if flag == -1 else ResolverError
            raise cls(f"daqp failed with exit flag {flag}")
        return x

    def _solve_osqp(self, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
        # a NaN would poison OSQP's warm start for every later call: refuse it here
        if not (math.isfinite(self.f.dot(self.f)) and math.isfinite(self.H.sum())):
            raise ResolverError("non-finite QP data (twist or Jacobian)")
        np.copyto(self._Px, self.H[self._triu_rows, self._triu_cols])
        self._osqp.update(Px=self._Px, q=self.f, l=lb, u=ub)
        res = self._osqp.solve(raise_error=False)
        status = res.info.status_val
        if status not in self._osqp_ok:
            # a warm start from a very different problem can stall ADMM (seen near
            # singularities): retry once from zero before giving up
            self._osqp.warm_start(x=self._zeros, y=self._zeros)
            res = self._osqp.solve(raise_error=False)
            status = res.info.status_val
        if status not in self._osqp_ok:
            self._osqp.warm_start(x=self._zeros, y=self._zeros)
            cls = InfeasibleQPError if status in self._osqp_infeasible else ResolverError
            raise cls(f"osqp failed: {res.info.status} (status {status})")
        return np.array(res.x, dtype=float)  # own copy: the solver reuses its memory

    def _solve_generic(self, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
        x = self._qpsolvers(
            self.H, self.f, lb=lb, ub=ub, solver=self._generic_name, **self.solver_options
        )
        if x is None:
            raise ResolverError(f"qpsolvers solver {self._generic_name!r} found no solution")
        return np.array(x, dtype=float)

    # --- bounds ------------------------------------------------------------------------
    @staticmethod
    def _check_finite(q: np.ndarray, twist: np.ndarray) -> None:
        if not np.isfinite(q).all():
            raise ResolverError(f"q is not finite: {q}")
        if not np.isfinite(twist).all():
            raise ResolverError(f"twist is not finite: {twist}")

    def _raise_infeasible(self, q: np.ndarray) -> None:
        if not np.isfinite(q).all():
            raise ResolverError(f"q is not finite: {q}")
        bad = np.flatnonzero(~(self.fb[2] - self.fb[1] >= 0.0))
        names = [self.robot.v_names[i] for i in bad]
        raise InfeasibleQPError(
            f"velocity bounds are infeasible (lb > ub) for joints {names}: q is outside its"
            f" position limits by {self.robot.limit_violation(q):.3g}, more than one step"
            " can recover"
        )

    def bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Compute the velocity bounds at ``q``.

        Parameters
        ----------
        q : numpy.ndarray
            Configuration, length nq.

        Returns
        -------
        lb, ub : numpy.ndarray
            Velocity bounds, length nv (new arrays).

        Raises
        ------
        InfeasibleQPError
            If ``lb > ub`` somewhere: ``q`` is outside a position limit by more than one
            step can recover (joint names in the message).
        """
        q = self._as_q(q)
        if not qp_setup(np.zeros((6, self.nv)), np.zeros(6), q, self.lim, self.idx,
                        self.weights, self.damping, self.k, self.H, self.fb):
            self._raise_infeasible(q)
        return self.lb.copy(), self.ub.copy()

    # --- main ----------------------------------------------------------------------------
    def _as_q(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != self._qshape:
            raise ResolverError(f"q must have shape {self._qshape}, got {q.shape}")
        return q

    def solve(
        self,
        q: np.ndarray,
        twist: np.ndarray,
        forward: bool = True,
        out: ResolverResult | None = None,
    ) -> ResolverResult:
        """Find the joint velocity that realizes a desired body twist.

        Parameters
        ----------
        q : numpy.ndarray
            Configuration, length nq. It must lie within the position limits (the
            integrator keeps it there); a little outside is recovered if one step can.
        twist : numpy.ndarray
            Desired body twist (v, w) of ``frame_id``, expressed in that frame, length 6.
        forward : bool
            If True (default), call ``robot.forward(q)`` first. Pass False when
            ``robot.forward(q)`` was already called at this same ``q`` this tick (it is
            then not checked).
        out : ResolverResult, optional
            Result to overwrite in place (e.g. from ``ResolverResult.empty(nv)``) instead
            of allocating new arrays; the lean choice for a 1 kHz loop.

        Returns
        -------
        ResolverResult
            New arrays unless ``out`` is given.

        Raises
        ------
        ResolverError
            If ``q`` or ``twist`` has the wrong shape or is not finite, or the solver fails.
        InfeasibleQPError
            If ``q`` is outside its position limits by more than one step can recover
            (``lb > ub``), or the solver reports infeasibility.
        """
        if type(q) is not np.ndarray or q.shape != self._qshape or q.dtype != np.float64:
            q = self._as_q(q)
        if type(twist) is not np.ndarray or twist.shape != (6,) or twist.dtype != np.float64:
            twist = np.asarray(twist, dtype=float)
            if twist.shape != (6,):
                raise ResolverError(f"twist must have shape (6,), got {twist.shape}")

        robot = self.robot
        if forward:
            robot.forward(q)
        J = robot.body_jacobian(self.frame_id)
        if not qp_setup(J, twist, q, self.lim, self.idx, self.weights, self.damping, self.k,
                        self.H, self.fb):
            self._raise_infeasible(q)
        try:
            x = self._solve_qp(self.lb, self.ub)
        except ResolverError:
            self._check_finite(q, twist)  # a clearer message if that is the cause
            raise
        qd, achieved = (self._qd, self._achieved) if out is None else (out.qd, out.achieved_twist)
        err, _ = qp_post(np.asarray(x, dtype=float), self.fb, J, twist, qd, achieved,
                         ACTIVE_TOLERANCE)
        if not math.isfinite(err):
            self._check_finite(q, twist)
            raise ResolverError(f"non-finite result: qd = {qd}")
        if out is None:
            return ResolverResult(qd.copy(), achieved.copy(), err, self.lb.copy(),
                                  self.ub.copy())
        out.lb[:], out.ub[:] = self.lb, self.ub
        out.twist_error = err
        out._al = out._au = None
        return out
