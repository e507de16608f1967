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
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pinocchio as pin

from armservo._jit import entry_point, kernel
from armservo.errors import ConfigError, InfeasibleQPError, InvalidRobotInputError, ResolverError
from armservo.geometry.linalg3 import matvec
from armservo.robot.inputs import MAX_MAGNITUDE, check_vector
from armservo.robot.model import Robot
from armservo.robot.singularity import (
    SINGULARITY_DAMPING,
    SINGULARITY_THRESHOLD,
    WD_SIZE,
    above_threshold,
    singularity_damping,
)

__all__ = ["ACTIVE_TOLERANCE", "SINGULARITY_DAMPING", "SINGULARITY_THRESHOLD",
           "InvalidResolverInputError", "ResolverResult", "VelocityResolver",
           "available_solvers"]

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
_ZERO6 = np.zeros(6)
_joint_jacobians, _frame_jacobian, _LOCAL = (pin.computeJointJacobians, pin.getFrameJacobian,
                                             pin.LOCAL)


# The resolver's packed workspace ``P`` (nv + 13 + m, nv), m = min(nv, 6): rows
# ``0 .. nv-1`` hold H, then f, lb, ub, then the limits k q_min, k q_max and v_max, the q
# index of each velocity's joint when it has position limits (else -1), then the tick's
# J (6 rows), then m rows of scratch for the singularity test (m x m used; a P of
# nv + 13 rows still works: the kernel then allocates the scratch).
# ``wd`` (22): the weights W (6), damping, k = gain / dt, dt, the active tolerance, then
# the tick's desired twist (6) [10:16]; the singularity damping's parameters eps^2 [16],
# lambda_max^2 [17], 1 / (4 v_bar^2) [18] (0: no speed term); what it did this tick:
# the damping added lambda^2 [19], 1 if sigma_min < eps [20], sigma_min [21] (NaN when not
# computed). A wd of 16 (the layout before) means no singularity damping.
# A result buffer ``R`` (3 nv + 11): qd, lb, ub, the achieved twist (6), the twist error,
# the number of active bounds [3 nv + 7], then wd[19:22]: the singularity damping added,
# the below-threshold flag and sigma_min [3 nv + 8 : 3 nv + 11]. A buffer of 3 nv + 8
# (the layout before) is still filled up to the number of active bounds.
_WD_OUT = 19  # wd[19:22]: what the singularity damping did this tick
R_EXTRA = 11  # R has 3 nv + R_EXTRA slots


class InvalidResolverInputError(InvalidRobotInputError, ResolverError):
    """A q, twist or ``out`` given to :meth:`VelocityResolver.solve` or
    :meth:`VelocityResolver.bounds` that is not a finite array of the right shape (or
    a ``ResolverResult`` of the right size). Both an
    :class:`~armservo.errors.InvalidRobotInputError` (a ``ValueError``) and a
    :class:`~armservo.errors.ResolverError`, as these were before."""


# check_tick's codes
_OK, _BAD_Q, _BAD_TWIST, _INFEASIBLE = 0, 1, 2, 3


@kernel
def check_tick(q: np.ndarray, twist: np.ndarray, wd: np.ndarray, P: np.ndarray) -> int:
    """Whether a tick can be set up, writing nothing: 1 if ``q`` is not finite (or
    beyond ``MAX_MAGNITUDE``), 2 the same for ``twist``, 3 if the bounds of
    :func:`qp_setup` would be infeasible (``lb > ub``, the same arithmetic), else 0."""
    for i in range(q.shape[0]):
        if not -MAX_MAGNITUDE <= q[i] <= MAX_MAGNITUDE:  # NaN too
            return _BAD_Q
    for r in range(6):
        if not -MAX_MAGNITUDE <= twist[r] <= MAX_MAGNITUDE:
            return _BAD_TWIST
    nv = P.shape[1]
    k_q_min, k_q_max, v_max, q_index = P[nv + 3], P[nv + 4], P[nv + 5], P[nv + 6]
    k = wd[7]
    for a in range(nv):
        i = int(q_index[a])
        if i >= 0:
            lb = max(-v_max[a], k_q_min[a] - k * q[i])
            ub = min(v_max[a], k_q_max[a] - k * q[i])
            if not lb <= ub:
                return _INFEASIBLE
    return _OK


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
def qp_setup(J: np.ndarray, twist: np.ndarray, q: np.ndarray, wd: np.ndarray,
             P: np.ndarray) -> bool:
    """The QP of one tick into ``P`` (and the tick's ``J`` and ``twist`` kept for
    :func:`qp_post`), with the singularity damping of :func:`singularity_damping` added
    to H's diagonal when ``wd`` has its slots and the tick is below the threshold
    (:func:`above_threshold`).

    Returns whether the bounds are feasible (``lb <= ub``; False for NaN as well).
    """
    nv = J.shape[1]
    P[nv + 7:nv + 13] = J
    wd[10:16] = twist
    H, f, lb, ub = P[:nv], P[nv], P[nv + 1], P[nv + 2]
    k_q_min, k_q_max, v_max, q_index = P[nv + 3], P[nv + 4], P[nv + 5], P[nv + 6]
    k = wd[7]
    normal_equations(J, wd[:6], twist, wd[6], H, f)
    if wd.shape[0] >= WD_SIZE:  # the singularity damping (absent from a wd of 16)
        wd[_WD_OUT], wd[_WD_OUT + 1], wd[_WD_OUT + 2] = 0.0, 0.0, math.nan
        m = min(nv, 6)
        G = P[nv + 13:nv + 13 + m] if P.shape[0] >= nv + 13 + m else np.empty((m, nv))
        if not above_threshold(J, wd, H, G):
            lam2 = singularity_damping(J, twist, wd)
            for a in range(nv):
                H[a, a] += lam2  # H = J^T W^2 J + (damping + lambda^2) I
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
    ``|J qd - twist|`` (returned), the number of bounds active within ``wd[9]``, then
    (when ``R`` has the slots) the singularity damping of the tick, its flag and
    ``sigma_min`` from ``wd[19:22]``."""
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
    if R.shape[0] >= 3 * nv + R_EXTRA:
        if wd.shape[0] >= WD_SIZE:
            R[3 * nv + 8:3 * nv + 11] = wd[_WD_OUT:_WD_OUT + 3]
        else:
            R[3 * nv + 8], R[3 * nv + 9], R[3 * nv + 10] = 0.0, 0.0, math.nan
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

    ``R`` (3 nv + 11, see :meth:`size`): qd, lb, ub, the achieved twist (6), the twist
    error, the number of active bounds, the singularity damping added, 1 if the tick was
    below the singularity threshold (else 0), ``sigma_min(J)`` (NaN when not computed).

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
    singularity_damping : float
        ``lambda^2`` added to the damping on this tick (0 away from singularities).
    below_threshold : bool
        ``sigma_min(J) < eps`` on this tick (the singularity damping was computed).
    sigma_min : float
        ``sigma_min(J)`` when below the threshold, else NaN (not computed). The square
        root of an eigenvalue of ``J J^T``: about 1e-8 absolute at best (1e-8 where J is
        exactly singular).
    """

    __slots__ = ("R", "nv", "qd", "lb", "ub", "achieved_twist")

    def __init__(self, R: np.ndarray) -> None:
        # nv from the length: a buffer of the layout before (3 nv + 8 = 3 (nv - 1) + 11)
        # would read as nv - 1 joints; only the resolver's own buffers come here
        R = np.ascontiguousarray(R, dtype=float)
        if R.ndim != 1 or R.shape[0] < R_EXTRA or (R.shape[0] - R_EXTRA) % 3:
            raise ResolverError(
                f"a result buffer has length 3 nv + {R_EXTRA}, got shape {R.shape}")
        nv = (R.shape[0] - R_EXTRA) // 3
        self.R, self.nv = R, nv
        self.qd, self.lb, self.ub = R[:nv], R[nv:2 * nv], R[2 * nv:3 * nv]
        self.achieved_twist = R[3 * nv:3 * nv + 6]

    @staticmethod
    def size(nv: int) -> int:
        """The length of a result buffer: ``3 nv + 11``.

        Parameters
        ----------
        nv : int
            Number of joint velocities.

        Returns
        -------
        int
        """
        return 3 * int(nv) + R_EXTRA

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
        R = np.zeros(cls.size(nv))
        R[-1] = np.nan  # sigma_min not computed
        return cls(R)

    @property
    def twist_error(self) -> float:
        """``|J qd - twist|``."""
        return float(self.R[3 * self.nv + 6])

    @property
    def n_active(self) -> int:
        """The number of active bounds."""
        return int(self.R[3 * self.nv + 7])

    @property
    def singularity_damping(self) -> float:
        """``lambda^2`` added to the damping on this tick (0 unless below the threshold)."""
        return float(self.R[3 * self.nv + 8])

    @property
    def below_threshold(self) -> bool:
        """Whether ``sigma_min(J) < eps`` on this tick."""
        return bool(self.R[3 * self.nv + 9])

    @property
    def sigma_min(self) -> float:
        """``sigma_min(J)`` (the 6th singular value for more than 6 joints) when below the
        threshold; NaN when it was not computed (above it)."""
        return float(self.R[3 * self.nv + 10])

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
            f" active_lower={self.active_lower!r}, active_upper={self.active_upper!r},"
            f" singularity_damping={self.singularity_damping:.3g})"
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
        for name, x in (("singularity_threshold", singularity_threshold),
                        ("singularity_damping", singularity_damping)):
            if (isinstance(x, bool) or not isinstance(x, int | float | np.floating | np.integer)
                    or not (math.isfinite(x) and x >= 0)):
                raise ConfigError(f"{name} must be a finite number >= 0, got {x!r}")
        if not isinstance(singularity_speed_bound, bool | np.bool_):
            raise ConfigError(
                f"singularity_speed_bound must be True or False, got {singularity_speed_bound!r}")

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
        self.fallback_ticks = 0

        nv = robot.nv
        self.nv = nv
        self._qshape = (robot.nq,)
        self._model, self._data = robot.model, robot.data
        # k = gain / dt; unbounded joints get k q_min = -inf, k q_max = +inf
        k = self.position_limit_gain / self.dt
        self.k = k
        bq, bv = robot.bounded_q_idx, robot.bounded_v_idx
        m = min(nv, 6)
        # H, f, lb, ub, k q_min, k q_max, v_max, q index, J, the singularity test's scratch
        self.P = np.zeros((nv + 13 + m, nv))
        self.H = self.P[:nv]
        self.f, self.lb, self.ub = self.P[nv], self.P[nv + 1], self.P[nv + 2]
        self.lim = self.P[nv + 3:nv + 6]
        self.lim[0], self.lim[1], self.lim[2] = -np.inf, np.inf, robot.v_max
        self.lim[0, bv] = k * robot.q_min[bq]
        self.lim[1, bv] = k * robot.q_max[bq]
        self.P[nv + 6] = -1.0
        self.P[nv + 6, bv] = bq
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
        # the kernels without numba's dispatch: solve() passes only these types
        J0, x0 = np.zeros((6, nv)), np.zeros(nv)
        any_layout = np.zeros(2 * max(6, robot.nq))[::2]  # q, twist: any strides
        self._setup = entry_point(qp_setup, J0, any_layout[:6], any_layout[:robot.nq],
                                  self.wd, self.P)
        self._post = entry_point(qp_post, x0, self.P, self.wd, self._R)
        self._check = entry_point(check_tick, any_layout[:robot.nq], any_layout[:6], self.wd,
                                  self.P)
        self._hot = (robot.model, robot.data, self.frame_id, self._setup, self._post, self.wd,
                     self.P, self._R, self._check)

        import daqp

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
        # anything else (inaccurate, infeasible, maximum iterations, ...): retry, then daqp
        self._osqp_solved = osqp.SolverStatus.OSQP_SOLVED

    def _solve_daqp(self, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
        x, _, flag, _ = self._daqp(self.H, self.f, self.A0, ub, lb, self.sense,
                                   **self.solver_options)
        if flag < 1:
            cls = InfeasibleQPError if flag == -1 else ResolverError
            raise cls(f"daqp failed with exit flag {flag}")
        return x

    def _fallback(self, lb: np.ndarray, ub: np.ndarray, why: str) -> np.ndarray:
        """daqp on this tick's QP after ``why`` (the other solver's failure); counted in
        ``fallback_ticks``. Raises InfeasibleQPError if daqp finds the QP infeasible too,
        ResolverError if it fails otherwise."""
        A0, sense = self._fallback_args
        x, _, flag, _ = self._fallback_daqp(self.H, self.f, A0, ub, lb, sense)
        if flag < 1:
            cls = InfeasibleQPError if flag == -1 else ResolverError
            raise cls(f"{why}; the daqp fallback failed too (exit flag {flag})")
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

    def solve_qp(self, q: np.ndarray, twist: np.ndarray, lb: np.ndarray,
                 ub: np.ndarray) -> np.ndarray:
        """The tick's QP, set up in ``P`` by :func:`qp_setup` (``J`` at ``q``), solved.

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
        return self._solve_qp(lb, ub)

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
        # the bounds of qp_setup, recomputed (check_tick refuses before writing them)
        nv, k = self.nv, self.k
        k_min, k_max, v_max, idx = self.P[nv + 3], self.P[nv + 4], self.P[nv + 5], \
            self.P[nv + 6].astype(int)
        qi = np.where(idx >= 0, np.asarray(q, dtype=float)[np.maximum(idx, 0)], 0.0)
        lb = np.where(idx >= 0, np.maximum(-v_max, k_min - k * qi), -v_max)
        ub = np.where(idx >= 0, np.minimum(v_max, k_max - k * qi), v_max)
        bad = np.flatnonzero(~(ub - lb >= 0.0))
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
        InvalidResolverInputError
            If ``q`` is not nq finite numbers (nothing is written then).
        InfeasibleQPError
            If ``lb > ub`` somewhere: ``q`` is outside a position limit by more than one
            step can recover (joint names in the message).
        """
        q = self._as_q(q)
        if self._check(q, _ZERO6, self.wd, self.P) != _OK:  # before writing anything
            self._reject(q, _ZERO6)
        # the first 16 slots of wd: the bounds only, no singularity test on the zero J
        if not qp_setup(np.zeros((6, self.nv)), np.zeros(6), q, self.wd[:16], self.P):
            self._raise_infeasible(q)
        return self.lb.copy(), self.ub.copy()

    # --- main ----------------------------------------------------------------------------
    def _coerce(self, q: np.ndarray, twist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._as_q(q), check_vector(twist, 6, "twist", InvalidResolverInputError)

    def _as_q(self, q: np.ndarray) -> np.ndarray:
        return check_vector(q, self._qshape[0], "q", InvalidResolverInputError)

    def _reject(self, q: np.ndarray, twist: np.ndarray) -> None:
        """Raise the error of a tick :func:`check_tick` refused."""
        self._as_q(q)  # not finite
        check_vector(twist, 6, "twist", InvalidResolverInputError)
        self._raise_infeasible(q)

    def _check_out(self, out: object) -> None:
        if type(out) is not ResolverResult or out.nv != self.nv:
            raise InvalidResolverInputError(
                f"out must be a ResolverResult of {self.nv} joints (ResolverResult.empty("
                f"{self.nv})), got {type(out).__name__}")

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
        model, data, fid, setup, post, wd, P, R, check = self._hot
        if out is not None and (type(out) is not ResolverResult or out.nv != self.nv):
            self._check_out(out)
        if check(q, twist, wd, P) != _OK:  # before touching the robot's data or a solver
            self._reject(q, twist)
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
                x = self.solve_qp(q, twist, self.lb, self.ub)
            except ResolverError:
                self._check_finite(q, twist)  # a clearer message if that is the cause
                raise
        if out is not None:
            R = out.R
        if not math.isfinite(post(x, P, wd, R)):
            self._check_finite(q, twist)
            raise ResolverError(f"non-finite result: qd = {R[:self.nv]}")
        return ResolverResult(R.copy()) if out is None else out
