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

Run options (:data:`OPTIONS`, the ``armservo run`` flags): ``robot``, ``duration``,
``dt``, ``solver``, ``resolver``, ``secondary``, ``scene``, ``features``, ``fps``,
``latency``, ``pixel_noise``, ``image_noise``, ``seed``, ``desired_video``,
``collision``, ``controller``, ``start_scale``, ``calibration_error``,
``quaternion_sign``, ``motion_scale`` and ``gains.NAME``. Relative paths (scene,
desired video, robot TOML) are relative to the spec's folder. The per-run noise seed
is derived from the run's other options (:func:`armservo.sweep.runs.derived_seed`), so
adding values to a grid leaves the other runs (and their ids) unchanged.

A spec is checked completely before anything runs: unknown tables, keys and parameters,
values outside an option's domain, empty grids, bad random ranges and counts are a
:class:`SweepSpecError`; then every distinct run is parsed with the ``armservo run``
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

import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from armservo.errors import ConfigError, WorkLimitError
from armservo.scenarios.baselines import CONTROLLERS

__all__ = ["SweepSpecError", "SweepTooLargeError", "SweepSpec", "Opt", "OPTIONS",
           "DEFAULT_RECORD", "MAX_RUNS", "load_spec", "spec_from_dict", "Success", "canon",
           "check_name", "count_runs"]

MAX_RUNS = 100_000
"""Runs per sweep: a spec that asks for more is refused before anything is expanded."""


class SweepSpecError(ConfigError):
    """A sweep spec is invalid: found before any run starts."""


class SweepTooLargeError(SweepSpecError, WorkLimitError):
    """A spec asks for more than :data:`MAX_RUNS` runs (counted, not expanded)."""


@dataclass(frozen=True)
class Opt:
    """A run option a spec may fix or vary: its ``armservo run`` flag, type and domain."""

    flag: str
    kind: str  # "float", "int", "str", "bool"
    default: object = None
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    choices: tuple | None = None
    path: bool = False

    def describe(self) -> str:
        """The domain, for messages."""
        if self.choices is not None:
            return "one of " + ", ".join(map(repr, self.choices))
        if self.kind in ("float", "int"):
            lo = "" if self.lo is None else f"{'>' if self.lo_open else '>='} {self.lo:g}"
            hi = "" if self.hi is None else f"<= {self.hi:g}"
            rng = " and ".join(x for x in (lo, hi) if x)
            return f"{'an integer' if self.kind == 'int' else 'a finite number'}" + (
                f" {rng}" if rng else "")
        return "a boolean" if self.kind == "bool" else "a string"


_FEATURES = ("exact", "detect", "klt")


OPTIONS: dict[str, Opt] = {
    "robot": Opt("--robot", "str"),
    "duration": Opt("--duration", "float", None, lo=0.0, lo_open=True),
    "dt": Opt("--dt", "float", 1e-3, lo=0.0, hi=0.1, lo_open=True),
    "solver": Opt("--solver", "str", "daqp"),
    "resolver": Opt("--resolver", "str", None, choices=("pinocchio", "mink")),
    "secondary": Opt("--secondary", "str", None, choices=("posture", "margin", "none")),
    "scene": Opt("--scene", "str", None, path=True),
    "features": Opt("--features", "str", "exact", choices=_FEATURES),
    "fps": Opt("--fps", "float", None, lo=0.0, lo_open=True),
    "latency": Opt("--latency", "float", 0.0, lo=0.0),
    "pixel_noise": Opt("--pixel-noise", "float", 0.0, lo=0.0),
    "image_noise": Opt("--image-noise", "float", 0.0, lo=0.0),
    "seed": Opt("--seed", "int", 0, lo=0.0),
    "desired_video": Opt("--desired-video", "str", None, path=True),
    "collision": Opt("--no-collision", "bool", True),
    "controller": Opt("--controller", "str", "hu", choices=CONTROLLERS),
    "start_scale": Opt("--start-scale", "float", 1.0, lo=0.0),
    "calibration_error": Opt("--calibration-error", "float", None),
    "quaternion_sign": Opt("--quaternion-sign", "int", 1, choices=(1, -1)),
    "motion_scale": Opt("--motion-scale", "float", 1.0, lo=0.0, lo_open=True),
}
"""The run options (``armservo run`` flags) a spec may fix or vary, plus ``gains.NAME``."""

DEFAULT_RECORD = ("final_pixel_error_px", "max_pixel_error_px", "final_rotation_error",
                  "final_translation_error", "duration_s")
"""The summary keys recorded when a spec gives no ``record``."""

_META = {"name", "scenario", "scenarios", "robots", "controllers", "record", "keep_runs",
         "success"}
_DISTS = ("uniform", "loguniform", "int", "choice")
_RESERVED = {"run_id", "index", "scenario", "robot", "controller", "seed", "status",
             "outcome", "success", "error", "version", "command", "options", "run_dir",
             "wall_s", "finished_at", "traceback"}
_KEY = re.compile(r"^[A-Za-z_]\w*$")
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


def count_runs(axes: dict, random: dict | None) -> int:
    """The number of runs of ``axes`` and ``random`` (product of the axis sizes times
    ``count``), without expanding them.

    Raises
    ------
    SweepTooLargeError
        More than :data:`MAX_RUNS`.
    """
    sizes = [len(v) for v in axes.values()] + ([random["count"]] if random else [])
    n = math.prod(sizes)
    if n > MAX_RUNS:
        what = " x ".join(f"{len(v)} {k}" for k, v in axes.items() if len(v) > 1)
        if random:
            what += (" x " if what else "") + f"{random['count']:,} random samples"
        raise SweepTooLargeError(
            f"the spec asks for {n:,} runs ({what}); the limit is {MAX_RUNS:,} runs per "
            "sweep: split it into several specs")
    return n


@dataclass(frozen=True)
class Success:
    """The success criterion: ``converged``, ``completed`` (ran its whole duration) or
    comparisons of recorded metrics (``final_pixel_error_px <= 1``), joined by ``and``.
    A comparison implies ``completed``: runs that stopped, were infeasible or raised
    never succeed."""

    text: str
    terms: tuple

    @property
    def keys(self) -> tuple[str, ...]:
        """The metrics the criterion reads."""
        return tuple(t[0] for t in self.terms if len(t) == 3)

    def __call__(self, row: dict) -> bool:
        """Whether ``row`` (status and metrics) succeeded."""
        status = str(row.get("status") or "")
        done = status in ("converged", "finished")
        for t in self.terms:
            if t == ("converged",):
                ok = status == "converged"
            elif t == ("completed",):
                ok = done
            else:
                key, op, x = t
                v = row.get(key)
                ok = done and isinstance(v, int | float) and not isinstance(v, bool) \
                    and math.isfinite(v) and _OPS[op](v, x)
            if not ok:
                return False
        return True


_OPS = {"<=": lambda a, b: a <= b, "<": lambda a, b: a < b, ">=": lambda a, b: a >= b,
        ">": lambda a, b: a > b, "==": lambda a, b: a == b, "!=": lambda a, b: a != b}


def parse_success(text) -> Success:
    """A :class:`Success` from its spec text.

    Raises
    ------
    SweepSpecError
        Not ``converged``, ``completed`` or ``KEY OP NUMBER`` terms joined by ``and``.
    """
    if not isinstance(text, str) or not text.strip():
        raise SweepSpecError(f"success must be a string such as 'converged' or "
                             f"'final_pixel_error_px <= 1', got {text!r}")
    terms = []
    for part in re.split(r"\s+and\s+", text.strip()):
        m = re.fullmatch(r"([A-Za-z_]\w*)\s*(<=|>=|==|!=|<|>)\s*(\S+)", part.strip())
        if part.strip() in ("converged", "completed"):
            terms.append((part.strip(),))
            continue
        try:
            x = float(m.group(3)) if m else math.nan
        except ValueError:
            x = math.nan
        if m is None or not math.isfinite(x):
            raise SweepSpecError(
                f"success: cannot read {part.strip()!r}; give 'converged', 'completed' or "
                "'METRIC OP NUMBER' (OP one of <= < >= > == !=), joined by 'and'")
        terms.append((m.group(1), m.group(2), x))
    return Success(text.strip(), tuple(terms))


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
            from armservo.sweep.runs import expand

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
    from armservo.scenarios import REGISTRY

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
        if s not in REGISTRY:
            raise SweepSpecError(f"unknown scenario {s!r}; known: {', '.join(sorted(REGISTRY))}")
    sw.pop("scenarios", None)
    name = check_name(sw.pop("name", name))
    record = sw.pop("record", list(DEFAULT_RECORD))
    if not isinstance(record, list) or not all(isinstance(k, str) and _KEY.match(k)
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
            _not_huge(key, vals)
            if opt in sw:
                raise SweepSpecError(f"[sweep] gives both {key} and {opt}; give one")
            axes[opt] = [_check(opt, v, base) for v in vals]

    fixed: dict = {}
    gains = sw.pop("gains", {})
    if not isinstance(gains, dict):
        raise SweepSpecError(f"gains must be a table of NAME = VALUE, got {gains!r}")
    fixed_gains = {g: _check_gain(g, v) for g, v in gains.items()}
    for k, v in sw.items():
        if k.startswith("gains."):
            fixed_gains[k[6:]] = _check_gain(k[6:], v)
        elif k == "seed" and v == "per-run":
            continue  # the default: derived from each run's options
        elif k in OPTIONS:
            fixed[k] = _check(k, v, base)
        else:
            raise SweepSpecError(_unknown(k, "[sweep]"))
    fixed["gains"] = fixed_gains

    grid = data.get("grid")
    if grid is not None:
        if not isinstance(grid, dict) or not grid:
            raise SweepSpecError("[grid] is empty: give each parameter a list of values, "
                                 "or remove the table")
        for k, vals in _flat_gains(grid, "[grid]").items():
            _taken(k, fixed, axes)
            if not isinstance(vals, list) or not vals:
                raise SweepSpecError(f"[grid] {k}: give a non-empty list of values, got "
                                     f"{vals!r}")
            _not_huge(f"[grid] {k}", vals)
            axes[k] = [_check_param(k, v, base) for v in vals]
    rnd = data.get("random")
    random = None
    if rnd is not None:
        random = _parse_random(rnd, fixed, axes, base)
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


def _not_huge(where: str, vals: list) -> None:
    if len(vals) > MAX_RUNS:
        raise SweepTooLargeError(f"{where}: {len(vals):,} values; the limit is {MAX_RUNS:,} "
                                 "runs per sweep")


def _unknown(k: str, where: str) -> str:
    import difflib

    close = difflib.get_close_matches(k, list(OPTIONS) + sorted(_META), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return (f"{where}: unknown parameter {k!r}{hint}; run options: "
            f"{', '.join(OPTIONS)}, gains.NAME")


def _taken(k: str, fixed: dict, axes: dict) -> None:
    if k in fixed or k in axes or (k.startswith("gains.") and k[6:] in fixed["gains"]):
        raise SweepSpecError(f"{k} is given twice (fixed in [sweep], or varied in [grid] "
                             "or [random], or as robots/controllers); give it once")


def _flat_gains(table: dict, where: str) -> dict:
    """``gains = {K_v = [...]}`` (a TOML dotted key) as ``gains.K_v``."""
    out = {}
    for k, v in table.items():
        if k == "gains" and isinstance(v, dict):
            out.update({f"gains.{g}": x for g, x in v.items()})
        else:
            out[k] = v
    for k in out:
        if not (k in OPTIONS or (k.startswith("gains.") and _KEY.match(k[6:]))):
            raise SweepSpecError(_unknown(k, where))
    return out


def _check_gain(name: str, v):
    if not _KEY.match(name):
        raise SweepSpecError(f"gains: {name!r} is not a gain name")
    vals = v if isinstance(v, list) else [v]
    if not vals or not all(isinstance(x, int | float) and not isinstance(x, bool)
                           and math.isfinite(x) for x in vals):
        raise SweepSpecError(f"gains.{name}: give a finite number or a list of them, got {v!r}")
    return [float(x) for x in vals] if isinstance(v, list) else float(v)


def _check_param(k: str, v, base: Path):
    return _check_gain(k[6:], v) if k.startswith("gains.") else _check(k, v, base)


def _check(k: str, v, base: Path):
    """``v`` as option ``k``'s type, in its domain (ints as floats for float options)."""
    opt = OPTIONS[k]
    bad = SweepSpecError(f"{k} must be {opt.describe()}, got {v!r}")
    if opt.kind == "bool":
        if not isinstance(v, bool):
            raise bad
        return v
    if opt.kind == "str":
        if not isinstance(v, str) or not v:
            raise bad
        if opt.choices is not None and v not in opt.choices:
            raise bad
        if opt.path or k == "robot":
            p = Path(v).expanduser()
            p = p if p.is_absolute() else base / p
            if opt.path:
                if not (p.is_file() or (k == "desired_video" and p.is_dir())):
                    what = "file" if k == "scene" else "video file or folder of frames"
                    raise SweepSpecError(f"{k}: no such {what}: {p} (relative paths are "
                                         "relative to the spec's folder)")
                return str(p)
            return str(p) if p.suffix == ".toml" else v
        return v
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise bad
    if opt.kind == "int":
        if not float(v).is_integer():
            raise bad
        v = int(v)
    else:
        v = float(v)
    if opt.choices is not None and v not in opt.choices:
        raise bad
    if opt.lo is not None and (v < opt.lo or (opt.lo_open and v == opt.lo)):
        raise bad
    if opt.hi is not None and v > opt.hi:
        raise bad
    return v


def _parse_random(rnd, fixed: dict, axes: dict, base: Path) -> dict:
    if not isinstance(rnd, dict):
        raise SweepSpecError("[random] must be a table: seed, count and ranges")
    rnd = dict(rnd)
    seed, count = rnd.pop("seed", None), rnd.pop("count", None)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SweepSpecError(f"[random] seed (the sampler's) must be an integer >= 0, got "
                             f"{seed!r}")
    if isinstance(count, bool) or not isinstance(count, int) or count <= 0:
        raise SweepSpecError(f"[random] count must be an integer > 0, got {count!r}")
    count_runs(axes, {"count": count})  # the grid so far times count
    params = {}
    flat = _flat_gains(rnd, "[random]")
    if not flat:
        raise SweepSpecError("[random] gives no parameter to sample")
    for k, d in flat.items():
        _taken(k, fixed, axes)
        if not isinstance(d, dict) or len(d) != 1 or next(iter(d)) not in _DISTS:
            raise SweepSpecError(f"[random] {k}: give one of {{uniform = [lo, hi]}}, "
                                 f"{{loguniform = [lo, hi]}}, {{int = [lo, hi]}}, "
                                 f"{{choice = [values]}}; got {d!r}")
        dist, args = next(iter(d.items()))
        if not isinstance(args, list):
            raise SweepSpecError(f"[random] {k}: {dist} takes a list, got {args!r}")
        if dist == "choice":
            if not args:
                raise SweepSpecError(f"[random] {k}: choice needs at least one value")
            args = [_check_param(k, v, base) for v in args]
        else:
            if len(args) != 2 or not all(isinstance(x, int | float) and not isinstance(x, bool)
                                         and math.isfinite(x) for x in args):
                raise SweepSpecError(f"[random] {k}: {dist} takes [lo, hi] (finite numbers), "
                                     f"got {args!r}")
            lo, hi = args
            if not lo < hi:
                raise SweepSpecError(f"[random] {k}: invalid range [{lo}, {hi}]: lo must be "
                                     "below hi")
            if dist == "loguniform" and lo <= 0:
                raise SweepSpecError(f"[random] {k}: loguniform needs lo > 0, got {lo}")
            if dist == "int" and not (float(lo).is_integer() and float(hi).is_integer()):
                raise SweepSpecError(f"[random] {k}: int takes integer bounds, got {args!r}")
            if k.startswith("gains."):
                pass  # any finite range
            elif OPTIONS[k].kind not in ("float", "int") or OPTIONS[k].choices is not None:
                raise SweepSpecError(f"[random] {k} is not a numeric range option: use "
                                     f"{{choice = [...]}}")
            else:
                for x in (lo, hi):  # both ends in the option's domain
                    try:
                        _check(k, x, base)
                    except SweepSpecError as err:
                        raise SweepSpecError(f"[random] {k}: invalid range [{lo}, {hi}]: "
                                             f"{err}") from None
            args = [float(lo), float(hi)]
        params[k] = (dist, args)
    return {"seed": seed, "count": count, "params": dict(sorted(params.items()))}


def canon(v) -> str:
    """The canonical JSON of a value (sorted keys, no spaces): identities and duplicates."""
    return json.dumps(v, sort_keys=True, separators=(",", ":"))
