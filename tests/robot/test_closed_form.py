"""The lean resolver tick: the QP's closed form when no bound binds, the frame Jacobian in
one call, ``q + v dt`` on Euclidean arms; checked on every shipped robot at random states
against daqp and against the exact minimizer (rational arithmetic)."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pinocchio
import pytest

from armservo.robot import load_robot, shipped_robot_configs
from armservo.robot.integrator import integrate
from armservo.robot.qp_kernels import cholesky_solve, qp_unconstrained, unconstrained_scratch
from armservo.robot.resolver import VelocityResolver

ROBOTS = sorted(shipped_robot_configs())
STATES = 40


def _exact_minimizer(J: np.ndarray, w: np.ndarray, twist: np.ndarray, d: float) -> np.ndarray:
    """argmin |W (J x - twist)|^2 + d |x|^2 in exact rational arithmetic, rounded once."""
    nv = J.shape[1]
    Jf = [[Fraction(float(J[r, a])) for a in range(nv)] for r in range(6)]
    w2 = [Fraction(float(x)) ** 2 for x in w]
    tf = [Fraction(float(x)) for x in twist]
    H = [[sum(Jf[r][a] * w2[r] * Jf[r][b] for r in range(6)) + (Fraction(d) if a == b else 0)
          for b in range(nv)] for a in range(nv)]
    g = [sum(Jf[r][a] * w2[r] * tf[r] for r in range(6)) for a in range(nv)]
    for c in range(nv):  # Gauss-Jordan (H is positive definite: no pivoting needed)
        for i in range(nv):
            if i != c:
                m = H[i][c] / H[c][c]
                H[i] = [x - m * y for x, y in zip(H[i], H[c], strict=True)]
                g[i] -= m * g[c]
    return np.array([float(g[a] / H[a][a]) for a in range(nv)])


def _random_q(robot, rng) -> np.ndarray:
    """A configuration within the limits (continuous joints at random angles)."""
    m = pinocchio.Model(robot.model)
    m.lowerPositionLimit = np.where(np.isfinite(robot.q_min), robot.q_min, -1.0)
    m.upperPositionLimit = np.where(np.isfinite(robot.q_max), robot.q_max, 1.0)
    pinocchio.seed(int(rng.integers(1 << 30)))
    return pinocchio.randomConfiguration(m)


@pytest.fixture(scope="module", params=ROBOTS)
def arm(request):
    robot = load_robot(request.param)
    return robot, VelocityResolver(robot, robot.ee_frame_id, 1e-3)


def test_cholesky_solve_matches_numpy():
    rng = np.random.default_rng(3)
    for m in (1, 5, 6, 7):
        A = rng.standard_normal((m, m))
        G = A @ A.T + 0.1 * np.eye(m)
        b = rng.standard_normal(m)
        y, Gw = b.copy(), G.copy()
        assert cholesky_solve(Gw, y)
        np.testing.assert_allclose(y, np.linalg.solve(G, b), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(np.tril(Gw), np.linalg.cholesky(G), rtol=1e-12, atol=1e-14)
    y = np.ones(2)
    assert not cholesky_solve(np.array([[1.0, 2.0], [2.0, 1.0]]), y)  # indefinite
    assert not cholesky_solve(np.array([[np.nan]]), np.ones(1))


def test_closed_form_equals_daqp_and_the_exact_minimizer(arm):
    """Where the closed form is taken it is the QP's solution: daqp's to 1e-12 relative on
    arms with nv <= 6, and the exact minimizer's to 1e-12 on every arm (daqp's own error
    on a redundant arm, whose H has a condition number of about 1 / damping, is ~1e-7)."""
    robot, res = arm
    rng = np.random.default_rng(11)
    nv, taken = robot.nv, 0
    for _ in range(STATES):
        q = _random_q(robot, rng)
        twist = 0.05 * rng.standard_normal(6)
        out = res.solve(q, twist)
        if not res._closed(res.P, res.wd, res.C):
            continue
        taken += 1
        x = res._x_closed.copy()
        np.testing.assert_array_equal(out.qd, x)  # solve() returned the closed form
        J, w, d = res.P[nv + 7:nv + 13], res.wd[:6], res.wd[6] + res.wd[19]
        exact = _exact_minimizer(J, w, twist, d)
        assert np.linalg.norm(x - exact) <= 1e-12 * np.linalg.norm(exact)
        x_daqp, _, flag, _ = res._daqp(*res._daqp_args)
        assert flag >= 1
        if nv <= 6:
            assert np.linalg.norm(x - x_daqp) <= 1e-12 * np.linalg.norm(x_daqp)
        else:
            assert np.linalg.norm(x - x_daqp) <= 1e-5 * np.linalg.norm(x_daqp)
            # the achieved twists agree to 1e-12 (daqp's error lies along the null space)
            tw_c, tw_d = J @ x, J @ x_daqp
            assert np.linalg.norm(tw_c - tw_d) <= 1e-10 * np.linalg.norm(tw_c)
    assert taken >= STATES // 3, taken


def test_a_binding_bound_goes_to_daqp(arm):
    """A twist beyond the speed limits: the closed form's minimizer leaves the bounds, the
    closed form is refused and daqp's clipped answer is returned, within the bounds."""
    robot, res = arm
    q = robot.q_home.copy()
    twist = np.array([5.0, -4.0, 3.0, 20.0, -20.0, 20.0])
    out = res.solve(q, twist)
    assert not res._closed(res.P, res.wd, res.C)
    assert (out.active_lower | out.active_upper).any()
    assert np.all(out.qd >= out.lb) and np.all(out.qd <= out.ub)
    x_daqp, _, _, _ = res._daqp(*res._daqp_args)
    np.testing.assert_allclose(out.qd, np.clip(x_daqp, out.lb, out.ub), rtol=0, atol=0)


def test_closed_form_refuses_non_finite():
    P = np.zeros((6 + 13 + 6, 6))
    P[:6] = np.eye(6)
    P[6] = np.nan  # f
    P[7], P[8] = -1.0, 1.0
    C = unconstrained_scratch(6)
    assert not qp_unconstrained(P, np.zeros(22), C)


def test_frame_jacobian_in_one_call_equals_the_joint_jacobians(arm):
    """forward=True on the lean tick (computeFrameJacobian) gives the same J, bit for bit
    up to rounding, as computeJointJacobians + getFrameJacobian."""
    robot, res = arm
    rng = np.random.default_rng(5)
    data = robot.model.createData()
    for _ in range(5):
        q = _random_q(robot, rng)
        res.solve(q, 0.01 * rng.standard_normal(6))
        pinocchio.computeJointJacobians(robot.model, data, q)
        J = pinocchio.getFrameJacobian(robot.model, data, robot.ee_frame_id, pinocchio.LOCAL)
        np.testing.assert_allclose(res.P[robot.nv + 7:robot.nv + 13], J, rtol=0, atol=1e-14)


def test_euclidean_integration_is_pinocchio_integrate(arm):
    robot, _ = arm
    kinds = {j.shortname() for j in robot.model.joints[1:]}
    assert robot.euclidean == all("RUB" not in k for k in kinds)
    rng = np.random.default_rng(2)
    q = _random_q(robot, rng)
    qd = 0.3 * rng.standard_normal(robot.nv)
    q_next = integrate(robot, q, qd, 1e-3)
    ref = pinocchio.integrate(robot.model, q, qd * 1e-3)
    inside = (ref >= robot.q_min) & (ref <= robot.q_max)
    np.testing.assert_array_equal(q_next[inside], ref[inside])


def test_closed_form_flag(arm):
    robot, res = arm
    from armservo.errors import ConfigError

    with pytest.raises(ConfigError, match="closed_form"):
        VelocityResolver(robot, robot.ee_frame_id, 1e-3, closed_form="yes")
    off = VelocityResolver(robot, robot.ee_frame_id, 1e-3, closed_form=False)
    q, twist = robot.q_home.copy(), np.full(6, 0.01)
    a, b = res.solve(q, twist), off.solve(q, twist)
    np.testing.assert_allclose(a.achieved_twist, b.achieved_twist, rtol=0, atol=1e-11)
