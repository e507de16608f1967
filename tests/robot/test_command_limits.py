"""The dynamics limits' kernels (robot/command_limits.py) against plain transcriptions of
their stated rules, over random draws."""

from __future__ import annotations

import math

import numpy as np
import pytest

from armservo.robot.command_limits import (
    DYN_ROWS,
    dynamics_bounds,
    ramp_at,
    ramp_in,
    rate_limited,
    stopping_speed,
    viable_acceleration,
)


def test_ramp_is_the_smoothstep():
    for ticks in (1.0, 7.0, 1000.0):
        for n in range(int(ticks) + 3):
            s = min((n + 1) / ticks, 1.0)
            assert ramp_at(float(n), ticks) == pytest.approx(3 * s ** 2 - 2 * s ** 3, abs=1e-15)
    assert ramp_at(0.0, 0.0) == 1.0 and ramp_at(5.0, -1.0) == 1.0
    P = np.zeros((5 + DYN_ROWS, 3))
    P[-DYN_ROWS + 4] = [9.0, 20.0, 0.0]  # 9 ticks committed of a 20-tick ramp
    assert ramp_in(P) == ramp_at(9.0, 20.0) == pytest.approx(0.5 ** 2 * 2)


def test_the_summary_ramps_the_twists_as_the_resolver_did():
    """RunStats's vectorized ramp (the twists the resolver was asked) is ramp_at's, bit
    for bit, across a chunk boundary."""
    from armservo.sim.stats import RunStats

    stats = RunStats(4, 1e-3, ramp_ticks=237)
    twist = np.ones((200, 6))
    for base in (0, 150, 236, 237, 400):
        want = np.array([ramp_at(float(base + k), 237.0) for k in range(200)])
        assert np.array_equal(stats._ramped(twist, base), twist * want[:, None])


def _plain_bounds(lo, hi, room_lo, room_hi, a_max, j_max, v, acc, dt):
    """(dynamics_bounds)'s docstring, transcribed."""
    a_b = a_max / 2
    tj = a_b / j_max

    def stop_speed(d):  # v^2 / (2 a_b) + v tj = d
        if d <= 0:
            return 0.0
        if math.isinf(d):
            return math.inf
        return -a_b * tj + math.sqrt((a_b * tj) ** 2 + 2 * a_b * d)

    def viable(room):  # a dt + a^2 / (2 j) = room
        if room <= 0:
            return room / dt
        return -j_max * dt + math.sqrt((j_max * dt) ** 2 + 2 * j_max * room)

    hi, lo = min(hi, stop_speed(room_hi)), max(lo, -stop_speed(room_lo))
    box = max(-a_max, acc - j_max * dt), min(a_max, acc + j_max * dt)
    a_hi = max(min(box[1], viable(hi - v)), box[0])
    a_lo = min(max(box[0], -viable(v - lo)), box[1])
    if a_lo > a_hi:
        a_lo = a_hi = (a_lo + a_hi) / 2
    return v + a_lo * dt, v + a_hi * dt


def test_dynamics_bounds_are_their_rules():
    rng = np.random.default_rng(3)
    for _ in range(2000):
        a_max, j_max, dt = rng.uniform(1, 20), rng.uniform(500, 10000), 1e-3
        v_max = rng.uniform(0.5, 3)
        v = rng.uniform(-v_max, v_max)
        acc = rng.uniform(-a_max, a_max)
        rooms = [rng.choice([math.inf, rng.uniform(0, 0.5)]) for _ in range(2)]
        args = (-v_max, v_max, rooms[0], rooms[1], a_max, j_max, v, acc, dt)
        got, want = dynamics_bounds(*args), _plain_bounds(*args)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
        lo, hi = got
        assert lo <= hi
    assert stopping_speed(0.0, 5.0, 1e-3) == 0.0
    assert viable_acceleration(-0.01, 1e-3, 5000.0) == pytest.approx(-10.0)


def _P(lb, ub, v, slo, shi, a_max=5.0):
    nv = len(lb)
    P = np.zeros((nv + 13 + min(nv, 6) + DYN_ROWS, nv))
    P[nv + 1], P[nv + 2] = lb, ub
    D = P.shape[0] - DYN_ROWS
    P[D], P[D + 1], P[D + 2], P[D + 5], P[D + 6] = a_max, 5000.0, v, slo, shi
    return P


def test_rate_limited_is_the_farthest_point_of_the_segment():
    rng = np.random.default_rng(4)
    for _ in range(500):
        nv = int(rng.integers(2, 8))
        v = rng.uniform(-1, 1, nv)
        lb, ub = v - rng.uniform(0, 0.01, nv), v + rng.uniform(0, 0.01, nv)
        x = v + rng.uniform(-0.5, 0.5, nv)
        P = _P(lb, ub, v, np.full(nv, -3.0), np.full(nv, 3.0))
        y = x.copy()
        assert rate_limited(y, P)
        d = x - v
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(d > 0, (ub - v) / d, np.where(d < 0, (lb - v) / d, np.inf))
        alpha = min(1.0, float(np.min(room)))
        np.testing.assert_allclose(y, v + alpha * d, rtol=0, atol=1e-15)
        assert np.all(y >= lb) and np.all(y <= ub)


def test_rate_limited_leaves_the_static_bounds_to_the_solver():
    v = np.zeros(3)
    P = _P(v - 0.005, v + 0.005, v, np.full(3, -3.0), np.array([3.0, 3.0, 0.1]))
    x = np.array([0.1, 0.2, 0.3])  # beyond the third joint's position/velocity bound
    y = x.copy()
    assert not rate_limited(y, P) and np.array_equal(y, x)
    P = _P(v - 0.005, v + 0.005, v, np.full(3, -3.0), np.full(3, 3.0), a_max=math.inf)
    assert not rate_limited(y, P)  # no dynamics limits: nothing to do here


def test_the_hold_scales_the_limits_and_is_checked(panda):
    """A command held longer may change more: from rest the jerk limit bounds the next
    command by ``j_max h^2`` (h the hold), and the acceleration :meth:`commit` records is
    over h; a bad hold is refused and changes nothing."""
    from armservo.errors import InvalidResolverInputError
    from armservo.robot import VelocityResolver

    q = panda.q_home.copy()
    twist = np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0])
    bounds = []
    for hold in (1e-3, 2e-3):
        res = VelocityResolver(panda, panda.camera_frame_id, 1e-3, dynamics_limits=True)
        assert res.hold == 1e-3  # dt by default
        res.hold = hold
        res.solve(q, twist)
        bounds.append(res.ub.copy())
        np.testing.assert_allclose(res.ub, panda.j_max * hold ** 2, rtol=1e-5)
        res.commit(res.ub)
        np.testing.assert_allclose(res.previous_acceleration, res.ub / hold, rtol=1e-12)
    np.testing.assert_allclose(bounds[1], 4.0 * bounds[0], rtol=1e-12)
    for bad in (0.0, -1e-3, math.nan, math.inf, True, "1e-3"):
        with pytest.raises(InvalidResolverInputError, match="hold"):
            res.hold = bad
    assert res.hold == 2e-3
