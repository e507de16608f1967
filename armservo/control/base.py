"""What every controller shares: the protocol, its output, its gains, and the pieces of
the laws that recur from chapter to chapter.

- :func:`minimal_error_quaternion`: the error quaternion (3-5) with its sign rule;
- :func:`angular_velocity_3_19`: ``w = -K_w q~_v + R~ w_d``, the rotation law of (3-19),
  (3-37), (4-52) and (5-35);
- :func:`depth_update`: ``z_hat += gamma e^T W dt``, the adaptive laws (3-22), (3-39),
  (4-55) and (5-38) with their regressors ``W``.

A controller's state changes only when an update succeeds: :class:`ServoController`
checks ``t`` and ``dt`` (:func:`check_time`) and converts the pixels
(:func:`~armservo.geometry.checks.as_pixels`) before anything else runs, and restores the
state when a sample is rejected later, including when the sample would drive the
twist or an estimate to NaN, inf or beyond
:data:`~armservo.geometry.checks.COORDINATE_LIMIT` (a huge ``dt``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo._values import vec4_of
from armservo.errors import ConfigError, GainConditionError, InvalidMeasurementError
from armservo.geometry.checks import COORDINATE_LIMIT, as_array, as_pixels, as_scalar
from armservo.geometry.linalg3 import dot, mv, within
from armservo.geometry.rotations import error_quaternion_3_5, rotation_2_15

__all__ = ["ServoOutput", "Controller", "ServoController", "KernelController", "DepthEstimate",
           "TrackingGains",
           "positive_gains", "positive_scalars",
           "minimal_error_quaternion", "angular_velocity_3_19", "depth_update", "bound_output",
           "check_time", "twist_error", "estimate_error"]


@dataclass
class ServoOutput:
    """What a controller computed at one tick. The fields mean the same in every chapter.

    Attributes
    ----------
    twist : numpy.ndarray, shape (6,)
        ``(v, w)``, the commanded body twist of the controlled frame (the camera, or the
        patch in the camera-to-hand and daisy-chain settings), expressed in that frame.
    e : numpy.ndarray, shape (3,)
        The law's translation error, in its own units (pixels and a log depth ratio in
        Chapters 3 and 7, normalized coordinates in Chapters 4-6).
    q_tilde : numpy.ndarray, shape (4,)
        The rotation error quaternion ``(q~0, q~v)`` (in regulation the quaternion of the
        rotation to the goal, or its measurable estimate in Chapters 6 and 7).
    z_hat : float
        The depth estimate this tick used (NaN for a law without one).
    p_d : numpy.ndarray, shape (N, 2)
        Desired pixels of every measured row at this instant.
    extra : dict
        Chapter-specific signals (shapes from the controller's ``log_shapes()``).
    """

    twist: np.ndarray
    e: np.ndarray
    q_tilde: np.ndarray
    z_hat: float
    p_d: np.ndarray
    extra: dict = field(default_factory=dict)


@runtime_checkable
class Controller(Protocol):
    """What the loop needs of a controller: pixels in, a body twist out."""

    def update(self, p: np.ndarray, t: float, dt: float) -> ServoOutput:
        """One tick from the pixels ``p`` measured at time ``t``; ``dt`` is the step of the
        adaptive laws. A rejected sample raises a typed error and changes nothing."""

    def reset(self) -> None:
        """Restore the initial estimates and forget the decomposition history."""

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """Shapes of the signals put in ``ServoOutput.extra``."""


def check_time(t: float, dt: float) -> tuple[float, float]:
    """``t`` finite and ``dt`` finite and positive, as floats
    (:func:`~armservo.geometry.checks.as_scalar`: real numbers, not strings, booleans or
    arrays).

    Raises
    ------
    InvalidMeasurementError
        Otherwise.
    """
    return as_scalar(t, "time t"), as_scalar(dt, "step dt", positive=True)


class ServoController:
    """Base of the controllers: an ``update`` that leaves every state as it was when the
    sample is rejected.

    Subclasses implement ``_update(p, t, dt)``, which receives the checked ``t``, ``dt``
    and the pixels as a contiguous ``(n_rows, 2)`` float array; they set ``n_rows`` and
    list their mutable state in ``_state_names`` (attributes holding floats or arrays, or
    objects with ``state()`` and ``restore(s)``). After each update the twist and the float
    or array states (or only those of ``_estimate_names``) must lie within ``limit``, else
    the sample is rejected.
    """

    _state_names: tuple[str, ...] = ()
    _estimate_names: tuple[str, ...] = ()  # the states bounded by limit (default: all)
    n_rows: int | None = None  # pixel rows of a measurement (None: any)
    limit: float = COORDINATE_LIMIT  # largest |twist| and |estimate| accepted

    def _snapshot(self) -> list:
        out = []
        for name in self._state_names:
            v = getattr(self, name)
            out.append(v.state() if hasattr(v, "state") else
                       (v.copy() if isinstance(v, np.ndarray) else v))
        return out

    def _restore(self, snap: list) -> None:
        for name, s in zip(self._state_names, snap, strict=True):
            v = getattr(self, name)
            if hasattr(v, "restore"):
                v.restore(s)
            elif isinstance(v, np.ndarray):
                v[...] = s
            else:
                setattr(self, name, s)

    def _check_output(self, out: ServoOutput) -> None:
        if not _within(out.twist, self.limit):
            raise twist_error(out.twist)
        for name in self._estimate_names or self._state_names:
            v = getattr(self, name)
            if isinstance(v, np.ndarray | float) and not _within(v, self.limit):
                raise estimate_error(name, self.limit)

    def update(self, p: np.ndarray, t: float, dt: float) -> ServoOutput:
        """One control tick from the current pixels (see :class:`Controller`).

        Parameters
        ----------
        p : array_like, shape (n_rows, 2)
            Pixels (or homogeneous rows ``(u, v, 1)``), converted once here
            (:func:`~armservo.geometry.checks.as_pixels`).
        t : float
            Time, s (finite).
        dt : float
            Step of the adaptive laws, s (finite, positive).

        Raises
        ------
        InvalidMeasurementError
            Malformed pixels (dtype, shape, NaN, inf, range, row count), bad ``t`` or
            ``dt``, or a sample that drives the twist or an estimate to NaN, inf or beyond
            ``limit``.
        GeometryError
            Degenerate pixels, or no valid reconstruction.

        A rejected sample leaves the controller exactly as it was.
        """
        t, dt = check_time(t, dt)
        p = as_pixels(p, "pixels", rows=self.n_rows)
        snap = self._snapshot()
        try:
            out = self._update(p, t, dt)
            self._check_output(out)
            return out
        except BaseException:
            self._restore(snap)
            raise

    def _update(self, p: np.ndarray, t: float, dt: float) -> ServoOutput:
        raise NotImplementedError

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """No extra signals by default."""
        return {}


class DepthEstimate:
    """A compiled law's adaptive depth estimate ``z_hat``, kept in ``state[0]`` (mixed into
    the laws that estimate one)."""

    state: np.ndarray

    @property
    def z_hat(self) -> float:
        """The current depth estimate (``state[0]``)."""
        return float(self.state[0])

    @z_hat.setter
    def z_hat(self, value: float) -> None:
        self.state[0] = as_scalar(value, "z_hat", error=ConfigError)


class KernelController(ServoController):
    """A controller whose tick is one compiled step: ``kernel(p, t, dt, *kernel_args)``
    returns a status and writes ``out`` = twist (6), ``e`` (3), ``q~`` (4), the ``z_hat``
    used (1), ``p_d`` (2N), then the law's own signals (``extra_signals``, each raveled,
    in order); its state changes only when the step succeeds. The loop's compiled path
    calls the same kernel.

    Subclasses set ``kernel`` (a staticmethod), ``kernel_args``, ``out``, ``n_rows``,
    ``where`` (the law's name in errors) and ``extra_signals`` (``(name, shape)`` pairs),
    and may override :meth:`_explain`.
    """

    where = "controller"
    kernel_args: tuple = ()
    extra_signals: tuple[tuple[str, tuple[int, ...]], ...] = ()
    out: np.ndarray

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """The shapes of ``extra_signals``."""
        return dict(self.extra_signals)

    def _explain(self, p: np.ndarray, status: int) -> None:
        """Raise the typed error of a failed step with its detail (default: nothing; the
        status's own error follows)."""

    def _update(self, p: np.ndarray, t: float, dt: float) -> ServoOutput:
        status = self.kernel(p, t, dt, *self.kernel_args)
        if status != st.OK:
            self._explain(p, status)
            st.raise_for(status, self.where)
        o, n = self.out, p.shape[0]
        extra, j = {}, 14 + 2 * n
        for name, shape in self.extra_signals:
            size = math.prod(shape)
            extra[name] = o[j:j + size].reshape(shape).copy() if shape else float(o[j])
            j += size
        return ServoOutput(o[0:6].copy(), o[6:9].copy(), o[9:13].copy(), float(o[13]),
                           o[14:14 + 2 * n].reshape(n, 2).copy(), extra)


def twist_error(twist: np.ndarray) -> InvalidMeasurementError:
    """The error of a sample that gives a NaN, inf or huge twist."""
    return InvalidMeasurementError(f"the sample gives a non-finite or huge twist {twist}")


def estimate_error(name: str, limit: float) -> InvalidMeasurementError:
    """The error of a sample that drives the estimate ``name`` beyond ``limit``."""
    return InvalidMeasurementError(f"the sample drives the estimate {name} to NaN, inf or "
                                   f"beyond {limit:.0e}")


def _within(v: np.ndarray | float, limit: float) -> bool:
    """``|v| <= limit`` everywhere (False for NaN)."""
    if isinstance(v, float):
        return abs(v) <= limit
    return v.size == 0 or float(np.abs(v).max()) <= limit


def positive_gains(x, n: int, name: str) -> np.ndarray:
    """A gain vector of ``n`` positive finite numbers (a scalar is broadcast).

    Raises
    ------
    GainConditionError
        Otherwise.
    """
    a = as_array(x, name, error=GainConditionError)  # real, finite
    try:
        v = np.broadcast_to(a, (n,)).copy()
    except ValueError as exc:
        raise GainConditionError(f"{name} must be {n} positive numbers, got {x!r}") from exc
    if np.any(v <= 0.0):
        raise GainConditionError(f"{name} must be positive, got {v}")
    return v


def positive_scalars(*named: tuple) -> tuple[float, ...]:
    """Each ``(value, name)`` as a positive finite float.

    Raises
    ------
    GainConditionError
        A value that is not a positive finite real number.
    """
    out = []
    for x, name in named:
        v = as_scalar(x, name, error=GainConditionError)
        if v <= 0.0:
            raise GainConditionError(f"{name} must be positive, got {v}")
        out.append(v)
    return tuple(out)


@dataclass(frozen=True)
class TrackingGains:
    """Gains of the quaternion tracking laws: (3-19)/(3-21)/(3-22) and their
    counterparts (3-37)-(3-39), (4-52)-(4-55), (5-35)-(5-38).

    Attributes
    ----------
    K_w, K_v : numpy.ndarray, shape (3,)
        Diagonals of the positive definite gain matrices.
    gamma : float
        Adaptation gain of the depth estimate (0 freezes it).
    """

    K_w: np.ndarray = field(default_factory=lambda: np.full(3, 3.0))
    K_v: np.ndarray = field(default_factory=lambda: np.full(3, 15.0))
    gamma: float = 2e-4

    def __post_init__(self) -> None:
        object.__setattr__(self, "K_w", positive_gains(self.K_w, 3, "K_w"))
        object.__setattr__(self, "K_v", positive_gains(self.K_v, 3, "K_v"))
        if not (isinstance(self.gamma, int | float) and math.isfinite(self.gamma)
                and self.gamma >= 0):
            raise GainConditionError(f"gamma must be non-negative, got {self.gamma}")
        object.__setattr__(self, "gamma", float(self.gamma))


# --- the recurring pieces of the laws ----------------------------------------------------
@kernel
def minimal_error_quaternion(q: np.ndarray, q_d: np.ndarray) -> np.ndarray:
    """``q~`` of (3-5) with ``q~0 >= 0``: ``q~`` and ``-q~`` are the same rotation, and the
    laws' Lyapunov functions (3-26) take the one with the smaller ``(1 - q~0)^2``."""
    qt = error_quaternion_3_5(q, q_d)
    if qt[0] < 0.0:
        qt = -qt
    return qt


@kernel
def angular_velocity_3_19(K_w: np.ndarray, q_tilde: np.ndarray, w_d: np.ndarray) -> np.ndarray:
    """``w = -K_w q~_v + R~ w_d`` with ``R~ = R(q~)`` by (2-15): (3-19), and the same form
    in (3-37), (4-52) and (5-35)."""
    return -(K_w * vec4_of(q_tilde)[1:]) + mv(rotation_2_15(q_tilde), w_d)


@kernel
def depth_update(z_hat: float, gamma: float, e: np.ndarray, W: np.ndarray, dt: float) -> float:
    """One explicit Euler step of ``z_hat_dot = gamma e^T W``: (3-22), (3-39), (4-55) and
    (5-38), each with its own regressor ``W``."""
    return z_hat + gamma * dot(e, W) * dt


@kernel
def bound_output(out: np.ndarray, v: np.ndarray, w: np.ndarray, z_next: float,
                 limit: float) -> bool:
    """``out[0:6] = (v, w)``, the twist of a compiled step; False, with ``out[13]`` = 0
    (the twist) or 1 (the next ``z_hat``), when either is NaN or beyond ``limit`` (the
    step then returns ``UNBOUNDED``)."""
    out[0:3], out[3:6] = v, w
    if not within(out[0:6], limit):
        out[13] = 0.0
        return False
    if not abs(z_next) <= limit:
        out[13] = 1.0
        return False
    return True
