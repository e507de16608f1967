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

Singularity robustness: the variable damping of :mod:`armservo.robot.singularity`,
added to H's diagonal on the ticks below its threshold.

The lean tick (the default daqp with no options, no constraint or stage added): the
frame's Jacobian from one ``pinocchio.computeFrameJacobian``, and the QP solved in closed
form (:func:`~armservo.robot.qp_kernels.qp_unconstrained`, a Cholesky factorization)
whenever that minimizer lies within the bounds, which is then the QP's solution; daqp
only when a bound binds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pinocchio as pin

from armservo._jit import entry_point
from armservo.errors import InvalidResolverInputError, ResolverError
from armservo.robot.command_state import RAMP_IN_S, CommandState
from armservo.robot.model import Robot
from armservo.robot.qp_kernels import (
    ACTIVE_TOLERANCE,
    DYN_ROWS,
    LEAN_REJECTED,
    LEAN_SET_UP,
    LEAN_SOLVED,
    OK,
    check_tick,
    normal_equations,
    qp_bounds,
    qp_lean,
    qp_post,
    qp_setup,
    qp_unconstrained,
    unconstrained_scratch,
)
from armservo.robot.qp_solvers import OSQP_DEFAULTS, QPSolvers, available_solvers, daqp_error
from armservo.robot.resolver_checks import TickChecks, check_parameters
from armservo.robot.resolver_result import ResolverResult
from armservo.robot.singularity import SINGULARITY_DAMPING, SINGULARITY_THRESHOLD

__all__ = ["ACTIVE_TOLERANCE", "OSQP_DEFAULTS", "SINGULARITY_DAMPING", "SINGULARITY_THRESHOLD",
           "InvalidResolverInputError", "ResolverResult", "VelocityResolver",
           "available_solvers", "normal_equations", "qp_post", "qp_setup"]

_ND, _F8, _S6 = np.ndarray, np.dtype(np.float64), (6,)
_ZERO6 = np.zeros(6)
_joint_jacobians, _frame_jacobian, _compute_frame_jacobian, _LOCAL = (
    pin.computeJointJacobians, pin.getFrameJacobian, pin.computeFrameJacobian, pin.LOCAL)


class VelocityResolver(QPSolvers, CommandState, TickChecks):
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
        :func:`available_solvers` (through ``qpsolvers.solve_qp``). When OSQP returns
        anything but "solved" twice (the second time from a cold start), or a
        ``qpsolvers`` solver finds no solution, daqp solves that tick's QP
        (``fallback_ticks`` counts them).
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
    singularity_threshold : float
        ``eps`` >= 0: below this smallest singular value of J (unweighted; the 6th for a
        redundant arm) the singularity damping of the module docstring is added; 0
        turns it off. Default ``SINGULARITY_THRESHOLD``.
    singularity_damping : float
        ``lambda_max`` >= 0, the damping at ``sigma_min = 0`` for twists the joints can
        follow along the singular direction (larger ones get ``|P W twist| / (2 v_bar)``).
        Default ``SINGULARITY_DAMPING`` (= the threshold: the singular direction's gain
        is then ``sigma_min / eps^2``).
    singularity_speed_bound : bool
        Whether ``lambda_max`` also grows with the twist's part along the singular
        direction, to ``|P W twist| / (2 v_bar)`` (``v_bar`` the smallest joint speed
        limit): what keeps a large twist along a singular direction from running away
        (default True; see the module docstring).
    dynamics_limits : bool
        Bound each tick's ``qd`` by the robot's joint acceleration and jerk limits
        (``robot.a_max``, ``robot.j_max``) around the previous command (:meth:`commit`),
        with the speed toward a position limit one the joint can stop from
        (:func:`~armservo.robot.command_limits.dynamics_bounds`). Default False (the
        dissertation's kinematic setting); ``armservo run`` turns it on.
    ramp_in : float
        With ``dynamics_limits``: s over which the desired twist is scaled in from 0
        (a smoothstep, :func:`~armservo.robot.command_limits.ramp_in`) after the start and
        after :meth:`reset_motion`; default ``RAMP_IN_S``. 0: none.
    closed_form : bool
        With the default daqp and no options: the lean tick of the module docstring
        (default True). False: every joint's Jacobian and daqp on every tick, bit for
        bit the solver's answer (the closed form agrees with it to about 1e-13 relative
        on 6 joints; on a redundant arm it is the more accurate of the two).

    Attributes
    ----------
    fallback_ticks : int
        Ticks on which the chosen solver (OSQP, or a ``qpsolvers`` one) gave no solution,
        after its retry, and daqp solved the QP instead.
    result_size : int
        Length of a result buffer ``R``, ``3 nv + 11`` (:meth:`ResolverResult.size`).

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
        singularity_threshold: float = SINGULARITY_THRESHOLD,
        singularity_damping: float = SINGULARITY_DAMPING,
        singularity_speed_bound: bool = True,
        closed_form: bool = True,
        dynamics_limits: bool = False,
        ramp_in: float = RAMP_IN_S,
    ) -> None:
        w = check_parameters(robot, frame_id, dt, solver, weights, damping, position_limit_gain,
                             singularity_threshold, singularity_damping,
                             singularity_speed_bound, closed_form, dynamics_limits, ramp_in)

        self.robot = robot
        self.frame_id = int(frame_id)
        self.dt = float(dt)
        self.solver = solver
        self.weights = w
        self.damping = float(damping)
        self.position_limit_gain = float(position_limit_gain)
        self.solver_options: dict[str, Any] = dict(solver_options or {})
        self.singularity_threshold = float(singularity_threshold)
        self.singularity_damping = float(singularity_damping)
        self.singularity_speed_bound = bool(singularity_speed_bound)

        nv = robot.nv
        self.nv = nv
        self._qshape = (robot.nq,)
        self._model, self._data = robot.model, robot.data
        # k = gain / dt; unbounded joints get k q_min = -inf, k q_max = +inf
        k = self.position_limit_gain / self.dt
        self.k = k
        bq, bv = robot.bounded_q_idx, robot.bounded_v_idx
        m = min(nv, 6)
        # H, f, lb, ub, k q_min, k q_max, v_max, q index, J, the singularity test's
        # scratch, the dynamics limits (a_max, j_max, previous qd and acceleration)
        self.P = np.zeros((nv + 13 + m + DYN_ROWS, nv))
        self.H = self.P[:nv]
        self.f, self.lb, self.ub = self.P[nv], self.P[nv + 1], self.P[nv + 2]
        self.lim = self.P[nv + 3:nv + 6]
        self.lim[0], self.lim[1], self.lim[2] = -np.inf, np.inf, robot.v_max
        self.lim[0, bv] = k * robot.q_min[bq]
        self.lim[1, bv] = k * robot.q_max[bq]
        self.P[nv + 6] = -1.0
        self.P[nv + 6, bv] = bq
        self._dyn = self.P[nv + 13 + m:]  # a_max, j_max (inf: off), qd_prev, acc_prev
        self._setup_dynamics(robot, dynamics_limits, ramp_in)
        v_bar = float(np.min(robot.v_max)) if nv else math.inf
        speed = 0.25 / v_bar ** 2 if singularity_speed_bound and 0 < v_bar < math.inf else 0.0
        self.wd = np.concatenate((w, [self.damping, k, self.dt, ACTIVE_TOLERANCE], np.zeros(6),
                                  [self.singularity_threshold ** 2,  # eps^2
                                   self.singularity_damping ** 2,  # lambda_max^2
                                   speed,  # 1 / (4 v_bar^2)
                                   0.0, 0.0, math.nan]))  # lambda^2, below, sigma_min
        self.result_size = ResolverResult.size(nv)
        self._R = np.zeros(self.result_size)
        self._plain_daqp = solver == "daqp" and not self.solver_options  # called inline
        # solve_qp tries the closed form first; solve() takes the lean tick (both kept
        # when a subclass turns _plain_daqp off to call its own solve_qp)
        self._closed_form = self._lean_tick = self._plain_daqp and bool(closed_form)
        # the closed form's scratch, and x's row in it (qp_unconstrained)
        self.C = unconstrained_scratch(nv)
        self._x_closed = self.C[min(nv, 6), :nv]
        # the kernels without numba's dispatch: solve() passes only these types
        J0, x0 = np.zeros((6, nv)), np.zeros(nv)
        any_layout = np.zeros(2 * max(6, robot.nq))[::2]  # q, twist: any strides
        self._setup = entry_point(qp_setup, J0, any_layout[:6], any_layout[:robot.nq],
                                  self.wd, self.P)
        self._post = entry_point(qp_post, x0, self.P, self.wd, self._R)
        self._check = entry_point(check_tick, any_layout[:robot.nq], any_layout[:6], self.wd,
                                  self.P)
        self._closed = entry_point(qp_unconstrained, self.P, self.wd, self.C)
        self._own_data = robot.model.createData()  # the lean tick's kinematics
        self._lean = entry_point(qp_lean, J0, any_layout[:6], any_layout[:robot.nq], self.wd,
                                 self.P, self.C, self._R)
        self._hot = (robot.model, robot.data, self.frame_id, self._setup, self._post, self.wd,
                     self.P, self._R, self._check)
        self._lean_hot = (robot.model, self._own_data, self.frame_id, self._lean, self.wd,
                          self.P, self.C, self._R)
        self._setup_solver(solver)

    def solve_qp(self, q: np.ndarray, twist: np.ndarray, lb: np.ndarray,
                 ub: np.ndarray) -> np.ndarray:
        """The tick's QP, set up in ``P`` by :func:`qp_setup` (``J`` at ``q``), solved (in
        closed form when no bound binds and the solver is the default daqp).

        The one place where a backend adds constraints or stages (collision avoidance,
        a secondary objective, another IK library): :meth:`solve` and the simulation
        loop both call it, and both clip its answer into ``[lb, ub]``
        (:func:`qp_post`) and integrate it through the same clamp.

        Parameters
        ----------
        q : numpy.ndarray
            Configuration of the tick (length nq); the joint Jacobians are computed there.
        twist : numpy.ndarray
            The desired body twist of the tick, length 6.
        lb, ub : numpy.ndarray
            The tick's velocity bounds, length nv.

        Returns
        -------
        numpy.ndarray
            ``qd`` before clipping, length nv.

        Raises
        ------
        ResolverError, InfeasibleQPError
            If no solver finds a solution.
        """
        if self._closed_form and self._closed(self.P, self.wd, self.C):  # no bound binds
            return self._x_closed.copy()
        return self._solve_qp(lb, ub)

    # --- bounds ------------------------------------------------------------------------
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
        InvalidResolverInputError
            If ``q`` is not nq finite numbers (nothing is written then).
        InfeasibleQPError
            If ``lb > ub`` somewhere: ``q`` is outside a position limit by more than one
            step can recover (joint names in the message).
        """
        q = self._as_q(q)
        if self._check(q, _ZERO6, self.wd, self.P) != OK:  # before writing anything
            self._reject(q, _ZERO6)
        if not qp_bounds(q, self.wd, self.P):  # the bounds only
            self._raise_infeasible(q)
        return self.lb.copy(), self.ub.copy()

    # --- main ----------------------------------------------------------------------------
    def _daqp_inline(self, q: np.ndarray, twist: np.ndarray) -> np.ndarray:
        x, _, flag, _ = self._daqp(*self._daqp_args)
        if flag < 1:
            self._check_finite(q, twist)
            raise daqp_error(flag, f"daqp failed with exit flag {flag}")
        return x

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
            If True (default), compute the kinematics at ``q`` first: on the lean tick
            (module docstring) the frame's Jacobian alone (``pinocchio.computeFrameJacobian``)
            in the resolver's own ``pinocchio.Data`` (``robot.data`` is not touched), else
            every joint's (``pinocchio.computeJointJacobians``) in ``robot.data``; no frame
            placement is updated. Pass False when ``robot.forward(q)`` was already
            called at this same ``q`` this tick (it is then not checked).
        out : ResolverResult, optional
            Result to overwrite in place (e.g. from ``ResolverResult.empty(nv)``) instead
            of allocating new arrays; the lean choice for a 1 kHz loop.

        Returns
        -------
        ResolverResult
            New arrays unless ``out`` is given.

        Raises
        ------
        InvalidResolverInputError
            (an ``InvalidRobotInputError`` and a ``ResolverError``) If ``q`` or ``twist``
            is not numbers, has the wrong shape, is not finite (or beyond
            ``MAX_MAGNITUDE``), or ``out`` is not a ``ResolverResult`` of nv joints. Checked
            before anything is touched: the robot's data, the solver's warm start and
            ``out`` stay as they were.
        ResolverError
            If the solver fails.
        InfeasibleQPError
            If ``q`` is outside its position limits by more than one step can recover
            (``lb > ub``), or the solver reports infeasibility.
        """
        if (type(q) is not _ND or type(twist) is not _ND or q.dtype is not _F8
                or twist.dtype is not _F8 or q.shape != self._qshape or twist.shape != _S6):
            q, twist = self._coerce(q, twist)
        if out is not None and (type(out) is not ResolverResult or out.nv != self.nv):
            self._check_out(out)
        if forward and self._lean_tick and self._plain_daqp:  # the lean tick, its hot path
            model, odata, fid, lean, wd, P, C, R = self._lean_hot
            if out is not None:
                R = out.R
            # FK and J in one call, in the resolver's own data; then one kernel
            s = lean(_compute_frame_jacobian(model, odata, q, fid, _LOCAL), twist, q, wd, P,
                     C, R)
            if s == 2:  # LEAN_SOLVED: no bound binds, the closed form post-stepped into R
                return out if out is not None else ResolverResult(R.copy())
            return self._lean_rest(s, q, twist, R, out)
        model, data, fid, setup, post, wd, P, R, check = self._hot
        if out is not None:
            R = out.R
        if self._lean_tick and self._plain_daqp:  # forward=False on the lean tick
            J = _frame_jacobian(model, data, fid, _LOCAL)
            s = self._lean(J, twist, q, wd, P, self.C, R)  # checked first
            if s == LEAN_SOLVED:
                return ResolverResult(R.copy()) if out is None else out
            return self._lean_rest(s, q, twist, R, out)
        else:
            if check(q, twist, wd, P) != OK:  # before touching the robot's data or a solver
                self._reject(q, twist)
            if forward:
                _joint_jacobians(model, data, q)
            J = _frame_jacobian(model, data, fid, _LOCAL)
            if not setup(J, twist, q, wd, P):
                self._raise_infeasible(q)
            if self._plain_daqp:
                x = self._daqp_inline(q, twist)
            else:
                try:
                    x = self.solve_qp(q, wd[10:16].copy(), self.lb, self.ub)  # ramped
                except ResolverError:
                    self._check_finite(q, twist)  # a clearer message if that is the cause
                    raise
        if not math.isfinite(post(x, P, wd, R)):
            self._check_finite(q, twist)
            raise ResolverError(f"non-finite result: qd = {R[:self.nv]}")
        return ResolverResult(R.copy()) if out is None else out

    def _lean_rest(self, s: int, q: np.ndarray, twist: np.ndarray, R: np.ndarray,
                   out: ResolverResult | None) -> ResolverResult:
        """The lean tick after :func:`qp_lean` did not solve it: the error, or daqp."""
        if s == LEAN_REJECTED:
            self._reject(q, twist)
        if s != LEAN_SET_UP:
            self._raise_infeasible(q)
        x = self._daqp_inline(q, twist)
        if not math.isfinite(self._post(x, self.P, self.wd, R)):
            self._check_finite(q, twist)
            raise ResolverError(f"non-finite result: qd = {R[:self.nv]}")
        return ResolverResult(R.copy()) if out is None else out
