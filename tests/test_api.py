"""The public Python API (issue 18): ``import armservo`` alone runs a scenario, reads its
summary and signals and builds a controller, as the README's "Python API" shows."""

from __future__ import annotations

import contextlib
import io
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import armservo

README = Path(__file__).resolve().parents[1] / "README.md"
HEAVY = ("numpy", "pinocchio", "numba", "cv2", "scipy", "matplotlib", "meshcat", "dask")


def _readme_example() -> str:
    text = README.read_text()
    section = text[text.index("## Python API\n"):]
    section = section[:section.index("\n## ", 1)]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_the_readme_example_runs_with_import_armservo_alone(tmp_path, monkeypatch):
    code = _readme_example()
    assert "duration=2.0" in code and "from armservo" not in code
    assert [ln for ln in code.splitlines() if ln.startswith("import ")] == ["import armservo"]
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    with contextlib.redirect_stdout(io.StringIO()) as printed:
        exec(code.replace("duration=2.0", "duration=0.2"), ns)
    run, signals = ns["run"], ns["signals"]
    assert isinstance(run, armservo.Run)
    assert run.folder == (tmp_path / "runs" / "api-example").resolve()
    assert run.status in ("converged", "finished") and run.summary["ticks"] == 201
    assert run.converged == (run.status == "converged")
    assert signals["t"].shape == (201,) and signals["p"].shape == (201, 4, 2)
    assert np.allclose(ns["out"].twist, signals["twist"][0], rtol=0, atol=1e-9)  # fresh law
    assert printed.getvalue().startswith(run.status)
    again = armservo.Run.open(run.folder)
    assert again.summary == run.summary
    assert np.array_equal(again.signals["p"], signals["p"])


def test_the_public_names_resolve_and_none_is_shadowed_by_a_submodule():
    submodules = {m.name for m in pkgutil.iter_modules(armservo.__path__)}
    public = [n for n in armservo.__all__ if n != "__version__"]
    assert not set(public) & submodules
    for name in public:
        assert getattr(armservo, name) is not None
        assert name in dir(armservo)
    assert issubclass(armservo.ArmservoError, Exception)
    assert armservo.load_signals is __import__("armservo.sim.record").sim.record.load_signals
    with pytest.raises(AttributeError):
        armservo.no_such_name  # noqa: B018


def test_the_api_and_the_scenario_names_import_nothing_heavy():
    code = ("import armservo, sys; n = armservo.scenario_names(); armservo.Run;"
            "armservo.ArmservoError; assert 'ch3-tracking' in n;"
            f"print(','.join(m for m in {HEAVY!r} if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == ""


def test_an_unknown_scenario_is_refused_by_every_entry_point(tmp_path):
    for call in (lambda: armservo.run("ch3-trackin", out=tmp_path / "a"),
                 lambda: armservo.build_controller("ch3-trackin")):
        with pytest.raises(armservo.ArmservoError, match="unknown scenario"):
            call()
    assert not (tmp_path / "a").exists()


def test_run_sweep_checks_a_spec_and_compare_controllers_refuses_before_running(tmp_path):
    spec = Path(__file__).resolve().parents[1] / "examples" / "sweeps" / "smoke.toml"
    res = armservo.run_sweep(spec, out=tmp_path / "sweep", dry_run=True, progress=False)
    assert (res["status"], res["runs"], res["ran"]) == (0, 16, 0)
    with pytest.raises(armservo.ArmservoError, match="unknown controller"):
        armservo.compare_controllers("ch3-tracking", ["hu", "lqr"], out=tmp_path / "cmp")
    assert not (tmp_path / "cmp").exists()
