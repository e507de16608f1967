"""The checks of the velocity resolver and their typed errors: of its parameters
(:func:`check_parameters`, a ``ConfigError``) and of a tick's inputs
(:class:`TickChecks`: the error of a tick the kernels refused).

:class:`TickChecks` is a part of :class:`~armservo.robot.resolver.VelocityResolver`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from armservo.errors import (
    ConfigError,
    InfeasibleQPError,
    InvalidResolverInputError,
    ResolverError,
)
from armservo.robot.inputs import check_vector
from armservo.robot.model import Robot
from armservo.robot.qp_kernels import qp_bounds
from armservo.robot.qp_solvers import available_solvers
from armservo.robot.resolver_result import ResolverResult

__all__ = ["TickChecks", "check_parameters"]


def check_parameters(robot: Robot, frame_id: int, dt: float, solver: str,
                     weights: Sequence[float] | np.ndarray | None, damping: float,
                     position_limit_gain: float, singularity_threshold: float,
                     singularity_damping: float, singularity_speed_bound: bool,
                     closed_form: bool, dynamics_limits: bool, ramp_in: float) -> np.ndarray:
    """Check the parameters of :class:`~armservo.robot.resolver.VelocityResolver`; return
    the weights W (6).

    Raises
    ------
    ConfigError
        On an unknown solver or an invalid parameter.
    """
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
    if not isinstance(closed_form, bool | np.bool_):
        raise ConfigError(f"closed_form must be True or False, got {closed_form!r}")
    if not isinstance(dynamics_limits, bool | np.bool_):
        raise ConfigError(f"dynamics_limits must be True or False, got {dynamics_limits!r}")
    if isinstance(ramp_in, bool) or not isinstance(ramp_in, int | float) \
            or not (math.isfinite(ramp_in) and ramp_in >= 0):
        raise ConfigError(f"ramp_in must be a finite number of seconds >= 0, got "
                          f"{ramp_in!r}")
    return w


class TickChecks:
    """The checks of a tick's inputs and the typed errors of a tick the kernels refused."""

    @staticmethod
    def _check_finite(q: np.ndarray, twist: np.ndarray) -> None:
        if not np.isfinite(q).all():
            raise ResolverError(f"q is not finite: {q}")
        if not np.isfinite(twist).all():
            raise ResolverError(f"twist is not finite: {twist}")

    def _raise_infeasible(self, q: np.ndarray) -> None:
        if not np.isfinite(q).all():
            raise ResolverError(f"q is not finite: {q}")
        # the bounds of qp_bounds, on a copy (check_tick refuses before writing them)
        nv, P = self.nv, self.P.copy()
        qp_bounds(np.asarray(q, dtype=float), self.wd, P)
        bad = np.flatnonzero(~(P[nv + 2] - P[nv + 1] >= 0.0))
        names = [self.robot.v_names[i] for i in bad]
        raise InfeasibleQPError(
            f"velocity bounds are infeasible (lb > ub) for joints {names}: q is outside its"
            f" position limits by {self.robot.limit_violation(q):.3g}, more than one step"
            " can recover"
        )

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
