"""Rotations and unit quaternions in the dissertation's convention.

A quaternion is ``q = (q0, qv)``, scalar first, and maps to a rotation matrix by
the *aerospace* formula (2-15)::

    R(q) = (q0^2 - qv.qv) I + 2 qv qv^T - 2 q0 [qv]x

so ``R(q)`` is the transpose of the usual (Hamilton, robotics) rotation of ``q``.
Pinocchio and scipy store Hamilton quaternions as (x, y, z, w); the converters at
the bottom of this module are the only places where the conventions meet.

The ``*_2_15``, ``*_2_20``, ``*_3_5``, ``*_3_12`` and ``*_3_14`` functions are the
compiled kernels; the others validate their input and call them.
"""

from __future__ import annotations

import math

import numpy as np

from armservo._jit import kernel
from armservo._values import eye3, mat3_of, quat, vec3, vec3_of, vec4, vec4_of
from armservo.errors import InvalidMeasurementError
from armservo.geometry.checks import as_matrix3, as_vector
from armservo.geometry.linalg3 import cross, dot, outer, skew

__all__ = [
    "skew",
    "rot_x",
    "rot_y",
    "rot_z",
    "rotation_2_15",
    "quaternion_2_20",
    "error_quaternion_3_5",
    "quaternion_rate_3_12",
    "angular_velocity_3_14",
    "theta_u",
    "rotation_from_quaternion",
    "quaternion_from_rotation",
    "error_quaternion",
    "quaternion_rate",
    "angular_velocity_from_quaternion_rate",
    "quaternion_to_pinocchio",
    "quaternion_from_pinocchio",
    "quaternion_to_scipy",
    "quaternion_from_scipy",
    "project_to_so3",
]


def rot_x(angle: float) -> np.ndarray:
    """Right-handed elementary rotation about x by ``angle`` rad."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> np.ndarray:
    """Right-handed elementary rotation about y by ``angle`` rad."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> np.ndarray:
    """Right-handed elementary rotation about z by ``angle`` rad."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# --- kernels -----------------------------------------------------------------------
@kernel
def rotation_2_15(q: np.ndarray) -> np.ndarray:
    """``R(q) = (q0^2 - qv.qv) I + 2 qv qv^T - 2 q0 [qv]x`` of a unit quaternion, (2-15)."""
    q0, qv = q[0], vec4_of(q)[1:]
    return (q0 * q0 - dot(qv, qv)) * eye3() + 2.0 * outer(qv, qv) - 2.0 * q0 * skew(qv)


@kernel
def quaternion_2_20(R: np.ndarray) -> np.ndarray:
    """Unit quaternion of a rotation by Shuster's method, (2-20)-(2-24), with ``q0 >= 0``.

    The largest of the four squared terms of (2-20) is the pivot, so the extraction
    stays accurate at 180 deg and near ``q0 = 0``.
    """
    R = mat3_of(R)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    s = vec4(tr + 1.0, 1.0 + 2.0 * R[0, 0] - tr, 1.0 + 2.0 * R[1, 1] - tr,
             1.0 + 2.0 * R[2, 2] - tr)  # (2-20): 4 q_k^2
    w = vec3(R[1, 2] - R[2, 1], R[2, 0] - R[0, 2], R[0, 1] - R[1, 0])  # 4 q0 qv
    S = R + R.T  # off-diagonal: 4 (qj qk + qk qj) / 2
    k = 0  # np.argmax: the first largest, or the first NaN
    for j in range(1, 4):
        if s[j] > s[k] or (math.isnan(s[j]) and not math.isnan(s[k])):
            k = j
    qk = 0.5 * math.sqrt(s[k])
    f = 0.25 / qk
    if k == 0:  # (2-21)
        q = quat(qk, w * f)
    else:  # (2-22)-(2-24)
        j = k - 1
        r = S[j] * f
        q = vec4(w[j] * f, qk if j == 0 else r[0], qk if j == 1 else r[1],
                 qk if j == 2 else r[2])
    return -q if q[0] < 0.0 else q


@kernel
def error_quaternion_3_5(q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``q~`` of ``R~ = R Rd^T``, (3-5): ``q~0 = q0 q0d + qv.qvd``,
    ``q~v = q0d qv - q0 qvd + qv x qvd``."""
    q, qd = vec4_of(q), vec4_of(qd)
    qv, qdv = q[1:], qd[1:]
    return quat(q[0] * qd[0] + dot(qv, qdv), qd[0] * qv - q[0] * qdv + cross(qv, qdv))


@kernel
def quaternion_rate_3_12(q: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``q_dot = 1/2 [-qv^T; q0 I + [qv]x] w`` for the body angular velocity ``w``, (3-12)."""
    qv, w = vec4_of(q)[1:], vec3_of(w)
    return quat(-0.5 * dot(qv, w), 0.5 * (q[0] * w + cross(qv, w)))


@kernel
def angular_velocity_3_14(q: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
    """``w = 2 (q0 qv_dot - qv q0_dot) - 2 qv^x qv_dot``, (3-14)."""
    qv, qv_dot = vec4_of(q)[1:], vec4_of(q_dot)[1:]
    return 2.0 * (q[0] * qv_dot - qv * q_dot[0]) - 2.0 * cross(qv, qv_dot)


@kernel
def theta_u(q: np.ndarray) -> np.ndarray:
    """``theta u``, the rotation vector of ``R(q)^T`` for the (2-15) quaternion ``q``
    (``q_v = sin(theta/2) u``; the shorter way, ``theta <= pi``)."""
    qv = vec4_of(q)[1:] if q[0] >= 0.0 else -vec4_of(q)[1:]
    s = math.sqrt(dot(qv, qv))
    if s < 1e-8:  # theta / sin(theta / 2) -> 2
        return 2.0 * qv
    return (2.0 * math.atan2(s, abs(q[0])) / s) * qv


# --- validating wrappers -------------------------------------------------------------
def _vector(x, n: int, name: str) -> np.ndarray:
    return as_vector(x, n, name)


def rotation_from_quaternion(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion (normalized first), (2-15), (2-16).

    Raises
    ------
    InvalidMeasurementError
        Non-finite, wrongly shaped or zero quaternion.
    """
    q = _vector(q, 4, "quaternion")
    n = math.sqrt(float(q @ q))
    if n < 1e-12:
        raise InvalidMeasurementError(f"not a unit quaternion: {q}")
    return rotation_2_15(q / n)


def quaternion_from_rotation(R: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Unit quaternion ``(q0, qv)``, ``q0 >= 0``, of a rotation matrix, (2-20)-(2-24).

    Raises
    ------
    InvalidMeasurementError
        NaN, inf, or a wrong shape or dtype.
    """
    q = quaternion_2_20(as_matrix3(R, "rotation matrix"))
    if out is None:
        return q
    out[:] = q
    return out


def error_quaternion(q: np.ndarray, qd: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Error quaternion ``q~`` of ``R~ = R Rd^T``, (3-5)."""
    r = error_quaternion_3_5(_vector(q, 4, "q"), _vector(qd, 4, "q_d"))
    if out is None:
        return r
    out[:] = r
    return out


def quaternion_rate(q: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Quaternion kinematics ``q_dot`` for the body angular velocity ``w``, (3-12)."""
    return quaternion_rate_3_12(_vector(q, 4, "q"), _vector(w, 3, "w"))


def angular_velocity_from_quaternion_rate(q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
    """Body angular velocity from a quaternion and its rate, (3-14)."""
    return angular_velocity_3_14(_vector(q, 4, "q"), _vector(qdot, 4, "q_dot"))


def project_to_so3(M: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix to ``M`` in the Frobenius norm (SVD projection).

    Raises
    ------
    InvalidMeasurementError
        ``M`` not a finite 3x3 matrix.
    """
    U, _, Vt = np.linalg.svd(as_matrix3(M, "matrix"))
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(U @ Vt))
    return U @ D @ Vt


# --- boundaries to Pinocchio and scipy ------------------------------------------
# The dissertation's q of a matrix R is the Hamilton quaternion of R^T, that is the
# conjugate of the Hamilton quaternion of R. Both libraries store (x, y, z, w).


def quaternion_to_pinocchio(q: np.ndarray):
    """Pinocchio ``Quaternion`` whose matrix equals ``rotation_from_quaternion(q)``."""
    import pinocchio as pin

    return pin.Quaternion(float(q[0]), -float(q[1]), -float(q[2]), -float(q[3]))


def quaternion_from_pinocchio(quat) -> np.ndarray:
    """Dissertation quaternion ``(q0, qv)``, ``q0 >= 0``, of a Pinocchio ``Quaternion``."""
    q = np.array([quat.w, -quat.x, -quat.y, -quat.z])
    return -q if q[0] < 0 else q


def quaternion_to_scipy(q: np.ndarray) -> np.ndarray:
    """scipy ``Rotation.from_quat`` array (x, y, z, w) for a dissertation quaternion."""
    return np.array([-q[1], -q[2], -q[3], q[0]], dtype=float)


def quaternion_from_scipy(xyzw: np.ndarray) -> np.ndarray:
    """Dissertation quaternion ``(q0, qv)`` from scipy's (x, y, z, w), with q0 >= 0."""
    q = np.array([xyzw[3], -xyzw[0], -xyzw[1], -xyzw[2]], dtype=float)
    return -q if q[0] < 0 else q
