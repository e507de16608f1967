"""The stress trials of scripts/stress.py at small counts: every count must be 0."""

import pytest

from armservo.stress.closed_loop import closed_loop_runs, fault_trials


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_random_closed_loop_runs_hold_every_guarantee(robot):
    r = closed_loop_runs(robot, 3, seed=7)
    assert r["ticks"] > 0, r
    for key in ("violations", "untyped_errors", "nan_outputs", "lost_data"):
        assert r[key] == 0, (key, r["examples"])


def test_interrupt_and_disk_trials_lose_nothing():
    r = fault_trials(2, 2, seed=5)
    assert r["interrupt_trials"] == 2
    for key in ("violations", "untyped_errors", "nan_outputs", "lost_data"):
        assert r[key] == 0, (key, r["examples"])
