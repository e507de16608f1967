"""The scenarios' names, kinds and default durations, and the checks of a run's options
that need nothing else: light to import (no numpy, Pinocchio, numba, OpenCV, SciPy or
Matplotlib), so that the command line refuses a typo or a bad value at once.

:data:`CATALOG` must list exactly the scenarios of :data:`armservo.scenarios.REGISTRY`
with the same kind, default duration and baselines flag (a test checks it). The checks
raise the same errors, with the same messages, as the full ones
(:func:`armservo.scenarios.builder.validate`, :class:`armservo.sim.sensor.SensorOptions`,
:func:`armservo.scenarios.baselines.check_controller`; the domains and work limits of
:mod:`armservo.run_limits` are called as they are), which still run later.
"""

from __future__ import annotations

import difflib
import math
from types import SimpleNamespace
from typing import NamedTuple

from armservo.errors import ConfigError, UnknownScenarioError
from armservo.options import OPTION

__all__ = ["CATALOG", "CONTROLLERS", "FEATURE_MODES", "Entry", "check_scenario",
           "check_run", "check_run_args"]


class Entry(NamedTuple):
    """A scenario's kind (``"arm"`` or ``"free-flying"``), default duration (s), and
    whether the classical baselines run on its rig."""

    kind: str
    default_duration: float
    baselines: bool = False


_ARM, _FREE = "arm", "free-flying"

CATALOG: dict[str, Entry] = {
    "ch3-tracking": Entry(_FREE, 10.0, True),
    "ch3-regulation": Entry(_FREE, 10.0, True),
    "ch3-eye-to-hand": Entry(_FREE, 10.0),
    "arm-tracking": Entry(_ARM, 10.0, True),
    "arm-obstacle": Entry(_ARM, 10.0, True),
    "arm-regulation": Entry(_ARM, 10.0, True),
    "arm-eye-to-hand": Entry(_ARM, 10.0),
    "arm-occluded": Entry(_ARM, 10.0),
    "rotation-180": Entry(_ARM, 10.0, True),
    "large-rotation-offaxis": Entry(_ARM, 10.0, True),
    "ch4-daisy-chain": Entry(_FREE, 25.0),
    "arm-daisy-chain": Entry(_ARM, 8.0),
    "ch5-catadioptric": Entry(_FREE, 10.0),
    "arm-catadioptric": Entry(_ARM, 10.0),
    "ch6-calibration-error": Entry(_FREE, 10.0),
    "arm-calibration-error": Entry(_ARM, 8.0),
    "ch7-uncalibrated": Entry(_FREE, 15.0),
    "arm-uncalibrated": Entry(_ARM, 12.0),
    "ch3-experiment": Entry(_FREE, 30.0),
    "ch3-experiment-regulation": Entry(_FREE, 30.0),
}
"""Every scenario of the registry: name -> :class:`Entry`."""

CONTROLLERS = OPTION["controller"].choices  # as armservo.scenarios.baselines
FEATURE_MODES = OPTION["features"].choices  # as armservo.sim.sensor


def check_scenario(name: str) -> Entry:
    """The catalog entry of ``name``.

    Raises
    ------
    UnknownScenarioError
        No scenario has this name; the message suggests the closest names.
    """
    try:
        return CATALOG[name]
    except (KeyError, TypeError):
        pass
    close = difflib.get_close_matches(str(name), CATALOG, n=1, cutoff=0.6)
    hint = f"did you mean {close[0]!r}? " if close else ""
    raise UnknownScenarioError(f"unknown scenario {name!r}; {hint}known: "
                               f"{', '.join(sorted(CATALOG))}")


def _check_sensor(o) -> None:
    """The checks of :class:`armservo.sim.sensor.SensorOptions`, with its messages."""
    if o.features not in FEATURE_MODES:
        raise ConfigError(f"features must be one of {list(FEATURE_MODES)}, got "
                          f"{o.features!r}")
    if o.fps is not None and not (math.isfinite(o.fps) and o.fps > 0):
        raise ConfigError(f"fps must be a finite number > 0, got {o.fps!r}")
    for name in ("latency", "pixel_noise", "image_noise"):
        x = getattr(o, name)
        if not (isinstance(x, int | float) and math.isfinite(x) and x >= 0):
            raise ConfigError(f"{name} must be a finite number >= 0, got {x!r}")


def check_run(name: str, *, robot: str | None = None, duration: float | None = None,
              dt: float = 1e-3, controller: str = "hu", motion_scale: float = 1.0,
              start_scale: float = 1.0,
              features: str = "exact", fps: float | None = None, latency: float = 0.0,
              pixel_noise: float = 0.0, image_noise: float = 0.0) -> Entry:
    """Check a run's scenario and the options that need no model, before any heavy
    import.

    Parameters
    ----------
    name : str
        The scenario.
    robot, duration, dt, controller, motion_scale, start_scale : optional
        As :func:`armservo.runner.run_scenario`.
    features, fps, latency, pixel_noise, image_noise : optional
        As :class:`armservo.sim.sensor.SensorOptions`.

    Returns
    -------
    Entry
        The scenario's catalog entry.

    Raises
    ------
    UnknownScenarioError
        An unknown scenario (with the closest names).
    ConfigError
        A value the full validation would refuse, with its message.
    """
    entry = check_scenario(name)
    _check_sensor(SimpleNamespace(features=features, fps=fps, latency=latency,
                                  pixel_noise=pixel_noise, image_noise=image_noise))
    T = entry.default_duration if duration is None else duration
    try:
        T, dt = float(T), float(dt)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"duration and dt must be numbers, got {T!r}, {dt!r}") from err
    if not (math.isfinite(T) and T > 0.0):
        raise ConfigError(f"duration must be a finite number > 0 s, got {T}")
    if not (math.isfinite(dt) and 0.0 < dt <= 0.1):
        raise ConfigError(f"dt must be in (0, 0.1] s, got {dt}")
    if round(T / dt) < 1:
        raise ConfigError(f"duration {T} s is less than one tick of {dt} s")
    if controller not in CONTROLLERS:
        raise ConfigError(f"unknown controller {controller!r}; known: {', '.join(CONTROLLERS)}")
    if controller != "hu" and not entry.baselines:
        ok = ", ".join(sorted(s for s, e in CATALOG.items() if e.baselines))
        raise ConfigError(f"{name}: the baseline {controller!r} needs a camera in hand on "
                          f"feature points; scenarios with baselines: {ok}")
    if not (isinstance(start_scale, int | float) and math.isfinite(start_scale)
            and start_scale >= 0.0):
        raise ConfigError(f"start_scale must be a finite number >= 0, got {start_scale!r}")
    if entry.kind == _FREE and start_scale != 1.0:
        raise ConfigError(f"{name} reproduces printed poses: start_scale applies to the arm "
                          "scenarios only")
    if not (math.isfinite(motion_scale) and motion_scale > 0.0):
        raise ConfigError(f"motion_scale must be positive, got {motion_scale}")
    if entry.kind == _FREE:
        if robot is not None:
            raise ConfigError(f"{name} is free-flying: --robot does not apply")
        if motion_scale != 1.0:
            raise ConfigError(f"{name} reproduces printed poses: --motion-scale applies to "
                              "the arm scenarios only")
    return entry


def check_run_args(args) -> Entry:
    """Check the parsed arguments of ``armservo run`` (the options of
    :data:`armservo.options.RUN_OPTIONS`) before any heavy import: the scenario, the
    sensor options, the ``--gain`` syntax, :func:`armservo.run_limits.check_run_options`,
    then :func:`check_run`.

    Parameters
    ----------
    args : argparse.Namespace
        ``scenario`` and the run options (a missing one takes its default).

    Returns
    -------
    Entry
        The scenario's catalog entry.

    Raises
    ------
    UnknownScenarioError, ConfigError, WorkLimitError
        As the checks named.
    """
    from armservo.options import parse_gains
    from armservo.run_limits import check_run_options

    def opt(name: str):
        o = OPTION[name]
        return getattr(args, o.dest, o.default)

    entry = check_scenario(args.scenario)
    sensor = SimpleNamespace(**{o.name: opt(o.name) for o in OPTION.values() if o.sensor})
    _check_sensor(sensor)
    gains = parse_gains(opt("gains"))
    duration = entry.default_duration if opt("duration") is None else opt("duration")
    check_run_options(duration, opt("dt"), sensor, opt("speed"), opt("motion_scale"),
                      opt("start_scale"), opt("calibration_error"), gains)
    return check_run(args.scenario, robot=opt("robot"), duration=opt("duration"),
                     dt=opt("dt"), controller=opt("controller"),
                     motion_scale=opt("motion_scale"), start_scale=opt("start_scale"),
                     features=sensor.features, fps=sensor.fps, latency=sensor.latency,
                     pixel_noise=sensor.pixel_noise, image_noise=sensor.image_noise)
