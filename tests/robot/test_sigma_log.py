"""sigma_min of every logged tick (armservo.robot.sigma_log): LAPACK's SVD where the
verified inverse iteration cannot vouch for its answer, and within 1e-10 of it (in
sigma^2) where it can, on smooth paths, random configurations, through a singularity and
with NaN."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from armservo.robot import load_robot
from armservo.robot.sigma_log import sigma_min_from, smallest_singular_values


def _jacobians(robot, qs: np.ndarray, fid: int) -> np.ndarray:
    data = robot.model.createData()
    return np.array([pin.computeFrameJacobian(robot.model, data, q, fid, pin.LOCAL)
                     for q in qs])


def _svd(J: np.ndarray) -> np.ndarray:
    return np.linalg.svd(J, compute_uv=False)[:, -1]


@pytest.fixture(scope="module", params=["ur5", "panda", "kinova", "so101"])
def robot(request):
    return load_robot(request.param)


def test_a_smooth_path_equals_lapack(robot):
    rng = np.random.default_rng(1)
    t = np.linspace(0.0, 2.0, 2001)[:, None]
    qs = robot.q_home + 0.3 * np.sin(t * rng.uniform(0.5, 2.0, robot.nq)
                                     + rng.uniform(0.0, 6.0, robot.nq))
    J = _jacobians(robot, qs, robot.camera_frame_id)
    ref, got = _svd(J), smallest_singular_values(J)
    assert np.max(np.abs(got - ref) / ref) < 1e-12
    # the iteration did the work: from tick 1 on, it verified every tick
    out = np.empty(len(J))
    out[0] = ref[0]
    v = np.linalg.eigh(J[0].T @ J[0] if robot.nv <= 6 else J[0] @ J[0].T)[1][:, 0].copy()
    assert sigma_min_from(J, 1, v, out) == len(J)


def test_random_configurations_are_within_the_verified_bound(robot):
    rng = np.random.default_rng(2)
    qs = robot.q_home + rng.uniform(-1.0, 1.0, (400, robot.nq))
    J = _jacobians(robot, qs, robot.camera_frame_id)
    ref, got = _svd(J), smallest_singular_values(J)
    assert np.all(np.abs(got ** 2 - ref ** 2) <= 1e-10 * ref ** 2 * (1 + 1e-6))


def test_through_a_singularity_and_nan():
    """The UR5's elbow straightening to q3 = 0 (sigma_min -> 0): LAPACK's values near it,
    NaN for a NaN row, the ticks after it as before."""
    ur5 = load_robot("ur5")
    qs = np.tile(ur5.q_home, (300, 1))
    qs[:, 2] = np.linspace(0.3, 0.0, 300)
    J = _jacobians(ur5, qs, ur5.ee_frame_id)
    J[150] = np.nan
    ref = np.full(len(J), np.nan)
    ok = np.arange(len(J)) != 150
    ref[ok] = _svd(J[ok])
    got = smallest_singular_values(J)
    assert np.isnan(got[150]) and np.all(np.isfinite(got[ok]))
    assert ref[-1] < 1e-12 and got[-1] == ref[-1]  # LAPACK's, where the Gram loses digits
    assert np.all(np.abs(got[ok] - ref[ok]) <= 1e-10 * ref[ok] + 1e-15)
    assert smallest_singular_values(np.zeros((0, 6, 6))).shape == (0,)


def test_a_wrong_warm_start_is_caught():
    """Started from the eigenvector of the largest eigenvalue and a far-off value, the
    iteration either converges or hands the tick back: never a wrong number."""
    ur5 = load_robot("ur5")
    J = _jacobians(ur5, np.tile(ur5.q_home, (5, 1)), ur5.camera_frame_id)
    ref = _svd(J)
    w, V = np.linalg.eigh(J[0].T @ J[0])
    for start, value in ((V[:, -1].copy(), np.sqrt(w[-1])), (V[:, 0].copy(), 1e-3)):
        out = np.full(len(J), np.nan)
        out[0] = value
        k = sigma_min_from(J, 1, start, out)
        assert np.all(np.abs(out[1:k] - ref[1:k]) <= 1e-10 * ref[1:k])
        assert np.all(np.isnan(out[k:]))
