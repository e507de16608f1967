"""The public Python API, re-exported by :mod:`armservo` (``armservo.run``, ...).

Thin wrappers over the modules that do the work: :func:`run` over
:func:`armservo.runner.run_scenario`, :func:`compare_controllers` over
:func:`armservo.compare.compare`, :func:`build_controller` over
:meth:`armservo.scenarios.model.Scenario.build`. (``compare`` and ``sweep`` would be
shadowed by the submodules :mod:`armservo.compare` and :mod:`armservo.sweep` once
imported, hence ``compare_controllers`` and ``run_sweep``.) Each imports what it needs
when called: importing this module imports nothing heavy.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Run", "run", "compare_controllers", "build_controller", "scenario_names"]


@dataclass
class Run:
    """One run's result: its summary and its folder; the signals load on first use.

    Attributes
    ----------
    summary : dict
        The summary written to ``summary.json`` (keys in the README's run-folder table).
    folder : pathlib.Path
        The run folder.
    """

    summary: dict
    folder: Path
    _signals: dict | None = field(default=None, init=False, repr=False, compare=False)

    @classmethod
    def open(cls, folder: str | Path) -> Run:
        """A finished run's folder, read back (its ``summary.json``).

        Raises
        ------
        OSError
            No readable ``summary.json`` there.
        """
        folder = Path(folder)
        return cls(json.loads((folder / "summary.json").read_text()), folder)

    @property
    def status(self) -> str:
        """``"converged"``, ``"finished"``, ``"stopped: ..."``, ``"infeasible: ..."``,
        ``"interrupted"``, ..."""
        return self.summary["status"]

    @property
    def converged(self) -> bool:
        """The run ended within the scenario's convergence threshold."""
        return self.status == "converged"

    @property
    def signals(self) -> dict:
        """Every signal, one row per tick (see :func:`armservo.sim.record.load_signals`);
        loaded once."""
        if self._signals is None:
            from armservo.sim.record import load_signals

            self._signals = load_signals(self.folder)
        return self._signals


def _sensor(sensor):
    """A :class:`~armservo.sim.sensor.SensorOptions` from itself, a dict of its fields, or
    None."""
    if sensor is None or not isinstance(sensor, dict):
        return sensor
    from armservo.sim.sensor import SensorOptions

    return SensorOptions(**sensor)


def run(scenario: str, *, robot: str | Path | None = None, duration: float | None = None,
        out: str | Path | None = None, controller: str = "hu", gains: dict | None = None,
        sensor=None, **options) -> Run:
    """Build, run and record one scenario (headless unless ``headless=False``).

    Parameters
    ----------
    scenario : str
        A name of :func:`scenario_names`.
    robot : str or path, optional
        A shipped robot name or a robot TOML (arm scenarios; default ``ur5``).
    duration : float, optional
        Seconds; the scenario's default when None.
    out : path, optional
        The run folder, new or empty (default a fresh ``runs/<scenario>/<time>``).
    controller : str
        ``"hu"`` (the scenario's own law) or a baseline: ``"ibvs"``, ``"pbvs"``, ``"2.5d"``.
    gains : dict, optional
        The law's gains by name, e.g. ``{"K_v": 6.0}``.
    sensor : SensorOptions or dict, optional
        How the camera measures, e.g. ``{"pixel_noise": 0.5, "fps": 30}``.
    **options
        The other options of :func:`armservo.runner.run_scenario` (``dt``, ``replay``,
        ``progress``, ``overwrite``, ``start_scale``, ``resolver``, ...).

    Returns
    -------
    Run
        Also for a run that stopped or was infeasible (its ``status`` says why).

    Raises
    ------
    ConfigError, OutputError, RunInterrupted
        As :func:`armservo.runner.run_scenario`.
    """
    from armservo.runner import run_scenario

    summary = run_scenario(scenario, robot=None if robot is None else str(robot),
                           duration=duration, out=out, controller=controller, gains=gains,
                           sensor=_sensor(sensor), **options)
    return Run(summary, Path(summary["folder"]))


def compare_controllers(scenario: str, controllers=None, out: str | Path | None = None,
                        **options):
    """Run one scenario with several controllers, side by side.

    Parameters
    ----------
    scenario : str
        A name of :func:`scenario_names` whose rig takes the baselines.
    controllers : sequence of str, optional
        Default all: ``"hu"``, ``"ibvs"``, ``"pbvs"``, ``"2.5d"``.
    out : path, optional
        The comparison folder (default a fresh ``runs/compare/<scenario>/<time>``).
    **options
        As :func:`run` (``sensor`` may be a dict), the same for every controller, and
        ``overwrite``, ``verbose``.

    Returns
    -------
    armservo.compare.Comparison
        ``rows`` (one per controller), ``folder``, ``files``, ``warnings``.
    """
    from armservo.compare import compare as _compare

    if "sensor" in options:
        options["sensor"] = _sensor(options["sensor"])
    return _compare(scenario, controllers, out, **options)


def build_controller(scenario: str, *, robot: str | Path | None = None,
                     controller: str = "hu", gains: dict | None = None, sensor=None,
                     progress: bool = False, **options):
    """A scenario's controller, built as a run builds it (the teaching phase included).

    Parameters
    ----------
    scenario : str
        A name of :func:`scenario_names`.
    robot, controller, gains, sensor
        As :func:`run`.
    progress : bool
        Show the teaching phase's progress bar.
    **options
        Fields of :class:`armservo.scenarios.ScenarioOptions` (``duration``, ``dt``,
        ``start_scale``, ``calibration_error``, ...).

    Returns
    -------
    Controller
        Pixels in, a body twist out: ``controller.update(p, t, dt)`` gives a
        :class:`~armservo.control.base.ServoOutput`.

    Raises
    ------
    UnknownScenarioError, ConfigError, FeasibilityError
        Unknown scenario, invalid options, a scenario that cannot run on this robot.
    """
    from armservo.run_limits import check_run_options
    from armservo.runner import freeze_gains
    from armservo.scenarios import REGISTRY, ScenarioOptions, check_scenario

    check_scenario(scenario)
    for key in ("scene", "desired_video"):  # the options hold them as text
        if options.get(key) is not None:
            options[key] = str(options[key])
    opts = ScenarioOptions(robot=None if robot is None else str(robot),
                           controller=controller, gains=freeze_gains(gains),
                           sensor=_sensor(sensor), **options)
    spec = REGISTRY[scenario]
    check_run_options(spec.default_duration if opts.duration is None else opts.duration,
                      opts.dt, opts.sensor, motion_scale=opts.motion_scale,
                      start_scale=opts.start_scale,
                      calibration_error=opts.calibration_error, gains=opts.gains)
    spec.validate(opts)
    return spec.build(opts, progress=progress).controller


def scenario_names() -> list[str]:
    """The scenario names, sorted (no heavy import)."""
    from armservo.scenarios.catalog import CATALOG

    return sorted(CATALOG)
