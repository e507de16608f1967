"""Shared fixtures: every scenario run or build happens once per test session."""

from __future__ import annotations

import pytest

from armservo.runner import run_scenario
from armservo.scenarios import REGISTRY, ScenarioOptions
from armservo.sim.record import load_signals


class Run:
    """One recorded run: its summary, folder and signals."""

    def __init__(self, summary: dict, out):
        self.summary = summary
        self.out = out
        self.log = load_signals(out) if (out / "signals").is_dir() else {}


@pytest.fixture(scope="session")
def run_once(tmp_path_factory):
    """``run_once(name, **kwargs) -> Run``: runs a scenario (no replay) once per arguments."""
    cache: dict = {}

    def run(name: str, **kwargs) -> Run:
        key = (name, tuple(sorted(kwargs.items())))
        if key not in cache:
            out = tmp_path_factory.mktemp(name)
            cache[key] = Run(run_scenario(name, out=out, replay=False, progress=False,
                                          **kwargs), out)
        return cache[key]

    return run


@pytest.fixture(scope="session")
def built_once():
    """``built_once(name, **options) -> BuiltScenario``, built once per arguments (do not
    run it: run a fresh build instead)."""
    cache: dict = {}

    def build(name: str, **options):
        key = (name, tuple(sorted(options.items())))
        if key not in cache:
            cache[key] = REGISTRY[name].build(ScenarioOptions(**options))
        return cache[key]

    return build
