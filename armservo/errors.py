"""Typed errors raised by armservo.

Every bad input is turned into one of these, never into a silent NaN.
"""

from __future__ import annotations


class ArmservoError(Exception):
    """Base class of every error armservo raises on purpose."""


# --- geometry and measurements -------------------------------------------------
class GeometryError(ArmservoError, ValueError):
    """A measurement or geometric quantity cannot be used."""


class InvalidMeasurementError(GeometryError):
    """NaN, inf or a wrongly shaped array where pixels or points were expected."""


class InsufficientFeaturesError(GeometryError):
    """Fewer feature points than the computation needs (a homography needs 4)."""


class DegenerateFeaturesError(GeometryError):
    """Duplicate or collinear feature points: the homography is not determined."""


class PointsBehindCameraError(GeometryError):
    """A feature point has a non-positive depth in the camera frame."""


class FeaturesOutOfViewError(GeometryError):
    """A feature point projects outside the image."""


class DecompositionError(GeometryError):
    """No physically valid solution of the homography decomposition."""


class SingularInteractionError(GeometryError):
    """An interaction matrix (or another matrix a law inverts) is singular or so badly
    conditioned that its inverse would command an unbounded velocity."""


# --- configuration ----------------------------------------------------------------
class ConfigError(ArmservoError, ValueError):
    """A configuration file or parameter is invalid."""


class UnknownFrameError(ConfigError, KeyError):
    """A frame named in a configuration does not exist in the robot model."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class UnknownRobotError(ConfigError, KeyError):
    """No shipped robot config has this name, and it is not a TOML file."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class UnknownScenarioError(ConfigError, KeyError):
    """No scenario has this name."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class AmbiguousFrameError(UnknownFrameError):
    """A frame name matches several frames of the model (the message lists them and the
    config key that picks one)."""


class UnderactuatedRobotError(ConfigError):
    """The robot has fewer joints than a 6-DoF twist of its controlled frame needs."""


class CameraParameterError(ConfigError):
    """Camera intrinsics are invalid (A not upper triangular with positive diagonal, ...)."""


class GainConditionError(ConfigError):
    """Controller gains violate a sufficient condition of the stability analysis."""


class WorkLimitError(ConfigError):
    """The work asked for exceeds a stated limit (ticks per run, runs per sweep, pixels per
    image); the message names the limit and the value asked for."""


class SingularConfigurationError(ConfigError):
    """A configuration (a robot's home) where the controlled frame's Jacobian is singular.

    Attributes
    ----------
    sigma_min : float
        The smallest singular value of the frame's body Jacobian.
    threshold : float
        The singularity threshold it fell below.
    joints : tuple of str
        The joints that move most along the singular direction.
    """

    def __init__(self, message: str, sigma_min: float = float("nan"),
                 threshold: float = float("nan"), joints: tuple[str, ...] = ()):
        self.sigma_min, self.threshold, self.joints = sigma_min, threshold, tuple(joints)
        super().__init__(message)


# --- robot and resolver -------------------------------------------------------------
class ResolverError(ArmservoError, RuntimeError):
    """The QP velocity resolver failed."""


class InfeasibleQPError(ResolverError):
    """The velocity QP has no feasible solution (e.g. a joint already outside its limits)."""


class InvalidRobotInputError(ArmservoError, ValueError):
    """A configuration, velocity, twist or time step given to the robot layer is not a
    finite array of the right shape (a string, a short array, NaN or inf)."""


class InvalidResolverInputError(InvalidRobotInputError, ResolverError):
    """A q, twist or ``out`` given to the velocity resolver's ``solve`` or ``bounds`` that
    is not a finite array of the right shape (or a ``ResolverResult`` of the right size):
    both an :class:`InvalidRobotInputError` (a ``ValueError``) and a
    :class:`ResolverError`."""


class JointLimitError(ArmservoError, ValueError):
    """A configuration lies outside the joint position limits (or is not a valid
    configuration, e.g. a continuous joint's (cos, sin) pair off the unit circle)."""


# --- scenarios ---------------------------------------------------------------------
class FeasibilityError(ArmservoError):
    """A scenario cannot be run on this robot and camera; checked before the run.

    Attributes
    ----------
    phase : str
        ``"target placement"``, ``"teaching"`` or ``"start"``.
    time : float or None
        Time into the phase, s.
    quantity : str
        What failed, with its value and its limit.
    remedy : str
        What to change.
    """

    def __init__(self, phase: str, time: float | None, quantity: str, remedy: str):
        self.phase, self.time, self.quantity, self.remedy = phase, time, quantity, remedy
        at = "" if time is None else f" at t = {time:.3f} s"
        super().__init__(f"{phase}{at}: {quantity}; remedy: {remedy}")


# --- run output -------------------------------------------------------------------
class OutputError(ArmservoError, OSError):
    """The run folder cannot be created or written (a file in the way, read-only, disk
    full, a non-empty folder without ``overwrite``). The message says what was kept."""


class UnsafeOutputPathError(OutputError):
    """An output path that armservo refuses to write or empty: an empty path, ``.``,
    ``..``, the home folder, a file system root, or a folder that holds no armservo run
    (``--overwrite`` only ever removes a folder whose summary marks it as a run)."""


class RunInterrupted(BaseException):
    """The run was stopped by a signal (SIGINT or SIGTERM); ``signum`` says which.

    Like ``KeyboardInterrupt``, not an :class:`ArmservoError` (nor an ``Exception``): a
    handler that turns typed errors into others (teaching's FeasibilityError) must never
    swallow a signal.
    """

    def __init__(self, signum: int):
        import signal

        self.signum = int(signum)
        super().__init__(f"interrupted by {signal.Signals(self.signum).name}")
