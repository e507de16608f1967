"""The QP velocity resolver and the limit-keeping integrator."""

from __future__ import annotations

import numpy as np
import pinocchio
import pytest
import qpsolvers
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from armservo.errors import ConfigError, InfeasibleQPError, ResolverError
from armservo.robot import (
    ResolverResult,
    Robot,
    VelocityResolver,
    available_solvers,
    integrate,
)

DT = 1e-3
# direct interfaces, the generic qpsolvers path, and other installed solvers
SOLVERS = ["daqp", "osqp", "qpsolvers:daqp"] + [
    s for s in ("quadprog", "proxqp") if s in qpsolvers.available_solvers
]
# OSQP 1.1's own default tolerances
OSQP_LOOSE = {"eps_abs": 1e-3, "eps_rel": 1e-3}


def reference_jacobian(robot: Robot, q: np.ndarray, frame_id: int) -> np.ndarray:
    """Body Jacobian computed independently of Robot.forward."""
    data = robot.model.createData()
    return pinocchio.computeFrameJacobian(robot.model, data, q, frame_id, pinocchio.LOCAL)


def test_available_solvers() -> None:
    names = available_solvers()
    assert names[:2] == ["daqp", "osqp"]
    assert "qpsolvers:osqp" in names


# --- tracking ----------------------------------------------------------------------------
@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("robot_name", ["ur5", "panda"])
def test_feasible_twist_is_achieved(solver: str, robot_name: str, ur5: Robot, panda: Robot) -> None:
    """Well inside the limits the twist is met to < 1e-6.

    With damping 1e-9 and sigma_min(J) ~ 0.22 at home the regularization bias is about
    1e-9 / 0.05 * |twist| ~ 2e-9 here; daqp and OSQP (eps 1e-8) reach ~1e-9.
    """
    robot = {"ur5": ur5, "panda": panda}[robot_name]
    res = VelocityResolver(robot, robot.camera_frame_id, DT, solver=solver, damping=1e-9)
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = robot.q_home + rng.uniform(-0.2, 0.2, robot.nq)
        twist = rng.uniform(-0.1, 0.1, 6)  # m/s and rad/s: far below the limits
        out = res.solve(q, twist)
        J = reference_jacobian(robot, q, robot.camera_frame_id)
        assert out.twist_error < 1e-6
        np.testing.assert_allclose(out.achieved_twist, twist, atol=1e-6)
        np.testing.assert_allclose(out.achieved_twist, J @ out.qd, atol=1e-12)
        assert out.twist_error == pytest.approx(np.linalg.norm(J @ out.qd - twist), abs=1e-15)
        assert not out.active_lower.any() and not out.active_upper.any()
        if robot.nv == 6:  # square: the exact inverse
            np.testing.assert_allclose(out.qd, np.linalg.solve(J, twist), atol=1e-6)


def test_damping_trades_accuracy(ur5: Robot) -> None:
    q, twist = ur5.q_home, np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.1])
    errs = [
        VelocityResolver(ur5, ur5.ee_frame_id, DT, damping=d).solve(q, twist).twist_error
        for d in (1e-9, 1e-5, 1e-2)
    ]
    assert errs[0] < 1e-7 < errs[1] < 1e-3 < errs[2]


def test_out_and_forward_flags_give_the_same_result(ur5: Robot) -> None:
    res = VelocityResolver(ur5, ur5.camera_frame_id, DT)
    q = ur5.q_home + 0.1
    twist = np.array([0.2, -0.1, 0.05, 0.3, 0.0, -0.2])
    fresh = res.solve(q, twist)
    out = ResolverResult.empty(ur5.nv)
    again = res.solve(q, twist, out=out)
    assert again is out
    np.testing.assert_array_equal(out.R, fresh.R)  # out: bit for bit
    ur5.forward(q)
    res.solve(q, twist, forward=False, out=out)
    # forward=False reads the joint Jacobians robot.forward computed, not the frame's own
    # (computeFrameJacobian): the same J up to rounding
    np.testing.assert_allclose(out.qd, fresh.qd, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(out.achieved_twist, fresh.achieved_twist, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(out.lb, fresh.lb)
    np.testing.assert_array_equal(out.ub, fresh.ub)
    # a fresh result does not alias the resolver's buffers
    qd_before = fresh.qd.copy()
    res.solve(ur5.q_home, -twist)
    np.testing.assert_array_equal(fresh.qd, qd_before)


def test_weights_select_components(ur5: Robot) -> None:
    """Zero weight on the rotation: the linear velocity alone is tracked."""
    res = VelocityResolver(ur5, ur5.ee_frame_id, DT, weights=[1, 1, 1, 0, 0, 0])
    twist = np.array([0.1, -0.05, 0.02, 5.0, 5.0, 5.0])
    out = res.solve(ur5.q_home, twist)
    np.testing.assert_allclose(out.achieved_twist[:3], twist[:3], atol=1e-6)
    assert np.abs(out.qd).max() < 1.0  # the minimum-norm solution, not a saturated one


# --- bounds ----------------------------------------------------------------------------------
@pytest.mark.parametrize("solver", SOLVERS)
def test_huge_twist_saturates_velocity_limits(solver: str, ur5: Robot) -> None:
    res = VelocityResolver(ur5, ur5.ee_frame_id, DT, solver=solver)
    twist = np.array([20.0, -10.0, 5.0, 30.0, 0.0, 10.0])
    out = res.solve(ur5.q_home, twist)
    assert np.all(np.abs(out.qd) <= ur5.v_max)
    np.testing.assert_array_equal(out.lb, -ur5.v_max)  # far from the position limits
    np.testing.assert_array_equal(out.ub, ur5.v_max)
    active = out.active_lower | out.active_upper
    assert active.sum() >= 1
    np.testing.assert_allclose(np.abs(out.qd[active]), ur5.v_max[active], atol=1e-9)
    assert out.twist_error > 1.0  # cannot be met, and says so
    J = reference_jacobian(ur5, ur5.q_home, ur5.ee_frame_id)
    np.testing.assert_allclose(out.achieved_twist, J @ out.qd, atol=1e-12)


def test_position_limits_become_velocity_bounds(ur5: Robot) -> None:
    q = ur5.q_home.copy()
    q[5] = ur5.q_max[5] - 1e-3  # wrist 3, 1 mrad below its upper limit
    gain = 0.5
    res = VelocityResolver(ur5, ur5.ee_frame_id, DT, position_limit_gain=gain)
    lb, ub = res.bounds(q)
    assert ub[5] == pytest.approx(gain * 1e-3 / DT, rel=1e-9)  # 0.5 rad/s
    assert lb[5] == -ur5.v_max[5]
    np.testing.assert_array_equal(ub[:5], ur5.v_max[:5])


@pytest.mark.parametrize(("solver", "options"), [("daqp", {}), ("osqp", {}), ("osqp", OSQP_LOOSE)])
@pytest.mark.parametrize("joint", [0, 5])
def test_pushing_into_a_position_limit_never_exceeds_it(
    solver: str, options: dict, joint: int, ur5: Robot
) -> None:
    """2000 steps asking joint `joint` to move at 1.5 rad/s into its upper limit."""
    res = VelocityResolver(ur5, ur5.camera_frame_id, DT, solver=solver, solver_options=options)
    raw_excess = []  # by how much the solver's own answer broke a bound

    solve_qp = res._solve_qp

    def recording(lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
        x = solve_qp(lb, ub)
        raw_excess.append(max(0.0, float(np.max(x - ub)), float(np.max(lb - x))))
        return x

    res._solve_qp = recording
    q = ur5.q_home.copy()
    q[joint] = ur5.q_max[joint] - 0.01
    qd_wanted = np.zeros(ur5.nv)
    qd_wanted[joint] = 1.5
    qd_wanted[2] = 0.2
    worst_q, worst_raw_q = 0.0, 0.0
    for _ in range(2000):
        ur5.forward(q)
        twist = ur5.body_jacobian(res.frame_id) @ qd_wanted  # keeps pushing
        out = res.solve(q, twist, forward=False)
        assert np.all(out.qd >= out.lb) and np.all(out.qd <= out.ub)
        # without the integrator's clamp, q + qd dt overshoots by rounding at most
        worst_raw_q = max(
            worst_raw_q, ur5.limit_violation(pinocchio.integrate(ur5.model, q, out.qd * DT))
        )
        q = integrate(ur5, q, out.qd, DT)
        worst_q = max(worst_q, ur5.limit_violation(q))
    assert worst_q == 0.0
    assert worst_raw_q <= 1e-9
    assert 0.0 <= ur5.q_max[joint] - q[joint] < 1e-6  # it got there, and stays
    if solver == "daqp":  # an active-set solver lands exactly on the bound
        assert q[joint] == ur5.q_max[joint]
        assert out.active_upper[joint]
    if options is OSQP_LOOSE:
        # the loose solver did break the bound (by ~6e-7 on joint 5), the clip repaired it
        assert max(raw_excess) > 1e-9


def test_q_outside_limits_is_infeasible(ur5: Robot) -> None:
    res = VelocityResolver(ur5, ur5.ee_frame_id, DT)
    q = ur5.q_home.copy()
    q[2] = ur5.q_max[2] + 0.1  # elbow 0.1 rad beyond its limit: one step recovers <= 3.15e-3
    with pytest.raises(InfeasibleQPError, match="elbow_joint"):
        res.solve(q, np.zeros(6))


def test_slightly_outside_is_pulled_back(ur5: Robot) -> None:
    """Outside by less than one step can recover: lb <= ub, and the step goes back in."""
    res = VelocityResolver(ur5, ur5.ee_frame_id, DT)
    q = ur5.q_home.copy()
    q[5] = ur5.q_max[5] + 1e-4
    out = res.solve(q, np.zeros(6))
    assert out.ub[5] == pytest.approx(-0.1, rel=1e-9)
    assert out.qd[5] <= out.ub[5] and out.active_upper[5]
    q_next = pinocchio.integrate(ur5.model, q, out.qd * DT)
    assert ur5.limit_violation(q_next) <= 1e-12


def test_bad_inputs(ur5: Robot) -> None:
    res = VelocityResolver(ur5, ur5.ee_frame_id, DT)
    q = ur5.q_home
    with pytest.raises(ResolverError, match="shape"):
        res.solve(q[:5], np.zeros(6))
    with pytest.raises(ResolverError, match="shape"):
        res.solve(q, np.zeros(5))
    for solver in ("daqp", "osqp"):
        res = VelocityResolver(ur5, ur5.ee_frame_id, DT, solver=solver)
        with pytest.raises(ResolverError, match="finite"):
            res.solve(q, np.array([np.nan, 0, 0, 0, 0, 0]))
        bad_q = q.copy()
        bad_q[1] = np.inf
        with pytest.raises(ResolverError, match="finite"):
            res.solve(bad_q, np.zeros(6))
        # the resolver still works afterwards (OSQP's warm start was not poisoned)
        assert res.solve(q, np.full(6, 0.01)).twist_error < 1e-6
    # lists are accepted
    out = res.solve(list(q), [0.01] * 6)
    assert out.twist_error < 1e-6
    # strided views, other dtypes and read-only arrays give the same numbers
    res = VelocityResolver(ur5, ur5.ee_frame_id, DT)
    twist = np.array([0.05, -0.02, 0.01, 0.1, 0.0, -0.05])
    want = res.solve(q, twist).qd.copy()
    Q, T = np.zeros((6, 3)), np.zeros((6, 2))
    Q[:, 1], T[:, 0] = q, twist
    ro = q.copy()
    ro.flags.writeable = False
    for qq, tw in ((Q[:, 1], T[:, 0]), (q.astype(np.float32).astype(float), twist),
                   (ro, twist.astype(np.float32)), (q[::-1][::-1], twist[::-1][::-1])):
        np.testing.assert_allclose(res.solve(qq, tw).qd, want, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(res.solve(Q[:, 1], T[:, 0]).qd, want)
    with pytest.raises(ResolverError, match="result buffer"):
        ResolverResult(np.zeros(7))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"solver": "cvxopt_nonexistent"},
        {"dt": 0.0},
        {"damping": 0.0},
        {"position_limit_gain": 1.5},
        {"weights": [1, 1, 1]},
        {"weights": [1, 1, 1, 1, 1, -1]},
    ],
)
def test_bad_parameters(kwargs: dict, ur5: Robot) -> None:
    args = {"dt": DT, **kwargs}
    with pytest.raises(ConfigError) as exc:
        VelocityResolver(ur5, ur5.ee_frame_id, **args)
    if "solver" in kwargs:
        assert "daqp" in str(exc.value) and "osqp" in str(exc.value)


# --- property ----------------------------------------------------------------------------------
@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_qd_always_within_bounds(solver: str, ur5: Robot, panda: Robot) -> None:
    resolvers = {
        name: VelocityResolver(robot, robot.camera_frame_id, DT, solver=solver)
        for name, robot in (("ur5", ur5), ("panda", panda))
    }
    unit = st.floats(0.0, 1.0, allow_nan=False)

    @settings(
        max_examples=60 if solver == "daqp" else 30,
        deadline=None,
        derandomize=True,
        suppress_health_check=[HealthCheck.function_scoped_fixture],
    )
    @given(
        name=st.sampled_from(["ur5", "panda"]),
        u=st.lists(unit, min_size=7, max_size=7),
        twist=st.lists(st.floats(-5.0, 5.0, allow_nan=False), min_size=6, max_size=6),
    )
    def check(name: str, u: list[float], twist: list[float]) -> None:
        res = resolvers[name]
        robot = res.robot
        q = robot.q_min + np.array(u[: robot.nq]) * (robot.q_max - robot.q_min)  # in limits
        out = res.solve(q, np.array(twist))
        assert np.all(out.lb <= out.ub)
        assert np.all(out.qd >= out.lb) and np.all(out.qd <= out.ub)
        assert np.all(np.abs(out.qd) <= robot.v_max)
        q_next = integrate(robot, q, out.qd, DT)
        assert robot.limit_violation(q_next) == 0.0

    check()


def test_integrate_clamps_and_writes_out(ur5: Robot) -> None:
    q = ur5.q_home.copy()
    q[2] = ur5.q_max[2] - 1e-4
    qd = np.zeros(6)
    qd[2] = 1.0  # would overshoot by 9e-4 in one step
    qd[0] = 0.5
    out = np.empty(6)
    got = integrate(ur5, q, qd, DT, out=out)
    assert got is out
    assert out[2] == ur5.q_max[2]  # clamped exactly to the limit
    assert out[0] == pytest.approx(q[0] + 0.5 * DT, abs=1e-15)
