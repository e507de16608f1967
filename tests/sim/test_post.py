"""The post-step's per-tick numbers, computed as numpy over the whole log, equal the old
per-tick Python computation bit for bit."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from armservo.robot import load_robot
from armservo.sim.post import joint_limit_margins


def _margin_per_tick(robot, q: np.ndarray) -> float:
    """The plain transcription of the old per-tick computation (``joint_limit_margin``
    of one configuration, as the post-step called it for each logged row)."""
    b = robot.bounded_q_idx
    if len(b) == 0:
        return math.inf
    qb = np.asarray(q)[b]
    return float(min(np.min(qb - robot.q_min[b]), np.min(robot.q_max[b] - qb)))


def _configurations(robot, n: int = 500, seed: int = 3) -> np.ndarray:
    """Inside, outside and exactly at the limits, and rows with NaNs."""
    rng = np.random.default_rng(seed)
    lo, hi = robot.q_min.copy(), robot.q_max.copy()
    lo[~np.isfinite(lo)], hi[~np.isfinite(hi)] = -4.0, 4.0
    q = rng.uniform(lo - 0.3, hi + 0.3, size=(n, robot.nq))
    q[0], q[1] = robot.q_min, robot.q_max  # at the limits
    q[2] = 0.5 * (robot.q_min + robot.q_max)
    q[3, 0] = np.nan
    q[4, -1] = np.nan
    q[5] = np.nan
    return q


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_joint_limit_margins_equal_the_per_tick_computation(name):
    robot = load_robot(name)
    q = _configurations(robot)
    old = np.array([_margin_per_tick(robot, qk) for qk in q])
    new = joint_limit_margins(robot, q)
    assert new.shape == old.shape and new.dtype == np.float64
    assert np.array_equal(new, old, equal_nan=True)
    assert np.array_equal(np.signbit(new), np.signbit(old))
    # the NaN rows: Python's min(lo, hi) keeps lo when hi is NaN, not when lo is
    assert np.isnan(old[3:6]).tolist() == np.isnan(new[3:6]).tolist()


def test_joint_limit_margins_of_an_empty_log_and_of_unlimited_joints():
    robot = load_robot("ur5")
    assert joint_limit_margins(robot, np.empty((0, robot.nq))).shape == (0,)
    free = SimpleNamespace(bounded_q_idx=np.array([], dtype=int), q_min=np.zeros(2),
                           q_max=np.zeros(2))
    q = np.zeros((3, 2))
    assert joint_limit_margins(free, q).tolist() == [_margin_per_tick(free, qk) for qk in q]


def test_a_run_logs_the_same_margins_as_the_per_tick_computation(run_once):
    run = run_once("arm-regulation", robot="ur5", duration=0.3, plots=False)
    robot = load_robot("ur5")
    old = np.array([_margin_per_tick(robot, q) for q in run.log["q"]])
    assert np.array_equal(run.log["joint_limit_margin"], old)
    assert run.summary["min_joint_limit_margin_rad"] == float(np.min(old))
