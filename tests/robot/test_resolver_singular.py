"""Singularity-robust resolution and solver-failure recovery of the QP velocity resolver
(issue 9, parts 6 and 7)."""

from __future__ import annotations

import numpy as np
import osqp
import pinocchio
import pytest

from armservo.errors import ConfigError, InfeasibleQPError, ResolverError
from armservo.robot import ResolverResult, Robot, VelocityResolver, integrate
from armservo.robot.resolver import SINGULARITY_DAMPING, SINGULARITY_THRESHOLD

DT = 1e-3
EPS = SINGULARITY_THRESHOLD
OFF = {"singularity_threshold": 0.0}  # the resolver before issue 9, part 6


def jacobian(robot: Robot, q: np.ndarray, frame_id: int) -> np.ndarray:
    """Body Jacobian, independently of the resolver's kinematics."""
    data = robot.model.createData()
    return pinocchio.computeFrameJacobian(robot.model, data, q, frame_id, pinocchio.LOCAL)


def sigma_min(J: np.ndarray) -> float:
    """The smallest of J's min(6, nv) singular values."""
    return float(np.linalg.svd(J, compute_uv=False)[min(J.shape) - 1])


def hold(robot: Robot, res: VelocityResolver, q0: np.ndarray, twist: np.ndarray,
         steps: int = 1000) -> dict[str, float]:
    """Command a constant ``twist`` for ``steps`` ticks from ``q0`` (the limit-keeping
    integrator); the worst unwanted motion over the run."""
    q, u = q0.copy(), twist / np.linalg.norm(twist)
    out = ResolverResult.empty(robot.nv)
    worst = {"across": 0.0, "linear": 0.0, "qd": 0.0, "travel": 0.0, "limits": 0.0,
             "below": 0.0, "damping": np.inf}
    for _ in range(steps):
        res.solve(q, twist, True, out)
        a = jacobian(robot, q, res.frame_id) @ out.qd  # achieved twist, recomputed
        worst["across"] = max(worst["across"], float(np.linalg.norm(a - (a @ u) * u)))
        worst["linear"] = max(worst["linear"], float(np.linalg.norm(a[:3])))
        worst["qd"] = max(worst["qd"], float(np.max(np.abs(out.qd) / robot.v_max)))
        worst["below"] += out.below_threshold
        worst["damping"] = min(worst["damping"], out.singularity_damping)
        q_next = integrate(robot, q, out.qd, DT)
        worst["travel"] += float(np.abs(q_next - q).sum())
        worst["limits"] = max(worst["limits"], robot.limit_violation(q_next))
        q = q_next
    return worst


# --- the user's report: UR5 at q = 0, tool0, a twist along the singular direction ------------
UR5_TWIST = np.array([0.0, 0.0, 0.0, 100.0, 0.0, 0.0])  # w_x of tool0: row 3 of J is 0


def test_ur5_singular_twist_moves_nothing(ur5: Robot) -> None:
    """1000 ticks of w_x = 100 rad/s on tool0 at q = 0 (sigma_min(J) = 1e-17).

    Before (no singularity damping) the round-off (J[3, 0] = -1e-11 in the model) grows by
    about 2x a tick: all six joints at their speed limits from tick ~55 on, 4.8 m/s of
    linear velocity, 18 rad of joint travel. With the damping, lambda_max = 100 / (2 * 3.15)
    (the speed term) makes the escape rate ~|twist| / lambda^2 ~ 0.4 /s: measured
    5e-12 rad/s across the twist, 4e-12 rad/s of joint speed and 4e-12 rad of travel over
    the second, the 1e-9 bounds below leave three orders of magnitude.
    """
    q0 = np.zeros(ur5.nq)
    assert sigma_min(jacobian(ur5, q0, ur5.ee_frame_id)) < 1e-12
    res = VelocityResolver(ur5, ur5.ee_frame_id, DT)
    w = hold(ur5, res, q0, UR5_TWIST)
    norm = np.linalg.norm(UR5_TWIST)
    assert w["across"] < 0.01 * norm and w["linear"] < 0.01 * norm  # the requirement
    assert w["across"] < 1e-9 and w["linear"] < 1e-9
    assert w["qd"] < 1e-9  # max |qd| / v_max
    assert w["travel"] < 1e-9  # sum of |dq| over the run, rad
    assert w["limits"] == 0.0
    assert w["below"] == 1000  # every tick in the damped zone
    assert w["damping"] == pytest.approx((100 / (2 * ur5.v_max.min())) ** 2, rel=1e-6)


def test_ur5_singular_twist_ran_away_without_the_damping(ur5: Robot) -> None:
    """The same run with the singularity damping off reproduces the report (so the test
    above can fail)."""
    res = VelocityResolver(ur5, ur5.ee_frame_id, DT, **OFF)
    w = hold(ur5, res, np.zeros(ur5.nq), UR5_TWIST, steps=200)
    assert w["qd"] == pytest.approx(1.0)  # joints at their speed limits
    assert w["linear"] > 4.0  # m/s that nobody asked for
    assert w["below"] == 0 and w["damping"] == 0.0


# a singular Panda configuration (sigma_6(J) = 1e-17 at the flange), found by minimizing
# sigma_6 from [0.59, 1.22, 1.28, -0.62, -1.57, 3.70, -1.39] (Nelder-Mead)
PANDA_SINGULAR = np.array([0.6029143549663001, 1.2010835921054808, 1.3070827757170682,
                           -0.6189115762906421, -1.5707963267948948, 3.6960441589738773,
                           -1.395416562722068])


def test_panda_singular_twist_moves_nothing(panda: Robot) -> None:
    """The Panda at a singular configuration, a twist of 50 along its singular direction."""
    q0 = PANDA_SINGULAR
    J = jacobian(panda, q0, panda.ee_frame_id)
    U, s, _ = np.linalg.svd(J)
    assert s[5] < 1e-9
    twist = 50.0 * U[:, 5]
    res = VelocityResolver(panda, panda.ee_frame_id, DT)
    w = hold(panda, res, q0, twist)
    assert w["across"] < 0.01 * 50 and w["linear"] < 0.01 * 50
    assert w["qd"] < 1e-6 and w["travel"] < 1e-6
    assert w["limits"] == 0.0 and w["below"] == 1000
    off = hold(panda, VelocityResolver(panda, panda.ee_frame_id, DT, **OFF), q0, twist, 300)
    assert off["across"] > 0.01 * 50  # ran away before


# --- unchanged away from singularities -------------------------------------------------------
@pytest.mark.parametrize("solver", ["daqp", "osqp"])
@pytest.mark.parametrize("robot_name", ["ur5", "panda"])
def test_away_from_singularities_the_result_is_unchanged(
        solver: str, robot_name: str, ur5: Robot, panda: Robot) -> None:
    """sigma_min(J) > eps: the same qd, bit for bit, as with the damping off (the
    Cholesky test passes and nothing is added to H)."""
    robot = {"ur5": ur5, "panda": panda}[robot_name]
    rng = np.random.default_rng(11)
    checked = 0
    for frame_id in (robot.camera_frame_id, robot.ee_frame_id):
        on = VelocityResolver(robot, frame_id, DT, solver=solver)
        off = VelocityResolver(robot, frame_id, DT, solver=solver, **OFF)
        for _ in range(60):
            q = rng.uniform(robot.q_min, robot.q_max)
            if sigma_min(jacobian(robot, q, frame_id)) <= EPS * (1 + 1e-9):
                continue
            twist = rng.normal(size=6) * 10 ** rng.uniform(-3, 2)
            a, b = on.solve(q, twist), off.solve(q, twist)
            np.testing.assert_array_equal(a.qd, b.qd)
            assert not a.below_threshold and a.singularity_damping == 0.0
            assert np.isnan(a.sigma_min)
            checked += 1
    assert checked >= 40


# --- the damping grows continuously as sigma_min falls -----------------------------------------
def test_damping_grows_continuously_near_a_singularity(ur5: Robot) -> None:
    """The elbow straightening (q2 -> 0): sigma_min(J) falls from 0.27 to 1e-3 through
    eps; lambda^2 is 0 above eps, then follows (1 - (sigma/eps)^2) lambda_max^2 with
    sigma from an SVD, and neither it nor qd jumps."""
    twist = np.array([0.02, -0.01, 0.03, 0.05, 0.02, -0.04])  # small: lambda_max = the floor
    res = VelocityResolver(ur5, ur5.ee_frame_id, DT)
    q = np.array([0.3, -1.0, 0.0, -1.2, 0.8, 0.0])
    sig, lam, qds = [], [], []
    for e in np.linspace(1.2, 1e-3, 1200):
        q[2] = e
        out = res.solve(q, twist)
        s = sigma_min(jacobian(ur5, q, ur5.ee_frame_id))
        sig.append(s)
        lam.append(out.singularity_damping)
        qds.append(out.qd.copy())
        if s >= EPS * (1 + 1e-9):
            assert out.singularity_damping == 0.0 and not out.below_threshold
        else:
            assert out.below_threshold
            assert out.sigma_min == pytest.approx(s, rel=1e-6, abs=1e-8)
            want = (1 - (s / EPS) ** 2) * SINGULARITY_DAMPING ** 2
            assert out.singularity_damping == pytest.approx(want, rel=1e-6, abs=1e-12)
    sig, lam, qds = np.array(sig), np.array(lam), np.array(qds)
    assert sig[0] > 2 * EPS and sig[-1] < 0.05 * EPS  # through the threshold
    assert np.all(np.diff(sig) < 0)  # sigma_min falls all the way ...
    assert np.all(np.diff(lam) >= 0)  # ... and the damping only grows
    assert lam[-1] > 0.99 * SINGULARITY_DAMPING ** 2
    # continuity: the largest step of lambda^2 is that of the law over one step of sigma^2
    assert np.max(np.diff(lam)) <= 1.01 * SINGULARITY_DAMPING ** 2 / EPS ** 2 * np.max(
        -np.diff(sig ** 2))
    first = np.flatnonzero(lam > 0)[0]
    assert lam[first] < 0.02 * SINGULARITY_DAMPING ** 2  # it starts from 0 at eps
    assert np.max(np.abs(np.diff(qds, axis=0))) < 0.05  # rad/s per 1 mrad of elbow


def test_speed_term_is_what_holds_a_large_singular_twist(ur5: Robot) -> None:
    """Deep in the zone a large twist along the singular direction gets
    lambda_max = |u_min . twist| / (2 v_bar); with the floor lambda_max alone the UR5 case
    still runs away (the escape rate ~ |twist| / lambda^2 is then ~4e4 /s)."""
    q = np.array([0.3, -1.0, 1e-4, -1.2, 0.8, 0.0])
    U, s, _ = np.linalg.svd(jacobian(ur5, q, ur5.ee_frame_id))
    twist = 30.0 * U[:, 5] + 0.05 * U[:, 0]
    v_bar = ur5.v_max.min()
    out = VelocityResolver(ur5, ur5.ee_frame_id, DT).solve(q, twist)
    assert out.singularity_damping == pytest.approx(
        (1 - (s[5] / EPS) ** 2) * (30.0 / (2 * v_bar)) ** 2, rel=1e-6)
    assert np.linalg.norm(out.qd) <= v_bar and out.n_active == 0
    no_speed = VelocityResolver(ur5, ur5.ee_frame_id, DT, singularity_speed_bound=False)
    assert no_speed.solve(q, twist).singularity_damping == pytest.approx(
        (1 - (s[5] / EPS) ** 2) * SINGULARITY_DAMPING ** 2, rel=1e-6)
    w = hold(ur5, no_speed, np.zeros(ur5.nq), UR5_TWIST, steps=200)
    assert w["qd"] == pytest.approx(1.0) and w["linear"] > 1.0


# --- joint limits ------------------------------------------------------------------------------
@pytest.mark.parametrize("solver", ["daqp", "osqp"])
@pytest.mark.parametrize("robot_name", ["ur5", "panda"])
def test_limits_hold_in_and_out_of_the_damped_zone(
        solver: str, robot_name: str, ur5: Robot, panda: Robot) -> None:
    """Random configurations (a third of them below eps), some on a position limit,
    twists from 1e-3 to 1e4: qd within [lb, ub] and |qd| <= v_max, the next q within the
    limits exactly."""
    robot = {"ur5": ur5, "panda": panda}[robot_name]
    res = VelocityResolver(robot, robot.camera_frame_id, DT, solver=solver)
    rng = np.random.default_rng(5)
    below = 0
    for _ in range(150):
        q = rng.uniform(robot.q_min, robot.q_max)
        on = rng.random(robot.nq) < 0.2
        q[on] = np.where(rng.random(on.sum()) < 0.5, robot.q_min[on], robot.q_max[on])
        twist = rng.normal(size=6) * 10 ** rng.uniform(-3, 4)
        out = res.solve(q, twist)
        below += out.below_threshold
        assert np.all(out.qd >= out.lb) and np.all(out.qd <= out.ub)
        assert np.all(np.abs(out.qd) <= robot.v_max)
        assert robot.limit_violation(integrate(robot, q, out.qd, DT)) == 0.0
    assert below >= 10


# --- the result buffer and the layouts -----------------------------------------------------------
def test_result_layout(ur5: Robot) -> None:
    res = VelocityResolver(ur5, ur5.ee_frame_id, DT)
    assert res.result_size == ResolverResult.size(ur5.nv) == 3 * ur5.nv + 11
    out = ResolverResult.empty(ur5.nv)
    assert out.R.shape == (res.result_size,) and np.isnan(out.sigma_min)
    res.solve(np.zeros(ur5.nq), UR5_TWIST, out=out)
    nv = ur5.nv
    assert out.R[3 * nv + 8] == out.singularity_damping > 0
    assert out.R[3 * nv + 9] == 1.0 and out.below_threshold
    assert out.R[3 * nv + 10] == out.sigma_min < 1e-6
    assert out.twist_error == out.R[3 * nv + 6] and out.n_active == out.R[3 * nv + 7]
    with pytest.raises(ResolverError, match="3 nv \\+ 11"):
        ResolverResult(np.zeros(3 * nv + 9))


@pytest.mark.parametrize(
    "kwargs",
    [{"singularity_threshold": -0.1}, {"singularity_threshold": np.inf},
     {"singularity_damping": -1.0}, {"singularity_damping": np.nan},
     {"singularity_threshold": "0.1"}, {"singularity_speed_bound": 1}],
)
def test_bad_singularity_parameters(kwargs: dict, ur5: Robot) -> None:
    with pytest.raises(ConfigError, match="singularity"):
        VelocityResolver(ur5, ur5.ee_frame_id, DT, **kwargs)


# --- solver failure recovery (issue 9, part 7) ---------------------------------------------------
# one of the 7 in 400,000 stress steps where OSQP gave up ("maximum iterations reached")
REPRO_Q = np.array([-1.2164659105918536, 6.070400169258356, 2.9287747041067522,
                    5.9391939375653715, -0.076323458174508, -5.666265397263462])
REPRO_DT = 0.008588658147581748
REPRO_TWIST = np.array([1.1246401492349003, 1.1299130407852602, 0.08330742599754454,
                        0.7115481305465884, 4.433525995311247, -3.0227956795117863])


def test_osqp_failure_falls_back_to_daqp(ur5: Robot) -> None:
    """The reproducer's QP as it was (sigma_min = 6.3e-4, no singularity damping: H has
    condition ~1e7): OSQP stops at max_iter twice; daqp solves the tick. The fallback
    runs daqp on the very H, f, lb, ub the daqp resolver builds, so the results are equal
    bit for bit."""
    fid = ur5.camera_frame_id
    res = VelocityResolver(ur5, fid, REPRO_DT, solver="osqp", **OFF)
    ref = VelocityResolver(ur5, fid, REPRO_DT, solver="daqp", closed_form=False,
                           **OFF).solve(REPRO_Q, REPRO_TWIST)
    out = res.solve(REPRO_Q, REPRO_TWIST)
    assert res.fallback_ticks == 1
    np.testing.assert_array_equal(out.qd, ref.qd)
    assert out.twist_error == ref.twist_error
    # the next tick is OSQP's again (a well-conditioned QP, from a fresh start)
    res.solve(ur5.q_home, np.full(6, 0.01))
    assert res.fallback_ticks == 1


def test_osqp_failure_raised_before_the_fallback(ur5: Robot, monkeypatch) -> None:
    """The code path before: without the fallback the reproducer raises."""
    res = VelocityResolver(ur5, ur5.camera_frame_id, REPRO_DT, solver="osqp", **OFF)

    def no_fallback(lb, ub, why):
        raise ResolverError(why)

    monkeypatch.setattr(res, "_fallback", no_fallback)
    with pytest.raises(ResolverError, match="maximum iterations reached"):
        res.solve(REPRO_Q, REPRO_TWIST)


def test_osqp_solves_the_reproducer_once_damped(ur5: Robot) -> None:
    """With the singularity damping the same tick is better conditioned (lambda^2 = 4e-4,
    the floor: H's smallest eigenvalue 4e-4 instead of 4e-7): OSQP solves it itself.
    Its answer is within eps_abs / lambda_min(H) = 1e-8 / 4e-4 = 2.5e-5 of daqp's
    (measured 1.0e-6), the twist errors within 1e-6."""
    fid = ur5.camera_frame_id
    res = VelocityResolver(ur5, fid, REPRO_DT, solver="osqp")
    out = res.solve(REPRO_Q, REPRO_TWIST)
    ref = VelocityResolver(ur5, fid, REPRO_DT).solve(REPRO_Q, REPRO_TWIST)
    assert out.below_threshold and res.fallback_ticks == 0
    assert out.singularity_damping == pytest.approx(SINGULARITY_DAMPING ** 2, rel=1e-2)
    np.testing.assert_allclose(out.qd, ref.qd, rtol=0, atol=2.5e-5)
    assert out.twist_error == pytest.approx(ref.twist_error, abs=1e-6)


class _Stalled:
    """Stands in for OSQP: every solve ends with ``status``."""

    def __init__(self, real, status):
        self.real, self.status, self.calls = real, status, 0

    def update(self, **kw):
        self.real.update(**kw)

    def warm_start(self, **kw):
        self.real.warm_start(**kw)

    def solve(self, raise_error=False):
        self.calls += 1
        r = self.real.solve(raise_error=False)
        r.info.status_val, r.info.status = self.status, "stubbed failure"
        return r


@pytest.mark.parametrize("status", [osqp.SolverStatus.OSQP_MAX_ITER_REACHED,
                                    osqp.SolverStatus.OSQP_SOLVED_INACCURATE,
                                    osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE])
def test_any_osqp_failure_retries_then_falls_back(status, ur5: Robot) -> None:
    res = VelocityResolver(ur5, ur5.camera_frame_id, DT, solver="osqp")
    ref = VelocityResolver(ur5, ur5.camera_frame_id, DT, closed_form=False)  # daqp
    stub = _Stalled(res._osqp, status)
    res._osqp = stub
    twist = np.array([0.05, -0.02, 0.01, 0.1, 0.0, -0.05])
    out = res.solve(ur5.q_home, twist)
    assert stub.calls == 2 and res.fallback_ticks == 1  # one retry, then daqp
    np.testing.assert_array_equal(out.qd, ref.solve(ur5.q_home, twist).qd)
    # infeasible for daqp too (lb > ub, as only a direct call can pass): still typed
    lb, ub = res.lb.copy(), res.ub.copy()
    lb[0], ub[0] = 1.0, -1.0
    with pytest.raises(InfeasibleQPError, match="daqp fallback"):
        res._solve_qp(lb, ub)
    assert res.fallback_ticks == 1


def test_generic_solver_failure_falls_back(ur5: Robot, monkeypatch) -> None:
    res = VelocityResolver(ur5, ur5.camera_frame_id, DT, solver="qpsolvers:osqp")
    ref = VelocityResolver(ur5, ur5.camera_frame_id, DT, closed_form=False)  # daqp
    monkeypatch.setattr(res, "_qpsolvers", lambda *a, **k: None)  # "no solution"
    twist = np.array([0.05, -0.02, 0.01, 0.1, 0.0, -0.05])
    out = res.solve(ur5.q_home, twist)
    assert res.fallback_ticks == 1
    np.testing.assert_array_equal(out.qd, ref.solve(ur5.q_home, twist).qd)
    lb, ub = res.lb.copy(), res.ub.copy()
    lb[2], ub[2] = 0.5, 0.4
    with pytest.raises(InfeasibleQPError):
        res._solve_qp(lb, ub)


# --- the stress episodes -----------------------------------------------------------------------
@pytest.mark.parametrize("solver", ["daqp", "osqp"])
@pytest.mark.parametrize("robot_name", ["ur5", "panda"])
def test_stress_episodes(robot_name: str, solver: str) -> None:
    from armservo.stress.resolver import resolver_episodes

    counts = resolver_episodes(robot_name, solver, n_episodes=20, seed=3)
    assert counts["episodes"] == 20 and counts["steps"] == 20 * 100
    for key in ("position_violations", "velocity_violations", "untyped_errors",
                "nan_outputs"):
        assert counts[key] == 0, counts
    assert resolver_episodes(robot_name, solver, n_episodes=20, seed=3) == counts
