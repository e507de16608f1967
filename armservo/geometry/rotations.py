"""Rotations and unit quaternions in the dissertation's convention.

A quaternion is ``q = (q0, qv)``, scalar first, and maps to a rotation matrix by
the *aerospace* formula (2-15)::

    R(q) = (q0^2 - qv.qv) I + 2 qv qv^T - 2 q0 [qv]x

so ``R(q)`` is the transpose of the usual (Hamilton, robotics) rotation of ``q``.
Pinocchio and scipy store Hamilton quaternions as (x, y, z, w); the converters at
the bottom of this module are the only places where the conventions meet.
"""

from __future__ import annotations

import math

import numpy as np

from armservo.errors import InvalidMeasurementError

__all__ = [
    "skew",
    "rot_x",
    "rot_y",
    "rot_z",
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
    "cross3",
]


def skew(k: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix ``[k]x`` of a 3-vector, (2-10).

    Parameters
    ----------
    k : array_like, shape (3,)

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        ``skew(a) @ b == numpy.cross(a, b)``.
    """
    return np.array(
        [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]], dtype=float
    )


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


def rotation_from_quaternion(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion, (2-15) / (2-16).

    Parameters
    ----------
    q : array_like, shape (4,)
        ``(q0, qv1, qv2, qv3)``; it is normalized first.

    Returns
    -------
    numpy.ndarray, shape (3, 3)
    """
    q = np.asarray(q, dtype=float)
    n = math.sqrt(float(q @ q))
    if not math.isfinite(n) or n < 1e-12:
        raise InvalidMeasurementError(f"not a unit quaternion: {q}")
    q0, q1, q2, q3 = q / n
    # (2-16): R = (q0^2 - qv.qv) I + 2 qv qv^T - 2 q0 [qv]x
    a, b, c, d = q0 * q0, q1 * q1, q2 * q2, q3 * q3
    return np.array(
        [
            [a + b - c - d, 2 * (q1 * q2 + q3 * q0), 2 * (q1 * q3 - q2 * q0)],
            [2 * (q1 * q2 - q3 * q0), a - b + c - d, 2 * (q2 * q3 + q1 * q0)],
            [2 * (q1 * q3 + q2 * q0), 2 * (q2 * q3 - q1 * q0), a - b - c + d],
        ]
    )


def quaternion_from_rotation(R: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Unit quaternion of a rotation matrix by Shuster's method, (2-20)-(2-24).

    The largest of the four squared terms of (2-20) is used as the pivot, so the
    extraction is accurate at 180 deg and near ``q0 = 0``. The result has
    ``q0 >= 0`` (the minimal rotation).

    Parameters
    ----------
    R : array_like, shape (3, 3)
        A rotation matrix (orthonormal, det +1).
    out : numpy.ndarray, shape (4,), optional
        Buffer for the result.

    Returns
    -------
    numpy.ndarray, shape (4,)
        ``(q0, qv)`` with ``rotation_from_quaternion(q) == R``.
    """
    r11, r12, r13 = R[0, 0], R[0, 1], R[0, 2]
    r21, r22, r23 = R[1, 0], R[1, 1], R[1, 2]
    r31, r32, r33 = R[2, 0], R[2, 1], R[2, 2]
    tr = r11 + r22 + r33
    if not math.isfinite(tr):
        raise InvalidMeasurementError("rotation matrix contains NaN or inf")
    # (2-20): the four squared components
    s0 = tr + 1.0
    s1 = r11 - r22 - r33 + 1.0
    s2 = r22 - r11 - r33 + 1.0
    s3 = r33 - r11 - r22 + 1.0
    q = np.empty(4) if out is None else out
    k = max(range(4), key=(s0, s1, s2, s3).__getitem__)
    if k == 0:  # (2-21)
        q0 = 0.5 * math.sqrt(s0)
        f = 0.25 / q0
        q[0], q[1], q[2], q[3] = q0, (r23 - r32) * f, (r31 - r13) * f, (r12 - r21) * f
    elif k == 1:  # (2-22)
        q1 = 0.5 * math.sqrt(s1)
        f = 0.25 / q1
        q[0], q[1], q[2], q[3] = (r23 - r32) * f, q1, (r12 + r21) * f, (r13 + r31) * f
    elif k == 2:  # (2-23)
        q2 = 0.5 * math.sqrt(s2)
        f = 0.25 / q2
        q[0], q[1], q[2], q[3] = (r31 - r13) * f, (r12 + r21) * f, q2, (r23 + r32) * f
    else:  # (2-24)
        q3 = 0.5 * math.sqrt(s3)
        f = 0.25 / q3
        q[0], q[1], q[2], q[3] = (r12 - r21) * f, (r13 + r31) * f, (r23 + r32) * f, q3
    if q[0] < 0.0:  # sign chosen so that q0 >= 0
        np.negative(q, out=q)
    return q


def error_quaternion(q: np.ndarray, qd: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Error quaternion ``q~`` of ``R~ = R Rd^T``, (3-5).

    Parameters
    ----------
    q, qd : array_like, shape (4,)
        Quaternions of R and Rd.
    out : numpy.ndarray, shape (4,), optional

    Returns
    -------
    numpy.ndarray, shape (4,)
        ``(q~0, q~v)`` with ``rotation_from_quaternion(q~) == R @ Rd.T``.
    """
    r = np.empty(4) if out is None else out
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    d0, d1, d2, d3 = qd[0], qd[1], qd[2], qd[3]
    r[0] = q0 * d0 + q1 * d1 + q2 * d2 + q3 * d3  # (3-5) q~0
    # (3-5) q~v = q0d qv - q0 qvd + qv x qvd
    r[1] = d0 * q1 - q0 * d1 + (q2 * d3 - q3 * d2)
    r[2] = d0 * q2 - q0 * d2 + (q3 * d1 - q1 * d3)
    r[3] = d0 * q3 - q0 * d3 + (q1 * d2 - q2 * d1)
    return r


def quaternion_rate(q: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Quaternion kinematics ``q_dot`` for angular velocity ``w``, (3-12).

    Parameters
    ----------
    q : array_like, shape (4,)
    w : array_like, shape (3,)
        Angular velocity of the moving frame, expressed in that frame.

    Returns
    -------
    numpy.ndarray, shape (4,)
    """
    q0, qv = q[0], np.asarray(q[1:4])
    rate = np.empty(4)
    rate[0] = -0.5 * float(qv @ w)  # (3-12) first row
    rate[1:] = 0.5 * (q0 * np.asarray(w) + np.cross(qv, w))  # (3-12) (q0 I + qv^x) w / 2
    return rate


def angular_velocity_from_quaternion_rate(q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
    """Angular velocity from a quaternion and its derivative, (3-14).

    Parameters
    ----------
    q, qdot : array_like, shape (4,)

    Returns
    -------
    numpy.ndarray, shape (3,)
        ``w = 2 (q0 qv_dot - qv q0_dot) - 2 qv^x qv_dot``.
    """
    qv, qvd = np.asarray(q[1:4]), np.asarray(qdot[1:4])
    return 2.0 * (q[0] * qvd - qv * qdot[0]) - 2.0 * np.cross(qv, qvd)  # (3-14)


def project_to_so3(M: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix to ``M`` in the Frobenius norm (SVD projection)."""
    U, _, Vt = np.linalg.svd(M)
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(U @ Vt))
    return U @ D @ Vt


# --- boundaries to Pinocchio and scipy ------------------------------------------
# The dissertation's q of a matrix R is the Hamilton quaternion of R^T, that is the
# conjugate of the Hamilton quaternion of R. Both libraries store (x, y, z, w).


def quaternion_to_pinocchio(q: np.ndarray):
    """Pinocchio ``Quaternion`` whose matrix equals ``rotation_from_quaternion(q)``.

    Parameters
    ----------
    q : array_like, shape (4,)
        Dissertation quaternion ``(q0, qv)``.

    Returns
    -------
    pinocchio.Quaternion
    """
    import pinocchio as pin

    return pin.Quaternion(float(q[0]), -float(q[1]), -float(q[2]), -float(q[3]))


def quaternion_from_pinocchio(quat) -> np.ndarray:
    """Dissertation quaternion ``(q0, qv)`` of the matrix of a Pinocchio ``Quaternion``.

    The sign is chosen so that ``q0 >= 0``.
    """
    q = np.array([quat.w, -quat.x, -quat.y, -quat.z])
    return -q if q[0] < 0 else q


def quaternion_to_scipy(q: np.ndarray) -> np.ndarray:
    """scipy ``Rotation.from_quat`` array (x, y, z, w) for a dissertation quaternion."""
    return np.array([-q[1], -q[2], -q[3], q[0]], dtype=float)


def quaternion_from_scipy(xyzw: np.ndarray) -> np.ndarray:
    """Dissertation quaternion ``(q0, qv)`` from scipy's (x, y, z, w), with q0 >= 0."""
    q = np.array([xyzw[3], -xyzw[0], -xyzw[1], -xyzw[2]], dtype=float)
    return -q if q[0] < 0 else q


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (numpy.cross is slow on tiny arrays)."""
    a0, a1, a2 = a.tolist() if isinstance(a, np.ndarray) else a
    b0, b1, b2 = b.tolist() if isinstance(b, np.ndarray) else b
    return np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0))
