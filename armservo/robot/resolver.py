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
import pinocchio as pin

from armservo._jit import entry_point, kernel
from armservo.errors import ConfigError, InfeasibleQPError, ResolverError
from armservo.geometry.linalg3 import matvec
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
_ND, _F8, _S6 = np.ndarray, np.dtype(np.float64), (6,)
_joint_jacobians, _frame_jacobian, _LOCAL = (pin.computeJointJacobians, pin.getFrameJacobian,
                                             pin.LOCAL)


# The resolver's packed workspace ``P`` (nv + 13, nv): rows ``0 .. nv-1`` hold H, then
# f, lb, ub, then the limits k q_min, k q_max and v_max, the q index of each velocity's
# joint when it has position limits (else -1), then the tick's J (6 rows).
# ``wd`` (16): the weights W (6), damping, k = gain / dt, dt, the active tolerance, then
# the tick's desired twist (6).
# A result buffer ``R`` (3 nv + 8): qd, lb, ub, the achieved twist (6), the twist error
# and the number of active bounds.


@kernel
def normal_equations(J: np.ndarray, w: np.ndarray, twist: np.ndarray, damping: float,
                     H: np.ndarray, f: np.ndarray) -> None:
    """The cost ``|W (J qd - twist)|^2 + damping |qd|^2`` as ``qd^T H qd / 2 + f^T qd``
    (halved): ``H = J^T W^2 J + damping I`` and ``f = -J^T W^2 twist``, in place."""
    nv = J.shape[1]
    w2 = w * w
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
def qp_setup(J: np.ndarray, twist: np.ndarray, q: np.ndarray, wd: np.ndarray,
             P: np.ndarray) -> bool:
    """The QP of one tick into ``P`` (and the tick's ``J`` and ``twist`` kept for
    :func:`qp_post`).

    Returns whether the bounds are feasible (``lb <= ub``; False for NaN as well).
    """
    nv = J.shape[1]
    P[nv + 7:nv + 13] = J
    wd[10:16] = twist
    H, f, lb, ub = P[:nv], P[nv], P[nv + 1], P[nv + 2]
    k_q_min, k_q_max, v_max, q_index = P[nv + 3], P[nv + 4], P[nv + 5], P[nv + 6]
    k = wd[7]
    normal_equations(J, wd[:6], twist, wd[6], H, f)
    ok = True
    for a in range(nv):
        lb[a], ub[a] = -v_max[a], v_max[a]
        i = int(q_index[a])
        if i >= 0:
            lb[a] = max(lb[a], k_q_min[a] - k * q[i])  # lb = max(-v_max, k q_min - k q)
            ub[a] = min(ub[a], k_q_max[a] - k * q[i])  # ub = min(v_max, k q_max - k q)
        ok = ok and lb[a] <= ub[a]
    return ok


@kernel
def qp_post(x: np.ndarray, P: np.ndarray, wd: np.ndarray, R: np.ndarray) -> float:
    """After the solver, into ``R``: ``qd`` = ``x`` clipped into ``[lb, ub]`` (a tolerance
    never breaks a bound), the bounds, the achieved twist ``J qd``, the twist error
    ``|J qd - twist|`` (returned) and the number of bounds active within ``wd[9]``."""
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
    return R[3 * nv + 6]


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
    """Result of one :meth:`VelocityResolver.solve`: views of one buffer ``R``.

    Attributes
    ----------
    qd : numpy.ndarray
        Joint velocity, length nv, within ``[lb, ub]``.
    achieved_twist : numpy.ndarray
        ``J qd``, the body twist (v, w) it produces, length 6.
    twist_error : float
        ``|achieved_twist - desired twist|`` (unweighted).
    active_lower, active_upper : numpy.ndarray
        Boolean, length nv: ``qd`` within ``ACTIVE_TOLERANCE`` of ``lb`` / ``ub``.
    lb, ub : numpy.ndarray
        The velocity bounds of this tick, length nv.
    n_active : int
        The number of active bounds.
    """

    __slots__ = ("R", "qd", "lb", "ub", "achieved_twist")

    def __init__(self, R: np.ndarray) -> None:
        R = np.ascontiguousarray(R, dtype=float)
        if R.ndim != 1 or R.shape[0] < 8 or (R.shape[0] - 8) % 3:
            raise ResolverError(f"a result buffer has length 3 nv + 8, got shape {R.shape}")
        nv = (R.shape[0] - 8) // 3
        self.R = R
        self.qd, self.lb, self.ub = R[:nv], R[nv:2 * nv], R[2 * nv:3 * nv]
        self.achieved_twist = R[3 * nv:3 * nv + 6]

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
        return cls(np.zeros(3 * nv + 8))

    @property
    def twist_error(self) -> float:
        """``|J qd - twist|``."""
        return float(self.R[-2])

    @property
    def n_active(self) -> int:
        """The number of active bounds."""
        return int(self.R[-1])

    @property
    def active_lower(self) -> np.ndarray:
        """Boolean array: the lower bound is active (``qd <= lb + ACTIVE_TOLERANCE``)."""
        return self.qd <= self.lb + ACTIVE_TOLERANCE

    @property
    def active_upper(self) -> np.ndarray:
        """Boolean array: the upper bound is active (``qd >= ub - ACTIVE_TOLERANCE``)."""
        return self.qd >= self.ub - ACTIVE_TOLERANCE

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
        self._model, self._data = robot.model, robot.data
        # k = gain / dt; unbounded joints get k q_min = -inf, k q_max = +inf
        k = self.position_limit_gain / self.dt
        self.k = k
        bq, bv = robot.bounded_q_idx, robot.bounded_v_idx
        self.P = np.zeros((nv + 13, nv))  # H, f, lb, ub, k q_min, k q_max, v_max, q index, J
        self.H = self.P[:nv]
        self.f, self.lb, self.ub = self.P[nv], self.P[nv + 1], self.P[nv + 2]
        self.lim = self.P[nv + 3:nv + 6]
        self.lim[0], self.lim[1], self.lim[2] = -np.inf, np.inf, robot.v_max
        self.lim[0, bv] = k * robot.q_min[bq]
        self.lim[1, bv] = k * robot.q_max[bq]
        self.P[nv + 6] = -1.0
        self.P[nv + 6, bv] = bq
        self.wd = np.concatenate((w, [self.damping, k, self.dt, ACTIVE_TOLERANCE], np.zeros(6)))
        self._R = np.zeros(3 * nv + 8)
        self._plain_daqp = solver == "daqp" and not self.solver_options  # called inline
        # the kernels without numba's dispatch: solve() passes only these types
        J0, x0 = np.zeros((6, nv)), np.zeros(nv)
        any_layout = np.zeros(2 * max(6, robot.nq))[::2]  # q, twist: any strides
        self._setup = entry_point(qp_setup, J0, any_layout[:6], any_layout[:robot.nq],
                                  self.wd, self.P)
        self._post = entry_point(qp_post, x0, self.P, self.wd, self._R)
        self._hot = (robot.model, robot.data, self.frame_id, self._setup, self._post, self.wd,
                     self.P, self._R)

        if solver == "daqp":
            import daqp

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
        x, _, flag, _ = self._daqp(self.H, self.f, self.A0, ub, lb, self.sense,
                                   **self.solver_options)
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
        bad = np.flatnonzero(~(self.ub - self.lb >= 0.0))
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
        if not qp_setup(np.zeros((6, self.nv)), np.zeros(6), q, self.wd, self.P):
            self._raise_infeasible(q)
        return self.lb.copy(), self.ub.copy()

    # --- main ----------------------------------------------------------------------------
    def _coerce(self, q: np.ndarray, twist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = self._as_q(q)
        twist = np.asarray(twist, dtype=float)
        if twist.shape != _S6:
            raise ResolverError(f"twist must have shape (6,), got {twist.shape}")
        return q, twist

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
            If True (default), compute the joint Jacobians at ``q`` first
            (``pinocchio.computeJointJacobians``; the other frames' placements are not
            updated). Pass False when ``robot.forward(q)`` was already called at this same
            ``q`` this tick (it is then not checked).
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
        if (type(q) is not _ND or type(twist) is not _ND or q.dtype is not _F8
                or twist.dtype is not _F8 or q.shape != self._qshape or twist.shape != _S6):
            q, twist = self._coerce(q, twist)
        model, data, fid, setup, post, wd, P, R = self._hot
        if forward:
            _joint_jacobians(model, data, q)
        J = _frame_jacobian(model, data, fid, _LOCAL)
        if not setup(J, twist, q, wd, P):
            self._raise_infeasible(q)
        if self._plain_daqp:
            x, _, flag, _ = self._daqp(*self._daqp_args)
            if flag < 1:
                self._check_finite(q, twist)
                cls = InfeasibleQPError if flag == -1 else ResolverError
                raise cls(f"daqp failed with exit flag {flag}")
        else:
            try:
                x = self._solve_qp(self.lb, self.ub)
            except ResolverError:
                self._check_finite(q, twist)  # a clearer message if that is the cause
                raise
        if out is not None:
            R = out.R
        if not math.isfinite(post(x, P, wd, R)):
            self._check_finite(q, twist)
            raise ResolverError(f"non-finite result: qd = {R[:self.nv]}")
        return ResolverResult(R.copy()) if out is None else out
