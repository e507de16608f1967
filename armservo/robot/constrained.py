"""The pinocchio backend with obstacles and a null-space objective.

:class:`ConstrainedResolver` solves each tick in up to two stages, after
:class:`~armservo.robot.resolver.VelocityResolver` has set up the tick's QP:

1. **The twist.** The resolver's QP (``|W (J qd - twist)|^2 + damping |qd|^2`` within the
   velocity bounds) plus one velocity-damper row per pair closer than ``d_influence``
   (:meth:`CollisionModel.constraints`, after Faverjon and Tournassoud 1987), solved with
   daqp: ``daqp.solve(H, f, A, bupper, blower, sense)`` with ``bupper``/``blower`` of
   length ``nv + m``, whose first ``nv`` entries daqp reads as the simple bounds on qd
   and the last ``m`` as the rows ``-1e30 <= A qd <= b``; every ``sense`` is 0 (an
   inequality). Without rows on a tick, the resolver's own solver solves it
   unchanged. With rows, daqp solves it whatever ``solver`` was chosen.
2. **The secondary objective** (arms with more than 6 joints: the twist has rank 6, so
   only then is anything left over): the closest ``qd`` to ``qd_ref``
   (:meth:`SecondaryObjective.reference`) among those with the same achieved twist::

       minimize |qd - qd_ref|^2   s.t.  J qd = J qd1,  lb <= qd <= ub,  A qd <= max(b, A qd1)

   ``qd1`` being stage 1's answer (clipped into the bounds). The equality is not given to
   the solver: ``qd = qd1 + N z`` with ``N`` an orthonormal basis of the null space of J
   (the last ``nv - 6`` columns of a Householder QR of ``J^T``, so ``J N = 0`` to
   rounding, also when J is singular: then only ``nv - 6`` of its null directions are
   used). For one null direction (7 joints) ``z`` is the unconstrained optimum
   ``-N^T (qd1 - qd_ref)`` clipped into the interval the rows allow; for more, daqp
   solves it (every row general, sense 0) and the step is scaled back into the rows if a
   solver tolerance left it outside. ``z = 0`` is always feasible (the relaxed collision
   bound ``max(b, A qd1)`` keeps stage 1's answer feasible), so the achieved twist is
   stage 1's to about 1e-15 (``|J N| |z|``), and no collision row is made worse.
   H = ``N^T N`` = I needs no damping. A failure (non-finite, daqp's exit flag < 1)
   keeps stage 1's answer and is counted.

Infeasibility. While every pair is at least ``d_min`` apart ``qd = 0`` satisfies every
row (``b >= 0``) and the bounds (q is within its limits), so stage 1 is feasible. It can
only become infeasible below ``d_min`` (linearization error, a run that starts there),
where a row asks the pair to move apart (at most ``RECOVERY_SPEED``, 5 cm/s) and the
bounds or another row may not allow it: a link whose distance hardly any joint changes
(the UR5's shoulder, 8 mm from ``arm-obstacle``'s pole: only the pan joint moves it
relative to the pole, by little). Those rows
are then relaxed to ``b = 0``, "no closer" (mink's rule below its minimum distance), which
``qd = 0`` satisfies, and daqp solves again: the tick is counted in ``relaxed_ticks`` and
the deepest pair kept in ``last_relaxed_pair``. Should daqp still fail (numerical trouble;
not seen), a slack per row (``s >= 0``, ``A qd - s <= b``, ``1e6 |s|^2`` added to the cost,
H's scale) makes it feasible whatever (``slack_ticks``); only if that fails too is
:class:`~armservo.errors.InfeasibleQPError` raised, naming the pairs. (daqp's own soft
constraints, sense 8, cycled, exit flag -2, on a hand 1.5 cm deep in a block, and shift
a feasible answer by ~1e-6: not used.) A least-squares relaxation of the push-out itself
(the slacks first) was tried and rejected: on that UR5 run it spun the pan joint on every
tick to win micrometres of distance, 173 px of largest image error (168 px with the
push-out capped at 1 cm/s) against 47 px.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from armservo._jit import preload
from armservo.errors import InfeasibleQPError, ResolverError
from armservo.robot.collision import CollisionModel
from armservo.robot.model import Robot
from armservo.robot.null_space import DAQP_INF, null_basis, null_space_step, stage2_line
from armservo.robot.obstacles import Scene
from armservo.robot.redundancy import TASK_RANK, SecondaryObjective
from armservo.robot.resolver import VelocityResolver

__all__ = ["TASK_RANK", "ConstrainedResolver", "null_basis", "null_space_step",
           "stage2_line"]

# the weight of the slacks of infeasible collision rows, relative to the task's
SLACK_WEIGHT = 1e6
# a collision row counts as active when A qd is within this of b (m/s)
ROW_ACTIVE_TOLERANCE = 1e-9


class ConstrainedResolver(VelocityResolver):
    """:class:`VelocityResolver` with collision avoidance and a null-space objective (the
    module docstring).

    Parameters
    ----------
    robot : Robot
    frame_id : int
        The controlled frame.
    dt : float
        Control period, s.
    solver : str
        The resolver's QP solver for ticks without collision rows (with rows: daqp).
    scene : Scene, optional
        Obstacles and collision settings. With ``settings.enabled = False`` distances are
        measured and reported but nothing is constrained.
    secondary : SecondaryObjective, optional
        The null-space objective; used on arms with more than 6 joints.
    **kwargs
        To :class:`VelocityResolver`.

    Attributes
    ----------
    collision : CollisionModel or None
        The scene's pairs (None without a scene).
    hierarchical : bool
        Whether stage 2 runs (an active objective and nv > 6).
    last_min_distance : float
        The smallest pair distance at the last tick, m (inf without a scene).
    last_rows : int
        Collision rows of the last tick.
    last_relaxed_pair : tuple of str or None
        The deepest pair (the most negative bound) of the last relaxed tick.
    last_constraints : tuple of numpy.ndarray or None
        ``(A, b)``, the collision rows of the last tick (None without).
    last_qd1 : numpy.ndarray or None
        Stage 1's answer (clipped into the bounds) of the last tick that ran stage 2.
    """

    backend = "pinocchio"

    def __init__(self, robot: Robot, frame_id: int, dt: float, solver: str = "daqp", *,
                 scene: Scene | None = None, secondary: SecondaryObjective | None = None,
                 **kwargs: Any) -> None:
        super().__init__(robot, frame_id, dt, solver, **kwargs)
        self._plain_daqp = False  # the loop calls solve_qp
        import daqp

        self._daqp_rows = daqp.solve
        self._rows_options = dict(self.solver_options) if solver == "daqp" else {}
        self.scene = scene
        self.secondary = secondary
        self.collision = CollisionModel(robot, scene) if scene is not None else None
        self.constrain = bool(scene is not None and scene.settings.enabled
                              and self.collision.n_pairs)
        self.hierarchical = bool(secondary is not None and secondary.active
                                 and robot.nv > TASK_RANK)
        self._q_target = secondary.target(robot) if self.hierarchical else None
        nv = self.nv
        self._J = self.P[nv + 7:nv + 13]  # the tick's J (qp_setup)
        self._no_rows = (np.zeros((0, nv)), np.zeros(0))
        self._Nt = np.zeros((max(nv - TASK_RANK, 1), nv))
        self._qd1 = np.zeros(nv)
        if self.hierarchical:  # compiled now, not at a first tick on a robot's clock
            A, b = self._no_rows
            if nv == TASK_RANK + 1:
                preload(stage2_line, self._J, self._qd1, self._qd1, self._qd1, self._qd1, A,
                        b, self._Nt, self._qd1, self._qd1)
            else:
                preload(null_basis, self._J, np.zeros((nv - TASK_RANK, nv)))
        self.last_min_distance = math.inf
        self.last_rows = 0
        self.last_relaxed_pair: tuple[str, str] | None = None
        self.last_constraints: tuple[np.ndarray, np.ndarray] | None = None
        self.last_qd1: np.ndarray | None = None
        self.reset_statistics()

    def reset_statistics(self) -> None:
        """Zero the counters of :meth:`report`."""
        self.ticks = 0
        self.solve_s = 0.0
        self.collision_near_ticks = 0
        self.collision_active_ticks = 0
        self.max_rows = 0
        self.relaxed_ticks = 0
        self.slack_ticks = 0
        self.stage2_ticks = 0
        self.stage2_failures = 0
        self.min_distance = math.inf
        self.min_distance_pair: tuple[str, str] | None = None

    # --- stage 1 ---------------------------------------------------------------------
    def _solve_rows(self, A: np.ndarray, b: np.ndarray, lb: np.ndarray,
                    ub: np.ndarray) -> np.ndarray:
        """The tick's QP with the rows ``A qd <= b``; with slacks if infeasible."""
        nv, m = self.nv, A.shape[0]
        bu = np.concatenate((ub, b))
        bl = np.concatenate((lb, np.full(m, -DAQP_INF)))
        sense = np.zeros(nv + m, dtype=np.int32)
        x, _, flag, _ = self._daqp_rows(self.H, self.f, A, bu, bl, sense, **self._rows_options)
        if flag == -1:  # infeasible: rows below d_min ask more than the bounds allow
            self.relaxed_ticks += 1
            names = [self.collision.pair_names[k] for k in self.collision.last_active]
            self.last_relaxed_pair = names[int(np.argmin(b))]
            b0 = np.maximum(b, 0.0)  # those pairs only may not come closer
            bu[nv:] = b0
            x, _, flag, _ = self._daqp_rows(self.H, self.f, A, bu, bl, sense,
                                            **self._rows_options)
            if flag < 1:  # qd = 0 is feasible: not expected but for numerical trouble
                x, flag = self._solve_slack(A, b0, lb, ub)
                self.slack_ticks += 1
            if flag < 1:
                raise InfeasibleQPError(
                    f"collision constraints infeasible, also relaxed (daqp exit flag"
                    f" {flag}), for the pairs {names} at distances"
                    f" {[round(float(d), 6) for d in self._row_d(m)]} m")
            b = b0
        elif flag < 1:
            raise ResolverError(f"daqp failed with exit flag {flag} ({m} collision rows)")
        if np.any(A @ x >= b - ROW_ACTIVE_TOLERANCE):
            self.collision_active_ticks += 1
        return x

    def _solve_slack(self, A: np.ndarray, b: np.ndarray, lb: np.ndarray,
                     ub: np.ndarray) -> tuple[np.ndarray, int]:
        """The QP with a slack ``s >= 0`` per row, ``A qd - s <= b``, and ``w |s|^2`` added
        to the cost (``w = SLACK_WEIGHT max(1, max H_ii)``): always feasible. Returns qd
        and daqp's exit flag."""
        nv, m = self.nv, A.shape[0]
        w = SLACK_WEIGHT * max(1.0, float(self.H.diagonal().max()))
        H = np.zeros((nv + m, nv + m))
        H[:nv, :nv] = self.H
        H[nv:, nv:] = np.diag(np.full(m, w))
        f = np.concatenate((self.f, np.zeros(m)))
        G = np.hstack((A, -np.eye(m)))
        bu = np.concatenate((ub, np.full(m, DAQP_INF), b))
        bl = np.concatenate((lb, np.zeros(m), np.full(m, -DAQP_INF)))
        x, _, flag, _ = self._daqp_rows(H, f, G, bu, bl, np.zeros(nv + 2 * m, dtype=np.int32),
                                        **self._rows_options)
        return x[:nv], flag

    def _row_d(self, m: int) -> np.ndarray:
        return self.collision._Wit[:m, 0]

    # --- the tick --------------------------------------------------------------------
    def solve_qp(self, q: np.ndarray, twist: np.ndarray, lb: np.ndarray,
                 ub: np.ndarray) -> np.ndarray:
        """Stage 1 with the collision rows, then stage 2 (the module docstring); the
        arguments and the answer of :meth:`VelocityResolver.solve_qp`.

        Raises
        ------
        InfeasibleQPError
            The QP with slacks failed too (not expected: see the module docstring).
        ResolverError
            A solver failed.
        """
        t0 = time.perf_counter()
        self.ticks += 1
        A = b = None
        col = self.collision
        if col is not None:
            if self.constrain:
                A, b = col.constraints(q, self.dt)
            else:
                col.current_min_distance()
            d = col.last_min_distance
            self.last_min_distance = d
            if d < self.min_distance:
                self.min_distance, self.min_distance_pair = d, col.last_closest
        m = 0 if A is None else A.shape[0]
        self.last_rows = m
        self.last_constraints = None if A is None else (A, b)
        if m:
            self.collision_near_ticks += 1
            self.max_rows = max(self.max_rows, m)
            x = self._solve_rows(A, b, lb, ub)
        else:
            x = super().solve_qp(q, twist, lb, ub)
        if self.hierarchical:
            x = self._stage2(q, x, lb, ub, A, b)
        self.solve_s += time.perf_counter() - t0
        return x

    def _stage2(self, q: np.ndarray, x: np.ndarray, lb: np.ndarray, ub: np.ndarray,
                A: np.ndarray | None, b: np.ndarray | None) -> np.ndarray:
        self.stage2_ticks += 1
        ref = self.secondary.reference(self.robot, q, self._q_target)
        if A is None:
            A, b = self._no_rows
        try:
            if self.nv == TASK_RANK + 1:  # one null direction: the fused kernel
                qd1, qd2 = self._qd1, np.empty(self.nv)
                stage2_line(self._J, np.ascontiguousarray(x, dtype=float), ref,
                            np.ascontiguousarray(lb), np.ascontiguousarray(ub), A, b,
                            self._Nt, qd1, qd2)
                self.last_qd1 = qd1.copy()
            else:
                qd1 = self.last_qd1 = np.minimum(np.maximum(x, lb), ub)
                upper = np.maximum(b - A @ qd1, 0.0)
                qd2 = null_space_step(self._J, qd1, ref, lb, ub, A, upper,
                                      solve=self._daqp_rows)
        except (ValueError, np.linalg.LinAlgError):
            qd2 = None
        if qd2 is None or not np.all(np.isfinite(qd2)):
            self.stage2_failures += 1
            return x
        return qd2

    # --- statistics ------------------------------------------------------------------
    def report(self) -> dict[str, Any]:
        """Statistics of the ticks solved so far, for the run summary.

        Returns
        -------
        dict
            ``backend``; ``ticks``; ``solve_us_mean`` (this method's tick: distances,
            rows, both stages); ``collision_pairs``; ``collision_near_ticks`` (ticks with
            collision rows: a pair within ``d_influence``); ``collision_active_ticks``
            (a row binding); ``max_rows``; ``relaxed_ticks`` (rows below ``d_min`` relaxed to "no
            closer"); ``slack_ticks`` (then given slacks);
            ``min_distance`` (m, the smallest pair distance seen, None without pairs) and
            ``closest_pair``; ``excluded_pairs`` (left out for their distance at home);
            ``secondary`` (the objective's kind, None without stage 2);
            ``stage2_ticks``, ``stage2_failures`` (stage 1's answer kept).
        """
        n = self.ticks
        col = self.collision
        return {
            "backend": self.backend,
            "ticks": n,
            "solve_us_mean": 1e6 * self.solve_s / n if n else None,
            "collision_pairs": col.n_pairs if col is not None else 0,
            "collision_enabled": self.constrain,
            "collision_near_ticks": self.collision_near_ticks,
            "collision_active_ticks": self.collision_active_ticks,
            "max_rows": self.max_rows,
            "relaxed_ticks": self.relaxed_ticks,
            "slack_ticks": self.slack_ticks,
            "min_distance": self.min_distance if math.isfinite(self.min_distance) else None,
            "closest_pair": list(self.min_distance_pair) if self.min_distance_pair else None,
            "excluded_pairs": [[a, b] for a, b, _ in col.excluded_at_home] if col else [],
            "secondary": self.secondary.kind if self.hierarchical else None,
            "stage2_ticks": self.stage2_ticks,
            "stage2_failures": self.stage2_failures,
        }
