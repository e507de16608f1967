"""The null-space objective of the pinocchio backend (armservo.robot.constrained, stage 2)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from armservo.robot import Robot, VelocityResolver, integrate
from armservo.robot.constrained import ConstrainedResolver, null_basis, null_space_step
from armservo.robot.obstacles import Obstacle, Scene
from armservo.robot.redundancy import SecondaryObjective, joint_limit_margin

DT = 1e-3


@pytest.mark.parametrize("nv", [7, 9])
def test_null_basis(nv: int) -> None:
    """Orthonormal rows orthogonal to J's rows, also for a rank-deficient J."""
    rng = np.random.default_rng(0)
    for rank in (6, 4):
        J = rng.normal(size=(6, rank)) @ rng.normal(size=(rank, nv))
        N = np.empty((nv - 6, nv))
        null_basis(J, N)
        assert np.abs(J @ N.T).max() < 1e-14 * np.abs(J).max() * nv
        np.testing.assert_allclose(N @ N.T, np.eye(nv - 6), atol=1e-14)


def _feasible_cases(robot: Robot, n: int, seed: int = 1):
    """Random configurations 0.2 rad inside the limits, above the singularity threshold,
    and twists ``J qd`` with ``qd`` at most half way to its bounds: twists the bounds
    allow (about 1 in 7 configurations is below the threshold, where the singularity
    damping biases the twist on purpose: skipped)."""
    rng = np.random.default_rng(seed)
    res = VelocityResolver(robot, robot.camera_frame_id, DT)
    k = 0
    while k < n:
        q = rng.uniform(robot.q_min + 0.2, robot.q_max - 0.2)
        pin.computeJointJacobians(robot.model, robot.data, q)
        J = pin.getFrameJacobian(robot.model, robot.data, robot.camera_frame_id, pin.LOCAL)
        lb, ub = res.bounds(q)
        twist = J @ (0.5 * rng.uniform(lb, ub))
        if res.solve(q, twist).below_threshold:
            continue
        k += 1
        yield q, twist


@pytest.mark.parametrize("kind", ["posture", "margin"])
def test_secondary_keeps_the_twist(kind: str, panda: Robot) -> None:
    """On 1000 random feasible states and twists of the Panda the achieved twist with the
    objective is stage 1's to 1e-9 (measured: 2e-15), while qd does move towards qd_ref."""
    fid = panda.camera_frame_id
    primary = ConstrainedResolver(panda, fid, DT)
    objective = SecondaryObjective(kind, 1.0)
    res = ConstrainedResolver(panda, fid, DT, secondary=objective)
    assert res.hierarchical
    worst, closer = 0.0, 0
    target = objective.target(panda)
    for q, twist in _feasible_cases(panda, 1000):
        a, b = primary.solve(q, twist), res.solve(q, twist)
        assert a.twist_error < 1e-6  # feasible: stage 1 meets it
        worst = max(worst, float(np.abs(b.achieved_twist - a.achieved_twist).max()))
        ref = objective.reference(panda, q, target)
        closer += np.linalg.norm(b.qd - ref) < np.linalg.norm(a.qd - ref) - 1e-9
        assert np.all(b.qd >= b.lb) and np.all(b.qd <= b.ub)
    assert worst <= 1e-9
    assert closer >= 990  # the objective did act
    rep = res.report()
    assert rep["stage2_ticks"] == 1000 and rep["stage2_failures"] == 0
    assert rep["secondary"] == kind


def test_line_step_matches_the_qp(panda: Robot) -> None:
    """For one null direction the closed form equals daqp's solution of the same QP."""
    fid = panda.camera_frame_id
    res = VelocityResolver(panda, fid, DT)
    objective = SecondaryObjective("posture", 3.0)
    worst = 0.0
    for q, twist in _feasible_cases(panda, 200, seed=2):
        out = res.solve(q, twist)
        J = pin.getFrameJacobian(panda.model, panda.data, fid, pin.LOCAL)
        ref = objective.reference(panda, q)
        a = null_space_step(J, out.qd, ref, out.lb, out.ub)
        b = null_space_step(J, out.qd, ref, out.lb, out.ub, use_qp=True)
        worst = max(worst, float(np.abs(a - b).max()))
    assert worst < 1e-9


def test_secondary_with_collision_rows(panda: Robot) -> None:
    """With a block under the hand (collision rows on every tick) stage 2 still keeps the
    achieved twist and makes no row worse than stage 1 left it."""
    fid = panda.camera_frame_id
    panda.forward(panda.q_home)
    p = panda.data.oMf[panda.ee_frame_id].translation
    block = Obstacle("block", "box", (0.4, 0.4, 0.1),
                     pin.SE3(np.eye(3), p - np.array([0.0, 0.0, 0.16])))
    scene = Scene((block,))
    primary = ConstrainedResolver(panda, fid, DT, scene=scene)
    res = ConstrainedResolver(panda, fid, DT, scene=scene,
                              secondary=SecondaryObjective("margin", 2.0))
    rng = np.random.default_rng(4)
    worst, worst_primary, rows = 0.0, 0.0, 0
    for _ in range(300):
        q = panda.q_home + rng.normal(size=7) * 0.05
        twist = rng.normal(size=6) * 0.05
        a = primary.solve(q, twist)
        out = res.solve(q, twist)
        J = res.P[7 + 7:7 + 13]  # the tick's J
        worst = max(worst, float(np.abs(J @ (out.qd - res.last_qd1)).max()))
        # the primary resolver alone: its own Coal calls differ at GJK's tolerance
        worst_primary = max(worst_primary,
                            float(np.abs(out.achieved_twist - a.achieved_twist).max()))
        if res.last_constraints is not None:
            A, b = res.last_constraints
            rows += 1
            assert np.all(A @ out.qd <= np.maximum(b, A @ res.last_qd1) + 1e-12)
    assert worst <= 1e-9 and worst_primary < 1e-6 and rows > 250
    assert res.report()["relaxed_ticks"] > 0  # some states start inside d_min


def test_margin_objective_raises_the_smallest_margin(panda: Robot) -> None:
    """Three seconds turning the camera about its axis at 0.2 rad/s from home with joint 1 at
    -2.3 rad (0.6 rad from its limit): with ``margin`` the self-motion takes joint 1 back
    towards mid-range and the smallest joint-limit margin of the run is 0.60 rad, without
    it the turn takes joint 1 to 0.45 rad of its limit. (The objective pulls every joint
    towards mid-range with the same weight; it does not raise the smallest margin on every
    run: e.g. translating along the camera's y from the same start, 0.43 vs 0.50 rad.)"""
    fid, dt = panda.camera_frame_id, 2e-3
    q0 = panda.q_home.copy()
    q0[0] = -2.3
    twist = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.2])
    smallest = {}
    for kind in ("none", "margin"):
        res = ConstrainedResolver(panda, fid, dt, secondary=SecondaryObjective(kind, 2.0))
        q, m, err = q0.copy(), np.inf, 0.0
        for _ in range(int(3.0 / dt)):
            out = res.solve(q, twist)
            err = max(err, out.twist_error)
            q = integrate(panda, q, out.qd, dt)  # pin.integrate, then the limits' clamp
            m = min(m, joint_limit_margin(panda, q))
        smallest[kind] = m
        assert err < 1e-6  # the twist was met all along, with or without the objective
    assert smallest["margin"] > smallest["none"] + 0.1
    assert smallest["margin"] >= joint_limit_margin(panda, q0) - 1e-3


def test_plain_when_nothing_to_add(panda: Robot, ur5: Robot) -> None:
    """No scene and no objective (or one on a 6-joint arm): bit for bit the plain resolver."""
    rng = np.random.default_rng(5)
    for robot, secondary in ((panda, None), (panda, SecondaryObjective("none")),
                             (ur5, SecondaryObjective("posture"))):
        fid = robot.camera_frame_id
        plain = VelocityResolver(robot, fid, DT, closed_form=False)  # daqp on every tick
        res = ConstrainedResolver(robot, fid, DT, secondary=secondary, closed_form=False)
        lean = VelocityResolver(robot, fid, DT)  # the closed form where no bound binds
        assert not res.hierarchical and res.backend == "pinocchio"
        for _ in range(100):
            q = rng.uniform(np.maximum(robot.q_min, -3), np.minimum(robot.q_max, 3))
            twist = rng.normal(size=6) * 0.2
            a, b, c = plain.solve(q, twist), res.solve(q, twist), lean.solve(q, twist)
            assert np.array_equal(a.R, b.R, equal_nan=True)
            # daqp's own error on the Panda's H (condition ~1 / damping) is ~1e-7
            np.testing.assert_allclose(c.qd, a.qd, rtol=0, atol=1e-6 * np.abs(a.qd).max())
            np.testing.assert_allclose(c.achieved_twist, a.achieved_twist, rtol=0,
                                       atol=1e-10 * max(1.0, np.abs(a.achieved_twist).max()))
        assert res.report()["ticks"] == 100
