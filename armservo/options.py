"""The run options, declared once: flag, type, default, domain, help, and which commands
accept them.

Everything else is derived from :data:`RUN_OPTIONS`: the argparse definitions
(:mod:`armservo.run_parser`), the up-front domain checks (:mod:`armservo.run_limits`),
the sweep spec's parameter checks (:mod:`armservo.sweep.params`) and the README's option
lists (``scripts/readme_options.py``).

Light to import (math and dataclasses only): the bottom layer, beside
:mod:`armservo.errors`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Domain", "RunOption", "RUN_OPTIONS", "OPTION", "RUN", "COMPARE", "SWEEP",
           "options_for", "parse_gains", "sweep_option_list"]

RUN, COMPARE, SWEEP = "run", "compare", "sweep"
"""The commands an option can belong to (``RunOption.scope``)."""

_SHARED = (RUN, COMPARE, SWEEP)


def _num(x) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


@dataclass(frozen=True)
class Domain:
    """An interval of numbers: ``[lo, hi]``, each end open or closed; ``hi`` may be inf."""

    lo: float
    hi: float = math.inf
    lo_in: bool = True
    hi_in: bool = True
    unit: str = ""  # as printed after the interval (" px", "x real time")

    def contains(self, x) -> bool:
        """Whether ``x`` (any object) is a finite number inside."""
        if not (isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)):
            return False
        lo = x >= self.lo if self.lo_in else x > self.lo
        hi = x <= self.hi if self.hi_in else x < self.hi
        return lo and hi

    def describe(self, integer: bool = False) -> str:
        """The domain in words, for messages (``a number in [0, 100] px``)."""
        if math.isinf(self.hi):
            what = "an integer" if integer else "a finite number"
            return f"{what} {'>=' if self.lo_in else '>'} {_num(self.lo)}{self.unit}"
        what = "an integer" if integer else "a number"
        return (f"{what} in {'[' if self.lo_in else '('}{_num(self.lo)}, {_num(self.hi)}"
                f"{']' if self.hi_in else ')'}{self.unit}")


@dataclass(frozen=True)
class RunOption:
    """One run option.

    Attributes
    ----------
    name : str
        The keyword (of :func:`armservo.runner.run_scenario`, of a sweep spec).
    flag : str
        The command-line flag.
    type : str
        ``"float"``, ``"int"``, ``"str"``, ``"bool"`` (a switch that turns the default
        over: ``--no-NAME`` for a default True, ``--NAME`` for False) or
        ``"gains"`` (repeated ``NAME=VALUE``).
    default : object
        As ``run_scenario`` and a sweep spec take it.
    help : str
    scope : tuple of str
        The commands that accept it (:data:`RUN`, :data:`COMPARE`, :data:`SWEEP`).
    domain : Domain, optional
        The numbers allowed (checked before anything is built).
    choices : tuple, optional
        The values allowed.
    parser_choices : bool
        Whether the parser enforces ``choices`` (else a later ConfigError does).
    metavar : str, optional
        The value's name in the help and the README.
    path : bool
        A file the run reads (relative to a sweep spec's folder).
    sensor : bool
        A field of :class:`armservo.sim.sensor.SensorOptions`.
    """

    name: str
    flag: str
    type: str
    default: object
    help: str
    scope: tuple = _SHARED
    domain: Domain | None = None
    choices: tuple | None = None
    parser_choices: bool = True
    metavar: str | None = None
    path: bool = False
    sensor: bool = False

    @property
    def dest(self) -> str:
        """The attribute of the parsed arguments."""
        return self.flag.lstrip("-").replace("-", "_")

    def describe(self) -> str:
        """The values allowed, for messages."""
        if self.choices is not None:
            return "one of " + ", ".join(map(repr, self.choices))
        if self.type in ("float", "int"):
            if self.domain is not None:
                return self.domain.describe(self.type == "int")
            return "an integer" if self.type == "int" else "a finite number"
        return "a boolean" if self.type == "bool" else "a string"


_O = RunOption
# The order is the order of a sweep run's ``armservo run`` arguments (its ``command``).
RUN_OPTIONS: tuple[RunOption, ...] = (
    _O("speed", "--speed", "float", 1.0,
       "live view: multiple of real time (0: as fast as it runs)", (RUN,),
       Domain(0.0, 1000.0, unit="x real time"), metavar="X"),
    _O("robot", "--robot", "str", None, "shipped robot name or a robot TOML file",
       metavar="NAME_OR_TOML"),
    _O("duration", "--duration", "float", None, "seconds",
       domain=Domain(0.0, lo_in=False, unit=" s"), metavar="S"),
    _O("dt", "--dt", "float", 1e-3, "control period, s",
       domain=Domain(0.0, 0.1, lo_in=False, unit=" s"), metavar="S"),
    _O("solver", "--solver", "str", "daqp", "QP solver of the resolver",
       metavar="daqp|osqp|..."),
    _O("resolver", "--resolver", "str", None,
       "resolver backend (default: the robot config's, pinocchio)",
       choices=("pinocchio", "mink")),
    _O("secondary", "--secondary", "str", None,
       "null-space objective on arms with more than 6 joints (default: the robot "
       "config's, posture)", choices=("posture", "margin", "none")),
    _O("scene", "--scene", "str", None,
       "a TOML scene file of obstacles (boxes, cylinders, spheres, planes)",
       metavar="SCENE.toml", path=True),
    _O("features", "--features", "str", "exact",
       "exact projections, or X-corners detected (or KLT-tracked) in rendered camera "
       "frames", choices=("exact", "detect", "klt"), sensor=True),
    _O("fps", "--fps", "float", None,
       "camera frame rate (default: a measurement every tick)",
       domain=Domain(0.0, 10_000.0, lo_in=False, unit=" frames/s"), metavar="F",
       sensor=True),
    _O("latency", "--latency", "float", 0.0, "s from a frame's exposure to the controller",
       domain=Domain(0.0, 10.0, unit=" s"), metavar="S", sensor=True),
    _O("pixel_noise", "--pixel-noise", "float", 0.0,
       "Gaussian noise on the measured features, px",
       domain=Domain(0.0, 100.0, unit=" px"), metavar="PX", sensor=True),
    _O("image_noise", "--image-noise", "float", 0.0,
       "Gaussian noise on the rendered frames, grey levels",
       domain=Domain(0.0, 255.0, unit=" grey levels"), metavar="GREY", sensor=True),
    _O("seed", "--seed", "int", 0, "seed of the noise",
       domain=Domain(0, 2**32 - 1), metavar="N", sensor=True),
    _O("camera_model", "--camera-model", "str", "plane",
       "how rendered frames are drawn: plane (the printed patch warped into the image) or "
       "mujoco (the scene in 3-D: the arm, obstacles and floor can hide the target)",
       choices=("plane", "mujoco"), sensor=True),
    _O("shadows", "--shadows", "bool", False,
       "the 3-D camera's light casts shadows (--camera-model mujoco; 4-5 times slower to "
       "render)", sensor=True),
    _O("undistort", "--no-undistort", "bool", True,
       "hand the law the distorted pixels of the camera's lens (the robot config's "
       "distortion) instead of undistorting them", sensor=True),
    _O("desired_video", "--desired-video", "str", None,
       "a video of the target whose frames are the desired images", metavar="FILE",
       path=True),
    _O("collision", "--no-collision", "bool", True,
       "do not avoid the obstacles (their distances are still reported)"),
    _O("plant", "--plant", "str", "kinematic",
       "what moves the arm: the kinematic integrator, or MuJoCo's dynamics (the URDF's "
       "inertias, joint damping and friction, a torque-level velocity loop at 1 kHz)",
       choices=("kinematic", "mujoco")),
    _O("dynamics_limits", "--no-dynamics-limits", "bool", True,
       "do not bound the joint acceleration and jerk of the commands (the robot config's"
       " [dynamics_limits]): the dissertation's kinematic setting"),
    _O("controller", "--controller", "str", "hu",
       "hu (the scenario's law, default) or a baseline on the same rig: ibvs, pbvs, 2.5d",
       (RUN, SWEEP), choices=("hu", "ibvs", "pbvs", "2.5d"), parser_choices=False),
    _O("start_scale", "--start-scale", "float", 1.0,
       "scale of the start offset only (arm scenarios; 0: start on the desired path)",
       domain=Domain(0.0, 100.0), metavar="K"),
    _O("calibration_error", "--calibration-error", "float", None,
       "Chapter 6: k of A_hat = A + k (A_hat0 - A) (default 1)",
       domain=Domain(-20.0, 20.0), metavar="K"),
    _O("quaternion_sign", "--quaternion-sign", "int", 1,
       "Chapter 6 sign choice of the quaternion estimate", choices=(1, -1)),
    _O("motion_scale", "--motion-scale", "float", 1.0,
       "scale of the taught motion and the start offset (arm scenarios)",
       domain=Domain(0.0, 100.0, lo_in=False), metavar="K"),
    _O("gains", "--gain", "gains", None,
       "a gain of the law, e.g. K_v=6 or K_w=2,2,3 (repeatable)", metavar="NAME=VALUE"),
)
"""Every run option, once."""

OPTION: dict[str, RunOption] = {o.name: o for o in RUN_OPTIONS}
""":data:`RUN_OPTIONS` by name."""


def options_for(*commands: str) -> tuple[RunOption, ...]:
    """The options that every one of ``commands`` accepts, in table order."""
    return tuple(o for o in RUN_OPTIONS if all(c in o.scope for c in commands))


def sweep_option_list() -> str:
    """The README's sentence of the options a sweep spec can fix or vary."""
    names = [f"`{o.name}`" for o in options_for(SWEEP) if o.type != "gains"]
    return ("Every run option can be fixed or varied: " + ", ".join(names)
            + " and `gains.NAME`.")


def parse_gains(items: list[str] | None) -> dict:
    """``NAME=VALUE`` items (VALUE a number or comma-separated numbers) as a dict.

    Raises
    ------
    ConfigError
        An item that is not ``NAME=numbers``, or a number that is not finite.
    """
    from armservo.errors import ConfigError

    out: dict = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        try:
            nums = [float(x) for x in value.split(",")]
        except ValueError:
            nums = []
        if not sep or not name or not nums:
            raise ConfigError(f"--gain takes NAME=VALUE (VALUE a number or numbers separated "
                              f"by commas), got {item!r}")
        if not all(math.isfinite(x) for x in nums):
            raise ConfigError(f"--gain {item!r}: a gain must be finite")
        out[name] = nums[0] if len(nums) == 1 else nums
    return out
