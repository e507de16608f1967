"""Shared fixtures: every scenario run or build happens once per test session."""

from __future__ import annotations

import os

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


_SCHEDULING = (os.sched_getscheduler(0), os.sched_getparam(0))  # the session's, at start


def _scheduling_check(when: str) -> None:
    now = (os.sched_getscheduler(0), os.sched_getparam(0))
    if now != _SCHEDULING:
        os.sched_setscheduler(0, *_SCHEDULING)
        pytest.fail(f"the thread's scheduling is {now} {when}, not {_SCHEDULING}")


@pytest.fixture(autouse=True)
def _scheduling_unchanged():
    """No test, and no fixture's teardown, may leave this process's thread at another
    scheduling policy: libfranka raises it to SCHED_FIFO 99 where it may (as root), and
    then every browser or worker started later inherits it and a busy one starves the
    test process of its CPU (the CI hang in the mesh renders). Restored, and the test
    fails (checked before each test too: a module fixture's teardown runs after)."""
    _scheduling_check("before this test")
    yield
    _scheduling_check("after this test")
