"""Quaternions in the dissertation's convention (2-15), Shuster's extraction and conversions."""

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from armservo.errors import InvalidMeasurementError
from armservo.geometry.rotations import (
    angular_velocity_from_quaternion_rate,
    error_quaternion,
    quaternion_from_pinocchio,
    quaternion_from_rotation,
    quaternion_from_scipy,
    quaternion_rate,
    quaternion_to_pinocchio,
    quaternion_to_scipy,
    rotation_from_quaternion,
    skew,
)


def _random_rotations(n, seed=0):
    rots = Rotation.random(n, random_state=seed).as_matrix()
    # 180 deg about random axes and about the coordinate axes, and near q0 = 0
    axes = np.random.default_rng(seed).normal(size=(50, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    half = Rotation.from_rotvec(axes * np.pi).as_matrix()
    near = Rotation.from_rotvec(axes * (np.pi - 1e-7)).as_matrix()
    basis = np.array([np.diag([1, -1, -1]), np.diag([-1, 1, -1]), np.diag([-1, -1, 1]), np.eye(3)])
    return np.concatenate([rots, half, near, basis.astype(float)])


def test_formula_2_15_is_transpose_of_hamilton():
    q = np.array([0.3, -0.5, 0.7, 0.1])
    q /= np.linalg.norm(q)
    R = rotation_from_quaternion(q)
    q0, qv = q[0], q[1:]
    expected = (q0**2 - qv @ qv) * np.eye(3) + 2 * np.outer(qv, qv) - 2 * q0 * skew(qv)
    np.testing.assert_allclose(R, expected, atol=1e-15)
    hamilton = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()
    np.testing.assert_allclose(R, hamilton.T, atol=1e-15)


def test_shuster_round_trip_10000_rotations_including_180_deg():
    Rs = _random_rotations(10_000)
    worst_R, worst_norm = 0.0, 0.0
    for R in Rs:
        q = quaternion_from_rotation(R)
        assert q[0] >= 0.0
        worst_norm = max(worst_norm, abs(np.linalg.norm(q) - 1.0))
        worst_R = max(worst_R, np.abs(rotation_from_quaternion(q) - R).max())
    assert worst_R < 1e-12
    assert worst_norm < 1e-12


def test_round_trip_from_quaternions_near_q0_zero():
    rng = np.random.default_rng(1)
    for _ in range(2000):
        qv = rng.normal(size=3)
        qv /= np.linalg.norm(qv)
        q0 = abs(rng.normal()) * 1e-9
        q = np.concatenate([[q0], qv]) / np.hypot(q0, 1.0)
        back = quaternion_from_rotation(rotation_from_quaternion(q))
        # q and -q are the same rotation; q0 >= 0 is kept
        assert min(np.abs(back - q).max(), np.abs(back + q).max()) < 1e-12


def test_conversions_to_pinocchio_and_scipy():
    for R in _random_rotations(500, seed=3):
        q = quaternion_from_rotation(R)
        np.testing.assert_allclose(quaternion_to_pinocchio(q).matrix(), R, atol=1e-12)
        np.testing.assert_allclose(
            Rotation.from_quat(quaternion_to_scipy(q)).as_matrix(), R, atol=1e-12
        )
        # q and -q are one rotation (both have q0 = 0 at exactly 180 deg)
        qp = quaternion_from_pinocchio(pin.Quaternion(R))
        qs = quaternion_from_scipy(Rotation.from_matrix(R).as_quat())
        for other in (qp, qs):
            assert other[0] >= 0.0
            assert min(np.abs(other - q).max(), np.abs(other + q).max()) < 1e-12


def test_error_quaternion_3_5_matches_matrix_error():
    Rs = _random_rotations(200, seed=4)
    for R, Rd in zip(Rs[:100], Rs[100:200], strict=True):
        qt = error_quaternion(quaternion_from_rotation(R), quaternion_from_rotation(Rd))
        assert abs(np.linalg.norm(qt) - 1) < 1e-12  # Appendix A
        np.testing.assert_allclose(rotation_from_quaternion(qt), R @ Rd.T, atol=1e-12)


def test_kinematics_3_12_and_3_14_are_inverse_and_match_body_rotation():
    rng = np.random.default_rng(5)
    for _ in range(200):
        R = Rotation.random(random_state=rng.integers(1 << 30)).as_matrix()
        w = rng.normal(size=3)
        q = quaternion_from_rotation(R)
        qdot = quaternion_rate(q, w)
        np.testing.assert_allclose(angular_velocity_from_quaternion_rate(q, qdot), w, atol=1e-12)
        # the frame F turns with body rate w: R(t) of F* relative to F obeys R' = -[w]x R
        h = 1e-6
        Rn = Rotation.from_rotvec(-w * h).as_matrix() @ R
        qn = quaternion_from_rotation(Rn)
        qn = qn if qn @ q > 0 else -qn
        np.testing.assert_allclose((qn - q) / h, qdot, atol=1e-5)


def test_bad_quaternion_raises():
    with pytest.raises(InvalidMeasurementError):
        rotation_from_quaternion([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(InvalidMeasurementError):
        quaternion_from_rotation(np.full((3, 3), np.nan))
