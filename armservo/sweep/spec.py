"""Sweep specs: a TOML file naming a scenario and the run options to vary.

Format::

    [sweep]
    scenario = "arm-regulation"        # or scenarios = ["arm-tracking", ...]
    robots = ["ur5", "panda"]          # optional (arm scenarios), an axis of the sweep
    controllers = ["hu", "ibvs"]       # optional (default "hu"), an axis of the sweep
    duration = 2.0                     # any run option, fixed for every run (below)
    gains = {K_v = 6.0}                # fixed gains ("gains.K_v" = 6.0 also works)
    seed = "per-run"                   # the noise seed: per-run (default) or an integer
    record = ["final_pixel_error_px"]  # summary keys recorded per run
    success = "converged"              # or "final_pixel_error_px <= 1 and ...", "completed"
    keep_runs = false                  # keep DIR/runs/<run_id> (with plots; no replay)
    name = "basin"                     # default: the file's stem

    [grid]                             # the cartesian product of these lists
    start_scale = [0.5, 1.0, 2.0]
    "gains.K_v" = [2.0, 4.0]           # vector gains as lists of lists

    [random]                           # count samples (x the grid), drawn with seed
    seed = 1                           # the sampler's seed (not the noise seed)
    count = 16
    start_scale = {uniform = [0.0, 2.0]}   # also loguniform, int = [lo, hi], choice = [...]

Run options: those of :data:`armservo.options.RUN_OPTIONS` whose scope holds the sweep
(:data:`armservo.sweep.params.OPTIONS`, each checked against its type and domain there),
and ``gains.NAME``. Relative paths (scene, desired video, robot TOML) are relative to
the spec's folder. The per-run noise seed is derived from the run's other options
(:func:`armservo.sweep.runs.derived_seed`), so adding values to a grid leaves the other
runs (and their ids) unchanged.

A spec is checked completely before anything runs: unknown tables, keys and parameters,
values outside an option's domain, empty grids, bad random ranges and counts are a
:class:`~armservo.sweep.limits.SweepSpecError`; the success criterion is read by
:mod:`armservo.sweep.success`; then every distinct run is parsed with the ``armservo run``
argument parser and validated by its scenario (``Scenario.validate``), so a gain the
law does not have, or an option the scenario refuses, fails here too.

Each run is identified by ``run_id``, a short sha256 of the canonical JSON of its
scenario and of every run option, defaults included (:func:`armservo.sweep.runs.run_identity`).

Limits: a sweep holds at most :data:`MAX_RUNS` runs (100,000), counted from the sizes of
its axes and ``count`` before any run is expanded (:class:`SweepTooLargeError`). A
``name`` is one plain folder name (letters, digits, ``_ . + -`` and spaces, at most 100
characters, not starting with a dot): no path. ``scene`` and ``desired_video`` must exist.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from armservo.sweep.limits import (
    MAX_RUNS,
    SweepSpecError,
    SweepTooLargeError,
    count_runs,
    not_huge,
)
from armservo.sweep.params import (
    KEY,
    OPTIONS,
    check_gain,
    check_param,
    check_value,
    flat_gains,
    parse_random,
    taken,
    unknown,
)
from armservo.sweep.runs import canon, expand
from armservo.sweep.success import Success, parse_success

__all__ = ["SweepSpecError", "SweepTooLargeError", "SweepSpec", "OPTIONS", "DEFAULT_RECORD",
           "MAX_RUNS", "load_spec", "spec_from_dict", "Success", "canon", "check_name",
           "count_runs"]

DEFAULT_RECORD = ("final_pixel_error_px", "max_pixel_error_px", "final_rotation_error",
                  "final_translation_error", "duration_s")
"""The summary keys recorded when a spec gives no ``record``."""

_RESERVED = {"run_id", "index", "scenario", "robot", "controller", "seed", "status",
             "outcome", "success", "error", "version", "command", "options", "run_dir",
             "wall_s", "finished_at", "traceback"}
_NAME = re.compile(r"^\w[\w .+-]{0,99}$")


def check_name(name) -> str:
    """``name`` if it is a plain folder name (see the module docstring).

    Raises
    ------
    SweepSpecError
        A path (``/``, ``..``), an empty, hidden or too long name, or other characters.
    """
    if not isinstance(name, str) or not _NAME.fullmatch(name) or name != name.strip():
        raise SweepSpecError(
            f"name must be a plain folder name (letters, digits, '_', '.', '+', '-' and "
            f"spaces, at most 100 characters, no path), got {name!r} (the default is the "
            "spec file's name; the default folder runs/sweep/NAME)")
    return name


@dataclass
class SweepSpec:
    """A parsed sweep spec (see :func:`load_spec`).

    Attributes
    ----------
    name : str
    scenarios : tuple of str
    fixed : dict
        Options fixed for every run (``gains`` a dict).
    axes : dict
        Varied parameter -> list of values, in order: ``scenario``, ``robot``,
        ``controller`` (when a list is given), then ``[grid]``.
    random : dict or None
        ``{"seed": int, "count": int, "params": {name: (dist, args)}}``.
    record : tuple of str
        Summary keys recorded per run.
    keep_runs : bool
    success : Success
    source : str
        The TOML text (copied beside the results).
    base : Path
        Folder against which relative paths of the spec resolve.
    """

    name: str
    scenarios: tuple
    fixed: dict
    axes: dict
    random: dict | None
    record: tuple
    keep_runs: bool
    success: Success
    source: str = ""
    base: Path = field(default_factory=Path.cwd)
    _runs: list | None = None

    @property
    def varied(self) -> list[str]:
        """The parameters that take more than one value, in table order."""
        out = [k for k, v in self.axes.items() if len({canon(x) for x in v}) > 1]
        if self.random:
            out += list(self.random["params"])
        return out

    @property
    def grid_params(self) -> list[str]:
        """The varied ``[grid]`` parameters (not scenario, robot or controller)."""
        return [k for k in self.varied if k in self.axes
                and k not in ("scenario", "robot", "controller")]

    def runs(self) -> list:  # of armservo.sweep.runs.Run
        """Every run, in order (computed once).

        Raises
        ------
        SweepSpecError
            Two runs with the same options (duplicate values).
        """
        if self._runs is None:
            self._runs = expand(self)
        return self._runs


# --- parsing ---------------------------------------------------------------------------
def load_spec(path: str | Path) -> SweepSpec:
    """Read and check a sweep spec.

    Parameters
    ----------
    path : str or Path
        The TOML file.

    Returns
    -------
    SweepSpec

    Raises
    ------
    SweepSpecError
        The file is missing, not TOML, or invalid (see :func:`spec_from_dict`).
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as err:
        raise SweepSpecError(f"cannot read the sweep spec {p}: {err}") from err
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SweepSpecError(f"{p}: invalid TOML: {err}") from err
    try:
        return spec_from_dict(data, base=p.resolve().parent, name=p.stem, source=text)
    except SweepSpecError as err:
        raise type(err)(f"{p}: {err}") from err  # the same type (SweepTooLargeError)


def spec_from_dict(data: dict, base: str | Path | None = None, name: str = "sweep",
                   source: str = "") -> SweepSpec:
    """Check a spec given as the dict of its TOML.

    Parameters
    ----------
    data : dict
        Tables ``[sweep]`` (required), ``[grid]``, ``[random]``.
    base : path, optional
        Folder of relative paths (scene, desired video, robot TOML); default the
        working directory.
    name : str
        The sweep's name when ``[sweep]`` has none.
    source : str
        The TOML text.

    Returns
    -------
    SweepSpec

    Raises
    ------
    SweepSpecError
        An unknown table, key, parameter, scenario or distribution; a value outside its
        option's domain; an empty grid; a bad random range, seed or count.
    """
    from armservo.errors import UnknownScenarioError
    from armservo.scenarios.catalog import check_scenario

    base = Path(base).resolve() if base is not None else Path.cwd()
    extra = set(data) - {"sweep", "grid", "random"}
    if extra:
        raise SweepSpecError(f"unknown table(s) {sorted(extra)}; a spec has [sweep], [grid] "
                             "and [random]")
    sw = data.get("sweep")
    if not isinstance(sw, dict):
        raise SweepSpecError("a spec needs a [sweep] table naming the scenario")
    sw = dict(sw)
    # scenario(s)
    if ("scenario" in sw) == ("scenarios" in sw):
        raise SweepSpecError("[sweep] needs scenario = NAME or scenarios = [NAMES] (one)")
    scen = sw.pop("scenario", None)
    scens = [scen] if scen is not None else sw.pop("scenarios")
    if not isinstance(scens, list) or not scens or not all(isinstance(s, str) for s in scens):
        raise SweepSpecError(f"scenarios must be a non-empty list of names, got {scens!r}")
    for s in scens:
        try:
            check_scenario(s)
        except UnknownScenarioError as err:
            raise SweepSpecError(str(err)) from None
    sw.pop("scenarios", None)
    name = check_name(sw.pop("name", name))
    record = sw.pop("record", list(DEFAULT_RECORD))
    if not isinstance(record, list) or not all(isinstance(k, str) and KEY.match(k)
                                               for k in record):
        raise SweepSpecError(f"record must be a list of summary keys, got {record!r}")
    keep = sw.pop("keep_runs", False)
    if not isinstance(keep, bool):
        raise SweepSpecError(f"keep_runs must be true or false, got {keep!r}")
    success = parse_success(sw.pop("success", "converged"))
    record = [k for k in dict.fromkeys(record + list(success.keys)) if k != "status"]
    bad = sorted(set(record) & _RESERVED)
    if bad:
        raise SweepSpecError(f"record: {bad} are columns of every row already; remove them")

    axes: dict[str, list] = {"scenario": scens}
    for key, opt in (("robots", "robot"), ("controllers", "controller")):
        if key in sw:
            vals = sw.pop(key)
            if not isinstance(vals, list) or not vals:
                raise SweepSpecError(f"{key} must be a non-empty list, got {vals!r}")
            not_huge(key, vals)
            if opt in sw:
                raise SweepSpecError(f"[sweep] gives both {key} and {opt}; give one")
            axes[opt] = [check_value(opt, v, base) for v in vals]

    fixed: dict = {}
    gains = sw.pop("gains", {})
    if not isinstance(gains, dict):
        raise SweepSpecError(f"gains must be a table of NAME = VALUE, got {gains!r}")
    fixed_gains = {g: check_gain(g, v) for g, v in gains.items()}
    for k, v in sw.items():
        if k.startswith("gains."):
            fixed_gains[k[6:]] = check_gain(k[6:], v)
        elif k == "seed" and v == "per-run":
            continue  # the default: derived from each run's options
        elif k in OPTIONS:
            fixed[k] = check_value(k, v, base)
        else:
            raise SweepSpecError(unknown(k, "[sweep]"))
    fixed["gains"] = fixed_gains

    grid = data.get("grid")
    if grid is not None:
        if not isinstance(grid, dict) or not grid:
            raise SweepSpecError("[grid] is empty: give each parameter a list of values, "
                                 "or remove the table")
        for k, vals in flat_gains(grid, "[grid]").items():
            taken(k, fixed, axes)
            if not isinstance(vals, list) or not vals:
                raise SweepSpecError(f"[grid] {k}: give a non-empty list of values, got "
                                     f"{vals!r}")
            not_huge(f"[grid] {k}", vals)
            axes[k] = [check_param(k, v, base) for v in vals]
    rnd = data.get("random")
    random = None
    if rnd is not None:
        random = parse_random(rnd, fixed, axes, base)
    count_runs(axes, random)  # before anything is expanded
    for k, vals in axes.items():
        seen: set = set()
        for v in vals:
            c = canon(v)
            if c in seen:
                raise SweepSpecError(f"{k}: the value {v!r} is given twice")
            seen.add(c)
    return SweepSpec(name=name, scenarios=tuple(scens), fixed=fixed, axes=axes,
                     random=random, record=tuple(record), keep_runs=keep, success=success,
                     source=source, base=base)
