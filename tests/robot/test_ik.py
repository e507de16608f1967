"""The differential IK's reach: it stops at the first converged step after the geodesic,
with the configuration that following the whole path, then picking that step, gives."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from armservo.robot import Robot
from armservo.robot.ik import follow_poses, reach_pose_run
from armservo.robot.resolver import VelocityResolver


def _full_path_reach(robot: Robot, fid: int, q0: np.ndarray, T_goal: pin.SE3,
                     duration: float = 2.0, dt: float = 1e-2, polish: int = 200,
                     tol: float = 1e-10):
    """The reach as first written: the whole path and its polish, then the first step
    after the geodesic whose error is below ``tol``."""
    robot.forward(q0)
    T0 = robot.frame_pose(fid)
    delta = pin.log6(T0.actInv(T_goal)).vector
    n = max(2, int(math.ceil(duration / dt)))
    s = 0.5 * (1.0 - np.cos(np.pi * np.arange(n + 1) / n))
    path = [T0 * pin.exp6(pin.Motion(si * delta)) for si in s] + [T_goal] * polish
    run = follow_poses(robot, fid, q0, path, dt, VelocityResolver(robot, fid, dt))
    done = np.flatnonzero(run.translation_error + run.rotation_error < tol)
    k = int(done[done > n][0]) if np.any(done > n) else len(path) - 1
    return run.q[k], run.translation_error[k], run.rotation_error[k], k


@pytest.mark.parametrize("name", ["ur5", "panda"])
@pytest.mark.parametrize("offset", [(0.05, -0.03, 0.02, 0.1), (2.5, 1.5, 1.0, 2.5)])
def test_reach_stops_where_the_full_path_converges(name: str, offset: tuple,
                                                    request: pytest.FixtureRequest) -> None:
    robot: Robot = request.getfixturevalue(name)
    fid = robot.camera_frame_id
    robot.forward(robot.q_home)
    dx, dy, dz, ang = offset
    turn = pin.SE3(pin.utils.rpyToMatrix(ang, -0.5 * ang, 0.3 * ang), np.array([dx, dy, dz]))
    T_goal = robot.frame_pose(fid) * turn
    q, et, er, way = reach_pose_run(robot, fid, robot.q_home, T_goal)
    q_ref, et_ref, er_ref, k_ref = _full_path_reach(robot, fid, robot.q_home, T_goal)
    assert len(way.q) == k_ref + 1
    assert np.array_equal(q, q_ref)
    assert (et, er) == (et_ref, er_ref)
    if offset[0] < 1.0:  # reachable: converged just after the geodesic
        assert et + er < 1e-10 and k_ref < 250
    else:  # far out of reach: the whole polish, and the error says so
        assert k_ref == 400 and et > 1e-3


def test_pose_error_is_the_norms_of_the_log():
    """``(|v|, |w|)`` of ``log6(T^-1 T_d)``: numpy's norms, bit for bit."""
    from armservo.robot.ik import pose_error

    rng = np.random.default_rng(3)
    for _ in range(200):
        T, T_d = pin.SE3.Random(), pin.SE3.Random()
        T_d.translation *= 10.0 ** rng.uniform(-9, 1)
        xi = pin.log6(T.actInv(T_d)).vector
        assert pose_error(T, T_d) == (float(np.linalg.norm(xi[:3])),
                                      float(np.linalg.norm(xi[3:])))
