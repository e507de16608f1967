"""Signed distances (Coal), the collision pairs and the velocity damper of the pinocchio
backend (armservo.robot.collision, armservo.robot.constrained)."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

from armservo.robot import Robot, VelocityResolver, integrate, load_robot
from armservo.robot.collision import (
    RECOVERY_SPEED,
    CollisionModel,
    bounding_capsule,
    srdf_disabled_pairs,
)
from armservo.robot.constrained import ConstrainedResolver
from armservo.robot.obstacles import CollisionSettings, Obstacle, Scene

DT = 1e-3


@pytest.fixture(scope="module")
def robots() -> dict[str, Robot]:
    return {"ur5": load_robot("ur5"), "panda": load_robot("panda")}


def _T(p, R=None) -> coal.Transform3s:
    return coal.Transform3s(np.eye(3) if R is None else R, np.array(p, dtype=float))


def _dist(g1, T1, g2, T2):
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    req.gjk_tolerance = 1e-9
    d = coal.distance(g1, T1, g2, T2, req, res)
    return d, res.getNearestPoint1(), res.getNearestPoint2(), res.normal


# --- Coal itself -------------------------------------------------------------------------
@pytest.mark.parametrize("x, expected", [(0.30, 0.15), (0.16, 0.01), (0.14, -0.01),
                                         (0.12, -0.03)])
def test_coal_signed_distance_sphere_box_cylinder(x: float, expected: float) -> None:
    """A sphere (r 0.05) at x on the axis of a box (half side 0.1) and a cylinder (radius 0.1):
    Coal's distance is signed (negative: penetration depth) and ``p2 - p1 = d n`` with
    ``n`` from the first shape to the second."""
    s = coal.Sphere(0.05)
    for other in (coal.Box(0.2, 0.2, 0.2), coal.Cylinder(0.1, 0.4)):
        d, p1, p2, n = _dist(s, _T([x, 0, 0]), other, _T([0, 0, 0]))
        assert d == pytest.approx(expected, abs=1e-9)
        np.testing.assert_allclose(n, [-1, 0, 0], atol=1e-9)
        np.testing.assert_allclose(p2 - p1, d * n, atol=1e-9)


def test_coal_signed_distance_box_box_and_halfspace() -> None:
    """Box against box (faces 1 cm into each other) and boxes and a cylinder against a
    half-space, separated and penetrating."""
    b = coal.Box(0.2, 0.2, 0.2)
    R = pin.rpy.rpyToMatrix(0.0, 0.0, 0.0)
    d, p1, p2, n = _dist(b, _T([0.19, 0.02, 0.0], R), b, _T([0, 0, 0]))
    assert d == pytest.approx(-0.01, abs=1e-8)
    np.testing.assert_allclose(p2 - p1, d * n, atol=1e-8)
    h = coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0)
    for z, expected in [(0.3, 0.2), (0.05, -0.05), (-0.02, -0.12)]:
        assert _dist(b, _T([0, 0, z]), h, _T([0, 0, 0]))[0] == pytest.approx(expected, abs=1e-8)
    Rx = pin.rpy.rpyToMatrix(np.pi / 2, 0.0, 0.0)  # the cylinder lying along y
    c = coal.Cylinder(0.05, 0.4)
    for z, expected in [(0.2, 0.15), (0.03, -0.02)]:
        assert _dist(c, _T([0, 0, z], Rx), h, _T([0, 0, 0]))[0] == pytest.approx(expected,
                                                                                abs=1e-8)


# --- analytic distances through the model -----------------------------------------------
def _box_geometry(robot: Robot) -> pin.GeometryObject:
    return next(g for g in robot.collision_model.geometryObjects
                if isinstance(g.geometry, coal.Box))


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_signed_distances_match_analytic(name: str, robots: dict[str, Robot]) -> None:
    """Obstacles at known offsets from a robot box geometry (the UR5's ee_link, a Panda
    finger), at a configuration away from home: each pair's signed distance is the
    analytic one, separated and penetrating."""
    robot = robots[name]
    g = _box_geometry(robot)
    h = g.geometry.halfSide
    q = robot.q_home.copy()
    q[0] += 1.2  # away from home: home keeps every obstacle pair (none is near there)
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    M = data.oMi[g.parentJoint] * g.placement  # the box's world pose at q
    R = M.rotation

    def at(p, rot=None):
        return pin.SE3(R if rot is None else R @ rot, M.act(np.array(p, dtype=float)))

    lie = pin.rpy.rpyToMatrix(np.pi / 2, 0, 0)  # a cylinder along the box's y axis
    low = M.translation[2] - float(np.abs(R[2]) @ h)  # the box's lowest corner
    cases = [  # obstacle, analytic distance
        (Obstacle("ball_out", "sphere", (0.02,), at([h[0] + 0.05, 0, 0])), 0.05 - 0.02),
        (Obstacle("ball_in", "sphere", (0.02,), at([0, h[1] + 0.012, 0])), 0.012 - 0.02),
        (Obstacle("box_out", "box", (0.04, 0.04, 0.04), at([0, 0, h[2] + 0.03])), 0.01),
        (Obstacle("box_in", "box", (0.04, 0.04, 0.04), at([-h[0] - 0.015, 0, 0])), -0.005),
        (Obstacle("rod_out", "cylinder", (0.02, 0.3), at([0, 0, -h[2] - 0.05], lie)), 0.03),
        (Obstacle("rod_in", "cylinder", (0.02, 0.3), at([0, 0, -h[2] - 0.016], lie)), -0.004),
        (Obstacle("floor", "plane", (), pin.SE3(np.eye(3), np.array([0, 0, low - 0.07]))), 0.07),
    ]
    for obstacle, expected in cases:
        cm = CollisionModel(robot, Scene((obstacle,), CollisionSettings(d_min=0.0)),
                            srdf=False)
        names = cm.pair_names
        assert (g.name, obstacle.name) in names, cm.excluded_at_home
        d = cm.distances(q)[names.index((g.name, obstacle.name))]
        assert d == pytest.approx(expected, abs=2e-6), obstacle.name


# --- pairs ----------------------------------------------------------------------------
def _table() -> Obstacle:
    return Obstacle("table", "plane", (), pin.SE3.Identity())


def test_pairs_panda(robots: dict[str, Robot]) -> None:
    """Panda: convex hulls, the SRDF's disabled pairs and the adjacent ones left out, the
    base link against the table left out as fixed, no self pair closer than d_influence
    at home."""
    robot = robots["panda"]
    cm = CollisionModel(robot, Scene((_table(),)))
    assert cm.srdf_path is not None and cm.srdf_path.name == "panda.srdf"
    kinds = {type(g.geometry).__name__ for g in cm.geometry_model.geometryObjects[:cm.n_robot]}
    assert kinds == {"Convex", "Box"}  # meshes -> hulls, the finger boxes kept
    disabled = srdf_disabled_pairs(cm.srdf_path)
    frame = {g.name: robot.model.frames[g.parentFrame].name
             for g in robot.collision_model.geometryObjects}
    joint = {g.name: g.parentJoint for g in robot.collision_model.geometryObjects}
    for a, b in cm.pair_names:
        if b == "table":
            assert joint[a] > 0
            continue
        assert frozenset((frame[a], frame[b])) not in disabled
        ja, jb = joint[a], joint[b]
        assert ja != jb and robot.model.parents[ja] != jb and robot.model.parents[jb] != ja
    assert ("panda_link0_0", "table", "fixed") in cm.excluded
    # the SRDF already disables the close self pairs: only the base on the table is left
    assert [(a, b) for a, b, _ in cm.excluded_at_home] == [("panda_link0_0", "table")]
    d = cm.distances(robot.q_home)
    assert d.min() >= 0.1
    # without the SRDF, the self pairs close at home are left out by distance instead
    cm2 = CollisionModel(robot, Scene((_table(),)), srdf=False)
    close = {(a, b) for a, b, dist in cm2.excluded_at_home}
    assert ("panda_link5_0", "panda_link7_0") in close
    assert all(dist < 0.1 for *_, dist in cm2.excluded_at_home)
    assert cm2.n_pairs > cm.n_pairs


def test_pairs_ur5(robots: dict[str, Robot]) -> None:
    """UR5: the two wrist pairs closer than d_influence at home are left out and listed,
    with the base on the table (fixed); the shoulder and upper arm stay constrained
    against the table (2.4 and 2.9 cm at home)."""
    robot = robots["ur5"]
    cm = CollisionModel(robot, Scene((_table(),)))
    assert cm.srdf_path is not None and cm.srdf_path.name == "ur5.srdf"
    assert {(a, b) for a, b, _ in cm.excluded_at_home} == {
        ("forearm_link_0", "ee_link_0"), ("wrist_1_link_0", "ee_link_0"),
        ("base_link_0", "table")}
    assert ("base_link_0", "table", "fixed") in cm.excluded
    d = dict(zip(cm.pair_names, cm.distances(robot.q_home), strict=True))
    assert 0.02 < d[("shoulder_link_0", "table")] < 0.03
    assert 0.02 < d[("upper_arm_link_0", "table")] < 0.035
    dist, pair = cm.closest(robot.q_home)
    assert pair == ("shoulder_link_0", "table") and dist == pytest.approx(
        d[("shoulder_link_0", "table")])
    # an obstacle through a moving link at home stays constrained (home is not the start)
    post = Obstacle("post", "cylinder", (0.03, 0.3), pin.SE3(np.eye(3), np.array([0, 0.13, 0.1])))
    cm3 = CollisionModel(robot, Scene((_table(), post)))
    d3 = dict(zip(cm3.pair_names, cm3.distances(robot.q_home), strict=True))
    assert min(d for (a, b), d in d3.items() if b == "post") < 0.0
    assert ("base_link_0", "post", "fixed") in cm3.excluded


def test_bounding_capsule_contains_points() -> None:
    rng = np.random.default_rng(0)
    for n in (1, 2, 8, 200):
        P = rng.normal(size=(n, 3)) * [0.3, 0.05, 0.02] + rng.normal(size=3)
        axis, r = bounding_capsule(P)
        a, b = axis
        u = b - a
        t = np.clip((P - a) @ u / max(u @ u, 1e-300), 0.0, 1.0)
        assert np.all(np.linalg.norm(P - (a + t[:, None] * u), axis=1) <= r)


def _busy_scene() -> Scene:
    return Scene((
        Obstacle("table", "plane", (), pin.SE3(np.eye(3), np.array([0, 0, -0.05]))),
        Obstacle("box", "box", (0.3, 0.2, 0.4),
                 pin.SE3(pin.rpy.rpyToMatrix(0.3, 0.2, 0.5), np.array([0.45, 0.1, 0.3]))),
        Obstacle("pole", "cylinder", (0.05, 1.0),
                 pin.SE3(pin.rpy.rpyToMatrix(0.5, 0, 0), np.array([0.0, 0.45, 0.5]))),
        Obstacle("ball", "sphere", (0.08,), pin.SE3(np.eye(3), np.array([-0.3, -0.3, 0.5])))),
        CollisionSettings(d_influence=0.3))


def _random_q(robot: Robot, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(np.maximum(robot.q_min, -3.0), np.minimum(robot.q_max, 3.0))


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_broad_phase_is_exact(name: str, robots: dict[str, Robot]) -> None:
    """The broad phase's bounds are below the distances, the minimum it reports is the
    exact one (to GJK's 1e-9, EPA's 1e-6 when penetrating) and its rows are exactly the
    pairs closer than d_influence."""
    robot = robots[name]
    cm = CollisionModel(robot, _busy_scene())
    rng = np.random.default_rng(1)
    for _ in range(100):
        q = _random_q(robot, rng)
        pin.computeJointJacobians(robot.model, robot.data, q)
        A, b = cm.constraints(q, DT)
        d = cm.distances(q)
        assert np.all(cm._lb <= d + 1e-9)
        # EPA's depth is good to its tolerance, 1e-6
        tol = 1e-9 if d.min() > 0 else 2e-6
        assert cm.last_min_distance == pytest.approx(d.min(), abs=tol)
        assert sorted(cm.last_active) == np.flatnonzero(d < 0.3).tolist()
        assert A.shape == (len(cm.last_active), robot.nv)
        keep = cm.settings.d_min + cm.settings.buffer
        expected = np.maximum(0.5 / DT * (d[cm.last_active] - keep), -RECOVERY_SPEED)
        np.testing.assert_allclose(b, expected, atol=2e-6 * 0.5 / DT)


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_constraint_rows_match_finite_differences(name: str, robots: dict[str, Robot]) -> None:
    """Each row is ``-d d/dq`` of its pair's signed distance: central differences (step
    1e-5 through ``pinocchio.integrate``) agree to 1e-7 (robot against box, half-space,
    sphere and itself, separated or penetrating). Against the cylinder, GJK's accuracy on
    a curved surface (about 1e-10 m) limits the difference quotient to ~1e-4."""
    robot = robots[name]
    cm = CollisionModel(robot, _busy_scene())
    rng = np.random.default_rng(3)
    h = 1e-5
    errors: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(25):
        q = _random_q(robot, rng)
        pin.computeJointJacobians(robot.model, robot.data, q)
        A, _ = cm.constraints(q, DT)
        rows = list(cm.last_active)
        d0 = cm.distances(q)
        G = np.zeros((len(rows), robot.nv))
        for i in range(robot.nv):
            e = np.zeros(robot.nv)
            e[i] = h
            G[:, i] = (cm.distances(pin.integrate(robot.model, q, e))[rows]
                       - cm.distances(pin.integrate(robot.model, q, -e))[rows]) / (2 * h)
        for r, k in enumerate(rows):
            curved = cm.pair_names[k][1] == "pole"
            if curved and d0[k] < 0:
                continue  # EPA's depth (1e-6) is too coarse for a difference quotient
            errors[curved].append(float(np.abs(-A[r] - G[r]).max()))
    flat, curved = np.array(errors[False]), np.array(errors[True])
    assert flat.size > 100 and curved.size > 20
    # a few rows sit where the closest features switch (not differentiable there)
    assert np.quantile(flat, 0.97) < 1e-7 and np.median(flat) < 1e-9
    assert np.quantile(curved, 0.97) < 2e-4


# --- the damper in a closed loop ---------------------------------------------------------
def _push_into_block(robot: Robot, res_scene: Scene | None = None, steps: int = 1200,
                     speed: float = 0.3, start: np.ndarray | None = None):
    """The end effector driven straight down at ``speed`` into a block under it; returns the
    resolver and the exact smallest distance after each step."""
    fid = robot.ee_frame_id
    robot.forward(robot.q_home)
    p = robot.data.oMf[fid].translation.copy()
    block = Obstacle("block", "box", (0.3, 0.3, 0.1),
                     pin.SE3(np.eye(3), p - np.array([0.0, 0.0, 0.2])))
    scene = Scene((block,)) if res_scene is None else res_scene
    res = ConstrainedResolver(robot, fid, DT, scene=scene)
    q = (robot.q_home if start is None else start).copy()
    dmin = []
    for _ in range(steps):
        pin.computeJointJacobians(robot.model, robot.data, q)
        R = pin.updateFramePlacement(robot.model, robot.data, fid).rotation
        twist = np.concatenate((R.T @ np.array([0.0, 0.0, -speed]), np.zeros(3)))
        out = res.solve(q, twist, forward=False)
        q = integrate(robot, q, out.qd, DT)
        dmin.append(res.collision.closest(q)[0])
    return res, np.array(dmin), q


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_damper_keeps_d_min(name: str, robots: dict[str, Robot]) -> None:
    """The twist asks for 0.36 m straight down, through a block 0.2 m under the end
    effector: the arm stops at d_min + buffer (2.05 cm) and never goes below it by more
    than the linearization error (measured 4.5e-8 m on the Panda, 7.6e-7 m on the UR5),
    far less than the buffer: d_min itself holds."""
    robot = robots[name]
    res, d, _ = _push_into_block(robot)
    keep = 0.02 + CollisionSettings().buffer
    assert d.min() >= 0.02
    assert d.min() >= keep - 2e-6
    assert d[-1] < keep + 1e-4  # it did get there: the constraint held it, not the twist
    rep = res.report()
    assert rep["relaxed_ticks"] == 0 and rep["collision_active_ticks"] > 100
    assert rep["min_distance"] == pytest.approx(d.min(), abs=1e-4)
    assert rep["closest_pair"][1] == "block"


def test_damper_recovers_from_inside_d_min(robots: dict[str, Robot]) -> None:
    """Started with the flange 1 cm inside d_min of the block and still pushed down: the
    row asks for RECOVERY_SPEED (5 cm/s) away, the arm backs out at that speed, reaches
    d_min after about 200 ticks and stays there."""
    robot = robots["ur5"]
    fid = robot.ee_frame_id
    _, _, q_near = _push_into_block(robot, steps=1200)  # 2 cm above the block
    robot.forward(robot.q_home)
    p = robot.data.oMf[fid].translation.copy()
    block = Obstacle("block", "box", (0.3, 0.3, 0.1),
                     pin.SE3(np.eye(3), p - np.array([0.0, 0.0, 0.19])))  # 1 cm higher
    start = CollisionModel(robot, Scene((block,))).closest(q_near)[0]
    assert start == pytest.approx(0.01 + CollisionSettings().buffer, abs=1e-4)
    res, d, _ = _push_into_block(robot, Scene((block,)), steps=400, start=q_near)
    step = np.diff(d[:150])
    assert step.min() > 0.95 * RECOVERY_SPEED * DT and step.max() < 1.01 * RECOVERY_SPEED * DT
    assert d[250:].min() >= 0.02 - 2e-6
    assert res.report()["relaxed_ticks"] == 0


def test_damper_relaxed_when_no_joint_can_recover(robots: dict[str, Robot]) -> None:
    """A ball just above the UR5's shoulder on the base axis, 15 mm from it: no joint
    changes that distance, so the row asking it to grow is infeasible on every tick. It is
    relaxed to "no closer": the twist is still met, the distance stays."""
    robot = robots["ur5"]
    pair = ("shoulder_link_0", "ball")
    ball = Obstacle("ball", "sphere", (0.01,), pin.SE3(np.eye(3), np.array([0, 0, 0.176])))
    cm = CollisionModel(robot, Scene((ball,)))
    d0 = dict(zip(cm.pair_names, cm.distances(robot.q_home), strict=True))[pair]
    assert 0.01 < d0 < 0.02
    res = ConstrainedResolver(robot, robot.ee_frame_id, DT, scene=Scene((ball,)))
    q = robot.q_home.copy()
    twist = np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.2])
    for _ in range(200):
        out = res.solve(q, twist)
        assert out.twist_error < 1e-6
        q = integrate(robot, q, out.qd, DT)
    d = dict(zip(res.collision.pair_names, res.collision.distances(q), strict=True))
    assert d[pair] == pytest.approx(d0, abs=1e-9)
    rep = res.report()
    assert rep["relaxed_ticks"] == 200 and rep["slack_ticks"] == 0
    assert res.last_relaxed_pair == pair


def test_collision_disabled_measures_only(robots: dict[str, Robot]) -> None:
    """``enabled = False``: the same qd as the plain resolver, distances still reported."""
    robot = robots["panda"]
    fid = robot.ee_frame_id
    scene = Scene((_table(),), CollisionSettings(enabled=False))
    # daqp on every tick in both (the lean tick's J and closed form differ by rounding)
    res = ConstrainedResolver(robot, fid, DT, scene=scene, closed_form=False)
    plain = VelocityResolver(robot, fid, DT, closed_form=False)
    rng = np.random.default_rng(2)
    for _ in range(50):
        q = _random_q(robot, rng)
        twist = rng.normal(size=6) * 0.1
        a, b = plain.solve(q, twist), res.solve(q, twist)
        assert np.array_equal(a.qd, b.qd)
        d = res.collision.distances(q)
        assert res.last_min_distance == pytest.approx(d.min(), abs=1e-9)
    rep = res.report()
    assert rep["collision_near_ticks"] == 0 and rep["min_distance"] is not None
