"""The run options are one table: argparse, the domain checks, the sweep's parameter
checks and the README's option lists all come from :data:`armservo.options.RUN_OPTIONS`."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from armservo.options import COMPARE, OPTION, RUN, RUN_OPTIONS, SWEEP, options_for

ROOT = Path(__file__).resolve().parents[1]


def test_the_readme_option_lists_are_generated_from_the_table():
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "readme_options.py"),
                        "--check"], capture_output=True, text=True, cwd=ROOT,
                       env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert r.returncode == 0, r.stderr
    readme = (ROOT / "README.md").read_text()
    for o in options_for(RUN):
        assert o.flag in readme.split("<!-- commands:end -->")[0]
    for o in options_for(SWEEP):
        assert f"`{o.name}`" in readme or o.type == "gains"


def test_the_parsers_and_the_sweep_take_their_options_from_the_table():
    from armservo.cli import build_parser
    from armservo.run_limits import DOMAINS
    from armservo.scenarios.baselines import CONTROLLERS
    from armservo.sim.sensor import FEATURE_MODES
    from armservo.sweep.params import OPTIONS

    sub = next(a for a in build_parser()._actions if a.dest == "command").choices
    flags = {c: {s for a in sub[c]._actions for s in a.option_strings} for c in sub}
    for o in RUN_OPTIONS:
        assert (o.flag in flags["run"]) == (RUN in o.scope)
        assert (o.flag in flags["compare"]) == (COMPARE in o.scope)
    assert set(OPTIONS) == {o.name for o in options_for(SWEEP)} - {"gains"}
    assert DOMAINS["pixel_noise"] is OPTION["pixel_noise"].domain
    assert OPTION["controller"].choices == CONTROLLERS
    assert OPTION["features"].choices == FEATURE_MODES
    args = build_parser().parse_args(["run", "ch3-tracking"])
    for o in options_for(RUN):
        want = False if o.type == "bool" else o.default  # a switch is off by default
        assert getattr(args, o.dest) == want, o.name


def test_domains_read_the_same_in_every_message():
    from armservo.options import Domain

    assert OPTION["pixel_noise"].describe() == "a number in [0, 100] px"
    assert OPTION["seed"].describe() == "an integer in [0, 4294967295]"
    assert OPTION["duration"].describe() == "a finite number > 0 s"
    assert OPTION["quaternion_sign"].describe() == "one of 1, -1"
    d = Domain(0.0, 1.0, lo_in=False)
    assert d.contains(1.0) and not d.contains(0.0) and not d.contains(True)
    assert not d.contains(float("nan")) and not d.contains("0.5")
