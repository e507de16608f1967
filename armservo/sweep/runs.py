"""The runs of a sweep spec: their expansion (grid, then random samples), identity
(:func:`run_identity`), noise seeds, ``armservo run`` arguments, and their validation
by the real parser and each scenario before anything runs (:func:`validate_runs`).
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import json
import math
import shlex
from dataclasses import dataclass
from pathlib import Path

from armservo.errors import ConfigError
from armservo.sweep.limits import SweepSpecError, count_runs
from armservo.sweep.params import OPTIONS

__all__ = ["Run", "canon", "expand", "run_identity", "derived_seed", "run_argv",
           "parse_run_args", "run_kwargs", "validate_runs"]


def canon(v) -> str:
    """The canonical JSON of a value (sorted keys, no spaces): identities and duplicates."""
    return json.dumps(v, sort_keys=True, separators=(",", ":"))


@dataclass(frozen=True)
class Run:
    """One run of a sweep.

    Attributes
    ----------
    index : int
        Its place in the sweep's expansion (grid order, then random samples).
    run_id : str
        Hash of ``scenario`` and ``options`` (:func:`run_identity`).
    scenario : str
    options : dict
        Every run option, defaults included; ``gains`` a dict.
    argv : list of str
        ``armservo run`` arguments that reproduce it.
    robot_label : str
        The robot (``"free-flying"`` on free-flying scenarios).
    """

    index: int
    run_id: str
    scenario: str
    options: dict
    argv: tuple
    robot_label: str

    @property
    def command(self) -> str:
        """The ``armservo run`` command line of this run (headless, as it ran)."""
        return "armservo run " + shlex.join(self.argv) + " --headless"


# --- expansion ---------------------------------------------------------------------------

def run_identity(scenario: str, options: dict) -> str:
    """A run's id: 16 hex digits of the sha256 of its canonical JSON."""
    text = canon({"scenario": scenario, "options": options})
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def derived_seed(scenario: str, options: dict) -> int:
    """The noise seed of a run whose spec fixes none: from its other options."""
    rest = {k: v for k, v in options.items() if k != "seed"}
    text = "seed:" + canon({"scenario": scenario, "options": rest})
    return int(hashlib.sha256(text.encode()).hexdigest()[:8], 16) & 0x7FFFFFFF


def _samples(random: dict) -> list[dict]:
    import numpy as np

    rng = np.random.default_rng(random["seed"])
    out = []
    for _ in range(random["count"]):
        s = {}
        for k, (dist, args) in random["params"].items():  # sorted: order-proof
            if dist == "uniform":
                x = float(rng.uniform(*args))
            elif dist == "loguniform":
                x = float(math.exp(rng.uniform(math.log(args[0]), math.log(args[1]))))
            elif dist == "int":
                x = int(rng.integers(int(args[0]), int(args[1]) + 1))
            else:
                x = args[int(rng.integers(len(args)))]
            if not k.startswith("gains.") and OPTIONS[k].type == "float":
                x = float(x)
            s[k] = x
        out.append(s)
    return out


def expand(spec) -> list[Run]:
    """Every run of ``spec`` (a :class:`~armservo.sweep.spec.SweepSpec`), in order (grid
    order, then the random samples).

    Raises
    ------
    SweepTooLargeError
        More than :data:`~armservo.sweep.spec.MAX_RUNS` runs (counted first).
    SweepSpecError
        Two runs with the same options.
    """
    from armservo.scenarios.catalog import CATALOG

    count_runs(spec.axes, spec.random)
    keys = list(spec.axes)
    samples = _samples(spec.random) if spec.random else [{}]
    runs, ids = [], {}
    for combo in itertools.product(*(spec.axes[k] for k in keys)):
        for sample in samples:
            values = dict(zip(keys, combo, strict=True)) | sample
            scen = values.pop("scenario")
            opts = {k: o.default for k, o in OPTIONS.items()}
            opts.update({k: v for k, v in spec.fixed.items() if k != "gains"})
            gains = dict(spec.fixed["gains"])
            for k, v in values.items():
                if k.startswith("gains."):
                    gains[k[6:]] = v
                else:
                    opts[k] = v
            opts["gains"] = dict(sorted(gains.items()))
            if "seed" not in spec.fixed and "seed" not in values:
                opts["seed"] = derived_seed(scen, opts)
            rid = run_identity(scen, opts)
            if rid in ids:
                raise SweepSpecError(f"runs {ids[rid]} and {len(runs)} have the same options")
            ids[rid] = len(runs)
            kind = CATALOG[scen].kind
            label = opts["robot"] or ("ur5" if kind == "arm" else "free-flying")
            runs.append(Run(len(runs), rid, scen, opts, tuple(run_argv(scen, opts)),
                            Path(label).stem if label.endswith(".toml") else label))
    return runs


def _num(x) -> str:
    return repr(float(x)) if isinstance(x, float) else str(x)


def run_argv(scenario: str, options: dict) -> list[str]:
    """``armservo run`` arguments of a run: the options that differ from the CLI's
    defaults, and ``--seed`` always."""
    argv = [scenario]
    for k, opt in OPTIONS.items():
        v = options[k]
        if opt.type == "bool":  # a switch: --no-NAME, or --NAME
            if v != opt.default:
                argv.append(opt.flag)
            continue
        if v is None or (v == opt.default and k != "seed"):
            continue
        s = _num(v)
        argv += [f"{opt.flag}={s}"] if s.startswith("-") else [opt.flag, s]
    for g, v in options["gains"].items():
        s = ",".join(_num(x) for x in v) if isinstance(v, list) else _num(v)
        argv += ["--gain", f"{g}={s}"]
    return argv


# --- validation ------------------------------------------------------------------------------
@functools.cache
def _parser():
    """The ``armservo run`` parser, built once (a parse does not change it)."""
    from armservo.run_parser import build_run_parser

    return build_run_parser()


def parse_run_args(argv) -> object:
    """``argv`` parsed by the ``armservo run`` parser (as the command would be).

    Raises
    ------
    SweepSpecError
        The parser refuses it.
    """
    import contextlib
    import io

    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            return _parser().parse_args(list(argv))
    except SystemExit:
        raise SweepSpecError(f"armservo run refuses {shlex.join(argv)}: "
                             f"{err.getvalue().strip()}") from None


def run_kwargs(args) -> dict:
    """``run_scenario`` keywords of parsed ``armservo run`` arguments, as the CLI passes
    them (output, viewer and progress options excluded)."""
    from armservo.run_parser import run_options

    return {**run_options(args), "controller": args.controller}


def validate_runs(spec) -> list[Run]:
    """Every run of ``spec``, each parsed as its command and validated by its scenario
    (each distinct option set once) before anything runs.

    Raises
    ------
    SweepSpecError
        A run its scenario refuses (the message names the run and its command).
    """
    from armservo.input_files import check_scene_file
    from armservo.robot.config import load_robot_config
    from armservo.runner import freeze_gains
    from armservo.scenarios import REGISTRY, ScenarioOptions

    runs = spec.runs()
    robots: dict = {}
    scenes: set = set()
    seen: set = set()
    for run in runs:
        scene = run.options["scene"]
        if scene is not None and scene not in scenes:
            check_scene_file(scene, SweepSpecError)
            scenes.add(scene)
        r = run.options["robot"]
        if r is not None and r not in robots:
            try:
                robots[r] = load_robot_config(r)
            except ConfigError as err:
                raise SweepSpecError(f"robot {r!r}: {err}") from err
        args = parse_run_args(list(run.argv))
        kw = run_kwargs(args)
        gains = kw.pop("gains")
        opts = ScenarioOptions(**{k: v for k, v in kw.items()}, gains=freeze_gains(gains))
        key = (run.scenario, opts)
        if key in seen:
            continue
        seen.add(key)
        try:
            REGISTRY[run.scenario].validate(opts)
        except ConfigError as err:
            raise SweepSpecError(f"run {run.index} ({run.command}): {type(err).__name__}: "
                                 f"{err}") from err
    return runs
