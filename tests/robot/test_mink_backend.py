"""The mink resolver backend and the MuJoCo model it runs on.

- the MuJoCo model: sites and collision geoms where Pinocchio has the frames and the
  geometry, the q/qpos and v/qvel map (the Kinova's continuous joints), obstacles as
  geoms, an MJCF file named in the config;
- MinkResolver against VelocityResolver on 1,000 random states and twists each for the
  UR5 and the Panda (no bound active): the same qd to 1e-6;
- the singularity damping passed on, the posture task's bound on the twist change;
- closed loop: a box in the camera's way stays >= d_min away; joint limits hold.
"""

from __future__ import annotations

import copy
import dataclasses

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from armservo.errors import ConfigError
from armservo.robot import VelocityResolver, integrate, load_robot
from armservo.robot.mink_resolver import POSTURE_COST, MinkResolver
from armservo.robot.mjcf import _link_of, _urdf_spec, build_mujoco
from armservo.robot.obstacles import CollisionSettings, Obstacle, Scene
from armservo.robot.redundancy import SecondaryObjective

DT = 1e-3


@pytest.fixture(scope="module")
def robots():
    return {name: load_robot(name) for name in ("ur5", "panda", "kinova")}


def _fk(robot, q, fid):
    pin.framesForwardKinematics(robot.model, robot.data, q)
    return robot.data.oMf[fid]


def _random_q(robot, rng, spread=0.5, margin=0.05):
    q = robot.q_home + rng.uniform(-spread, spread, robot.nq)
    return np.clip(q, robot.q_min + margin, robot.q_max - margin)


def _sigma_min(robot, q, fid):
    J = pin.computeFrameJacobian(robot.model, robot.data, q, fid, pin.LOCAL)
    return np.linalg.svd(J, compute_uv=False)[5]


# --- the MuJoCo model --------------------------------------------------------------
@pytest.mark.parametrize("name", ["ur5", "panda", "kinova"])
def test_sites_and_geoms_match_pinocchio(robots, name):
    """The camera site and every collision geom where Pinocchio has them, named and
    on the body of their link; mesh vertices in the same place."""
    robot = robots[name]
    ms = build_mujoco(robot)
    m = ms.model
    d = mujoco.MjData(m)
    cm = robot.collision_model
    assert ms.robot_geoms == tuple(g.name for g in cm.geometryObjects)
    gd = pin.GeometryData(cm)
    site = m.site(ms.site).id
    for _ in range(5):
        q = pin.randomConfiguration(robot.model, np.maximum(robot.q_min, -3.0),
                                    np.minimum(robot.q_max, 3.0))
        d.qpos[:] = ms.joint_map.qpos(q)
        mujoco.mj_kinematics(m, d)
        M = _fk(robot, q, robot.camera_frame_id)
        assert np.abs(d.site_xpos[site] - M.translation).max() < 1e-12
        assert np.abs(d.site_xmat[site].reshape(3, 3) - M.rotation).max() < 1e-12
        pin.updateGeometryPlacements(robot.model, robot.data, cm, gd, q)
        for i, go in enumerate(cm.geometryObjects):
            g = m.geom(go.name)
            assert m.body(m.geom_bodyid[g.id]).name == _link_of(robot.model, go.parentFrame)[0]
            Mg = gd.oMg[i]
            if m.geom_type[g.id] != mujoco.mjtGeom.mjGEOM_MESH:
                assert np.abs(d.geom_xpos[g.id] - Mg.translation).max() < 1e-12
                continue
            # MuJoCo recentres a mesh: compare the world bounding boxes of the vertices
            mid = m.geom_dataid[g.id]
            a, n = m.mesh_vertadr[mid], m.mesh_vertnum[mid]
            Rg = d.geom_xmat[g.id].reshape(3, 3)
            v_mj = m.mesh_vert[a:a + n] @ Rg.T + d.geom_xpos[g.id]
            v_pin = np.asarray(go.geometry.vertices()) @ Mg.rotation.T + Mg.translation
            assert np.abs(v_mj.min(0) - v_pin.min(0)).max() < 1e-6  # MuJoCo: float32
            assert np.abs(v_mj.max(0) - v_pin.max(0)).max() < 1e-6


def test_other_frame_as_site(robots):
    """A frame other than the camera's (a body, a fixed joint, a joint) becomes a site
    at Pinocchio's placement."""
    robot = robots["ur5"]
    q = _random_q(robot, np.random.default_rng(1))
    for fname in ("tool0", "wrist_3_joint", "ee_fixed_joint"):
        fid = robot.model.getFrameId(fname)
        ms = build_mujoco(robot, frame_id=fid)
        assert ms.site == fname
        d = mujoco.MjData(ms.model)
        d.qpos[:] = ms.joint_map.qpos(q)
        mujoco.mj_kinematics(ms.model, d)
        M = _fk(robot, q, fid)
        sid = ms.model.site(ms.site).id
        assert np.abs(d.site_xpos[sid] - M.translation).max() < 1e-12
        assert np.abs(d.site_xmat[sid].reshape(3, 3) - M.rotation).max() < 1e-12


def test_joint_map_round_trip_kinova(robots):
    """Kinova: nq = 9 (three (cos, sin) pairs), nv = 6; MuJoCo nq = nv = 6."""
    robot = robots["kinova"]
    ms = build_mujoco(robot)
    jm, m = ms.joint_map, ms.model
    assert (robot.nq, robot.nv, m.nq, m.nv) == (9, 6, 6, 6)
    assert not jm.identity
    rng = np.random.default_rng(2)
    d = mujoco.MjData(m)
    for _ in range(200):
        q = pin.randomConfiguration(robot.model, np.maximum(robot.q_min, -3.0),
                                    np.minimum(robot.q_max, 3.0))
        qpos = jm.qpos(q)
        assert np.abs(jm.q(qpos) - q).max() < 1e-15
        v = rng.normal(size=robot.nv)
        qvel = jm.qvel(v)
        assert np.array_equal(jm.v(qvel), v)
        # the same motion: a small step in both
        h = 1e-7
        step = jm.qpos(pin.integrate(robot.model, q, v * h)) - qpos
        step = (step + np.pi) % (2 * np.pi) - np.pi  # the angle wraps at pi
        assert np.abs(step / h - qvel).max() < 1e-6
    # and the same kinematics
    d.qpos[:] = jm.qpos(q)
    mujoco.mj_kinematics(m, d)
    M = _fk(robot, q, robot.camera_frame_id)
    assert np.abs(d.site_xpos[m.site(ms.site).id] - M.translation).max() < 1e-12


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_joint_map_identity(robots, name):
    jm = build_mujoco(robots[name]).joint_map
    assert jm.identity
    q = _random_q(robots[name], np.random.default_rng(3))
    assert np.array_equal(jm.qpos(q), q) and np.array_equal(jm.q(q), q)


def test_obstacles_are_geoms(robots):
    R = pin.rpy.rpyToMatrix(0.1, -0.2, 0.3)

    def at(x, y, z, rot=None):
        return pin.SE3(np.eye(3) if rot is None else rot, np.array([x, y, z]))

    obs = (Obstacle("crate", "box", (0.2, 0.3, 0.4), at(0.5, 0.1, 0.2, R)),
           Obstacle("pole", "cylinder", (0.04, 1.2), at(0.4, -0.3, 0.6)),
           Obstacle("ball", "sphere", (0.05,), at(0.0, 0.6, 0.3)),
           Obstacle("table", "plane", (), at(0.0, 0.0, -0.01)))
    ms = build_mujoco(robots["ur5"], Scene(obs))
    m, d = ms.model, mujoco.MjData(ms.model)
    assert ms.obstacle_geoms == ("crate", "pole", "ball", "table")
    T = mujoco.mjtGeom
    want = {"crate": (T.mjGEOM_BOX, [0.1, 0.15, 0.2]), "pole": (T.mjGEOM_CYLINDER, [0.04, 0.6]),
            "ball": (T.mjGEOM_SPHERE, [0.05]), "table": (T.mjGEOM_PLANE, [])}
    mujoco.mj_kinematics(m, d)
    for o in obs:
        g = m.geom(o.name)
        kind, size = want[o.name]
        assert m.geom_type[g.id] == kind and m.geom_bodyid[g.id] == 0
        assert np.allclose(m.geom_size[g.id][:len(size)], size)
        assert np.abs(d.geom_xpos[g.id] - o.pose.translation).max() < 1e-12
        assert np.abs(d.geom_xmat[g.id].reshape(3, 3) - o.pose.rotation).max() < 1e-12
        assert o.name not in ms.robot_geoms
    # the sphere's centre is 0.31 m above the table
    ft = np.zeros(6)
    assert mujoco.mj_geomDistance(m, d, m.geom("ball").id, m.geom("table").id, 1.0, ft) == \
        pytest.approx(0.31 - 0.05, abs=1e-9)
    with pytest.raises(ConfigError, match="already has a geom"):
        build_mujoco(robots["ur5"], Scene((Obstacle("base_link_0", "sphere", (0.1,),
                                                    pin.SE3.Identity()),)))


def test_mjcf_file_from_config(robots, tmp_path):
    """``model.mjcf``: its geoms kept (unnamed ones named), the locked fingers removed
    and fixed where Pinocchio locked them, the camera site added."""
    robot = robots["panda"]
    spec = _urdf_spec(robot)
    spec.body("panda_link4").add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.05, 0.1, 0])
    spec.body("panda_hand").add_geom(name="hand_box", type=mujoco.mjtGeom.mjGEOM_BOX,
                                     size=[0.02, 0.08, 0.03])
    path = tmp_path / "panda.xml"
    path.write_text(spec.to_xml())
    assert "panda_finger_joint1" in path.read_text()
    r2 = copy.copy(robot)
    r2.config = dataclasses.replace(robot.config, mjcf=path)
    ms = build_mujoco(r2)
    m = ms.model
    assert ms.robot_geoms == ("panda_link4_0", "hand_box")
    assert [m.joint(i).name for i in range(m.njnt)] == robot.joint_names
    q = _random_q(robot, np.random.default_rng(4))
    d = mujoco.MjData(m)
    d.qpos[:] = ms.joint_map.qpos(q)
    mujoco.mj_kinematics(m, d)
    M = _fk(robot, q, robot.camera_frame_id)
    # the XML keeps about 8 significant digits
    assert np.abs(d.site_xpos[m.site(ms.site).id] - M.translation).max() < 1e-6
    finger = robot.model.getFrameId("panda_leftfinger", pin.FrameType.BODY)
    Mf = _fk(robot, q, finger)
    assert np.abs(d.xpos[m.body("panda_leftfinger").id] - Mf.translation).max() < 1e-6


# --- the resolver ------------------------------------------------------------------
@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_same_qd_as_velocity_resolver(robots, name):
    """1,000 random states (within limits, sigma_min >= 0.05) and twists (no bound
    active): max |qd_mink - qd| <= 1e-6 (measured about 7e-8)."""
    robot = robots[name]
    fid = robot.camera_frame_id
    ref = VelocityResolver(robot, fid, DT)
    res = MinkResolver(robot, fid, DT)
    assert res._plain_daqp is False and res.backend == "mink"
    rng = np.random.default_rng(10)
    worst, n = 0.0, 0
    while n < 1000:
        q = _random_q(robot, rng)
        if _sigma_min(robot, q, fid) < 0.05:
            continue
        twist = rng.normal(size=6) * np.array([0.05, 0.05, 0.05, 0.1, 0.1, 0.1])
        a, b = ref.solve(q, twist), res.solve(q, twist)
        assert a.n_active == 0 and b.n_active == 0
        assert not a.below_threshold
        worst = max(worst, float(np.abs(a.qd - b.qd).max()))
        n += 1
    assert worst <= 1e-6
    assert res.report()["ticks"] == 1000


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_the_dynamics_limits_bound_mink_as_the_resolver(robots, name):
    """With the dynamics limits mink's answer goes through the resolver's rule: from rest
    with a large twist the acceleration (then jerk) bounds refuse the unbounded answer,
    which becomes the straight line toward it, the resolver's qd over a 40-tick ramp of
    commits; with a position bound binding as well, mink solves again within the tick's
    bounds (the resolver's QP), within them before any clipping. Where bounds bind, mink's
    metric ``Jlog`` (``I`` to ``|twist| dt / 2``, 4e-4 here) weighs the residual
    differently: 1e-4 rad/s (measured 4.3e-5)."""
    robot = robots[name]
    fid = robot.camera_frame_id
    ref = VelocityResolver(robot, fid, DT, dynamics_limits=True, ramp_in=0.0)
    res = MinkResolver(robot, fid, DT, dynamics_limits=True, ramp_in=0.0)
    assert res.bounds_limit is not None and MinkResolver(robot, fid, DT).bounds_limit is None
    raw = []
    real = res.solve_qp
    res.solve_qp = lambda *a: raw.append(real(*a)) or raw[-1]  # mink's own answer
    twist = np.array([0.3, -0.2, 0.25, 0.8, -0.6, 0.7])
    q = robot.q_home.copy()
    for _ in range(40):
        a, b = ref.solve(q, twist), res.solve(q, twist)
        assert a.n_active > 0  # the dynamics bounds bind
        assert np.abs(a.qd - b.qd).max() <= 1e-4
        assert np.all(raw[-1] >= res.lb - 1e-9) and np.all(raw[-1] <= res.ub + 1e-9)
        ref.commit(a.qd)
        res.commit(b.qd)
    # a joint against its upper position limit: the straight line is refused too
    q = robot.q_home.copy()
    q[0] = robot.q_max[0] - 1e-6
    J = pin.computeFrameJacobian(robot.model, robot.data, q, fid, pin.LOCAL)
    push = 0.5 * J[:, 0] / np.linalg.norm(J[:, 0])  # asks joint 0 to go up
    before = res.report()["bounded_ticks"]
    for _ in range(5):
        a, b = ref.solve(q, push), res.solve(q, push)
        assert np.all(raw[-1] >= res.lb - 1e-7) and np.all(raw[-1] <= res.ub + 1e-7)
        assert np.abs(a.qd - b.qd).max() <= 1e-4
        ref.commit(a.qd)
        res.commit(b.qd)
    assert res.report()["bounded_ticks"] > before


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_singularity_damping_passed_on(robots, name):
    """Below sigma_min = 0.02 the resolver's extra damping goes to mink as well: the
    same qd to 1e-3 relative (without it they differ by up to 60 times)."""
    robot = robots[name]
    fid = robot.camera_frame_id
    ref, res = VelocityResolver(robot, fid, DT), MinkResolver(robot, fid, DT)
    rng = np.random.default_rng(11)
    n = 0
    for _ in range(2000):
        q = pin.randomConfiguration(robot.model, np.maximum(robot.q_min, -3.0),
                                    np.minimum(robot.q_max, 3.0))
        twist = rng.normal(size=6) * 0.05
        a = ref.solve(q, twist)
        if not a.below_threshold or a.n_active:
            continue
        b = res.solve(q, twist)
        if b.n_active:
            continue
        scale = max(1e-3, float(np.abs(a.qd).max()))
        assert np.abs(a.qd - b.qd).max() <= 1e-3 * scale
        n += 1
        if n == 50:
            break
    assert n == 50
    assert res.report()["singularity_damped_ticks"] == 50


def test_posture_twist_bound(robots):
    """Panda with the posture objective: the twist changes by at most
    c^2 / (sigma_min^2 + c^2 + damping) |J (qd_ref - qd_0)| (module docstring), and
    the null-space part of qd_ref is realized at c^2 / (c^2 + damping) = 0.999."""
    robot = robots["panda"]
    fid = robot.camera_frame_id
    sec = SecondaryObjective("posture", 1.0)
    plain, post = MinkResolver(robot, fid, DT), MinkResolver(robot, fid, DT, secondary=sec)
    assert post.report()["posture_cost"] == POSTURE_COST
    rng = np.random.default_rng(12)
    q_target, c2 = sec.target(robot), POSTURE_COST ** 2
    worst_ratio, fractions = 0.0, []
    for _ in range(300):
        q = _random_q(robot, rng, spread=0.6, margin=0.1)
        twist = rng.normal(size=6) * 0.05
        a, b = plain.solve(q, twist), post.solve(q, twist)
        if a.below_threshold or a.n_active or b.n_active:
            continue
        J = pin.computeFrameJacobian(robot.model, robot.data, q, fid, pin.LOCAL)
        _, s, Vt = np.linalg.svd(J)
        qd_ref = sec.reference(robot, q, q_target)
        bound = c2 / (s[5] ** 2 + c2 + plain.damping) * np.linalg.norm(J @ (qd_ref - a.qd))
        worst_ratio = max(worst_ratio, np.linalg.norm(J @ (b.qd - a.qd)) / bound)
        n = Vt[6]  # the null space of J
        if abs(n @ qd_ref) > 1e-2:
            fractions.append(n @ (b.qd - a.qd) / (n @ qd_ref))
    assert worst_ratio <= 1.0 + 1e-3
    assert len(fractions) > 100
    assert np.allclose(fractions, c2 / (c2 + plain.damping), atol=1e-3)


def test_only_daqp(robots):
    with pytest.raises(ConfigError, match="daqp"):
        MinkResolver(robots["ur5"], robots["ur5"].camera_frame_id, DT, solver="osqp")


# --- closed loop -------------------------------------------------------------------
def _wall_run(robot, enabled, ticks=1200):
    """Push the camera at 0.2 m/s along its axis into a wall 12 cm ahead; the smallest
    robot-wall distance (mj_geomDistance) and the resolver."""
    M = _fk(robot, robot.q_home, robot.camera_frame_id)
    wall = Obstacle("wall", "box", (0.6, 0.6, 0.02),
                    pin.SE3(M.rotation, M.translation + 0.12 * M.rotation[:, 2]))
    scene = Scene((wall,), CollisionSettings(d_min=0.03, d_influence=0.10, gain=0.5,
                                             self_collision=True, enabled=enabled))
    res = MinkResolver(robot, robot.camera_frame_id, DT, scene=scene)
    m = res.mujoco.model
    d = mujoco.MjData(m)
    w = m.geom("wall").id
    geoms = [m.geom(g).id for g in res.mujoco.robot_geoms]
    q, twist, closest = robot.q_home.copy(), np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0]), np.inf
    for _ in range(ticks):
        q = integrate(robot, q, res.solve(q, twist).qd, DT)
        d.qpos[:] = res.joint_map.qpos(q)
        mujoco.mj_kinematics(m, d)
        closest = min(closest, min(mujoco.mj_geomDistance(m, d, g, w, 1.0, None)
                                   for g in geoms))
    return closest, res


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_wall_kept_at_d_min(robots, name):
    """With the collision limit the robot stops at d_min + buffer (0.0305 for 0.03; the
    buffer covers mink's overshoot) and never below d_min; without it the same twist goes
    10 cm into the wall."""
    robot = robots[name]
    closest, res = _wall_run(robot, True)
    rep = res.report()
    assert 0.03 <= closest < 0.03 + 2e-3  # it came close, and no closer than d_min
    assert rep["collision_active_ticks"] > 100 and rep["collision_pairs"] > 0
    assert rep["min_distance"] == pytest.approx(closest, abs=1e-3)
    closest_off, res_off = _wall_run(robot, False, ticks=800)
    assert closest_off < 0.0 and res_off.collision_limit is None


def test_self_pairs_close_at_home_left_out(robots):
    """Self pairs within d_influence at home are left out; obstacle pairs are not."""
    robot = robots["ur5"]
    M = _fk(robot, robot.q_home, robot.camera_frame_id)
    ball = Obstacle("ball", "sphere", (0.02,), pin.SE3(np.eye(3), M.translation))
    res = MinkResolver(robot, robot.camera_frame_id, DT, scene=Scene((ball,)))
    assert ("forearm_link_0", "wrist_2_link_0") in res.excluded_self_pairs
    m = res.mujoco.model
    names = {frozenset((m.geom(a).name, m.geom(b).name))
             for a, b in res.collision_limit.geom_id_pairs}
    assert not names & {frozenset(p) for p in res.excluded_self_pairs}
    assert {frozenset(("wrist_3_link_0", "ball")), frozenset(("ee_link_0", "ball"))} <= names


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_joint_limits_hold(robots, name):
    """Two joints 0.01 rad from a limit, large random twists, integrated by
    pinocchio.integrate alone after the resolver's clip: never outside the limits
    (beyond a rounding error), and limits are reached."""
    robot = robots[name]
    res = MinkResolver(robot, robot.camera_frame_id, DT)
    rng = np.random.default_rng(13)
    b = robot.bounded_q_idx
    lo, hi = robot.q_min[b], robot.q_max[b]
    closest, active = np.inf, 0
    for _ in range(6):
        q = robot.q_home.copy()
        for i in rng.choice(b, 2, replace=False):
            q[i] = robot.q_min[i] + 0.01 if rng.random() < 0.5 else robot.q_max[i] - 0.01
        twist = rng.normal(size=6) * np.array([0.3, 0.3, 0.3, 1.5, 1.5, 1.5])
        for _ in range(150):
            out = res.solve(q, twist)
            active += out.n_active
            q = pin.integrate(robot.model, q, out.qd * DT)
            assert np.all(q[b] >= lo - 1e-12) and np.all(q[b] <= hi + 1e-12)
            closest = min(closest, float(np.min(np.minimum(q[b] - lo, hi - q[b]))))
    assert active > 0 and closest < 1e-9
