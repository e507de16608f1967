"""The limits on the work of one run, and the check of every numeric run option against
its stated domain, made before anything is built (light to import: math only).

Limits: at most :data:`MAX_TICKS` ticks per run (``duration / dt``) and ``dt`` at least
:data:`MIN_DT` s (:class:`~armservo.errors.WorkLimitError`). The domains
(:class:`~armservo.errors.ConfigError`) are those of :data:`armservo.options.RUN_OPTIONS`:
pixel noise [0, 100] px, image noise [0, 255] grey levels, fps (0, 10000], latency
[0, 10] s, speed [0, 1000], motion scale (0, 100], start scale [0, 100], calibration
error [-20, 20], seed [0, 2**32 - 1]; gains finite. ``duration`` and ``dt`` are left to
the scenario's own checks (and :func:`check_work`).
"""

from __future__ import annotations

import math

from armservo.errors import ConfigError, WorkLimitError
from armservo.options import OPTION, Domain

__all__ = ["MAX_TICKS", "MIN_DT", "DOMAINS", "check_run_options", "check_work"]

MAX_TICKS = 2_000_000
"""Ticks per run at most (33 min of simulated time at 1 kHz)."""
MIN_DT = 1e-5
"""Shortest control period, s."""

DOMAINS: dict[str, Domain] = {o.name: o.domain for o in OPTION.values() if o.domain}
"""The stated domain of every numeric run option, by name (from the options table)."""


def _check(name: str, x) -> None:
    opt = OPTION[name]
    ok = opt.domain.contains(x) and (opt.type != "int" or float(x).is_integer())
    if not ok:
        raise ConfigError(f"{name} must be {opt.describe()}, got {x!r}")


def check_work(duration, dt) -> None:
    """Refuse more than :data:`MAX_TICKS` ticks or a ``dt`` below :data:`MIN_DT`.

    Values that are not finite positive numbers are left to the scenario's own checks.

    Raises
    ------
    WorkLimitError
        The limit named, with the value asked for.
    """
    try:
        duration, dt = float(duration), float(dt)
    except (TypeError, ValueError):
        return
    if not (math.isfinite(dt) and dt > 0.0):
        return
    if dt < MIN_DT:
        raise WorkLimitError(f"dt {dt:g} s is below the limit of {MIN_DT:g} s per tick")
    if math.isfinite(duration) and duration > 0.0:
        ticks = duration / dt  # a float: 1e308 s must not overflow an int
        if ticks > MAX_TICKS:
            raise WorkLimitError(
                f"duration {duration:g} s at dt {dt:g} s is {ticks:,.0f} ticks; the limit is "
                f"{MAX_TICKS:,} ticks per run (a shorter --duration or a larger --dt)")


def check_run_options(duration, dt, sensor=None, speed: float = 1.0,
                      motion_scale: float = 1.0, start_scale: float = 1.0,
                      calibration_error: float | None = None,
                      gains: dict | tuple | None = None) -> None:
    """Check every numeric run option against its domain and the run's work limits.

    Parameters
    ----------
    duration, dt : float
        The run's (``duration`` already defaulted to the scenario's).
    sensor : SensorOptions, optional
        Its ``fps``, ``latency``, ``pixel_noise``, ``image_noise`` and ``seed``.
    speed, motion_scale, start_scale, calibration_error : float
        As in :func:`armservo.runner.run_scenario`.
    gains : dict or pairs, optional
        Gain overrides: every number in them must be finite.

    Raises
    ------
    ConfigError
        A value outside its domain (the message states the domain).
    WorkLimitError
        See :func:`check_work`.
    """
    check_work(duration, dt)
    if sensor is not None:
        for name in ("pixel_noise", "image_noise", "latency", "seed"):
            _check(name, getattr(sensor, name))
        if sensor.fps is not None:
            _check("fps", sensor.fps)
    _check("speed", speed)
    _check("motion_scale", motion_scale)
    _check("start_scale", start_scale)
    if calibration_error is not None:
        _check("calibration_error", calibration_error)
    items = gains.items() if isinstance(gains, dict) else (gains or ())
    for name, value in items:
        values = value if isinstance(value, list | tuple) else [value]
        for v in values:
            if isinstance(v, int | float) and not isinstance(v, bool) and not math.isfinite(v):
                raise ConfigError(f"gain {name} must be finite, got {value!r}")
