"""The quaternion convention of (4-41): ``R(q) = (q0^2 - qv.qv) I + 2 qv qv^T + 2 q0 [qv]x``,
the transpose of the (2-15) matrix used internally. :func:`quaternion_441_from_rotation`
(compiled: :func:`quaternion_4_41`) and :func:`rotation_from_quaternion_441` are the only
conversions."""

from __future__ import annotations

import math

import numpy as np

from armservo._jit import kernel
from armservo.errors import InvalidMeasurementError
from armservo.geometry.checks import as_matrix3, as_vector
from armservo.geometry.rotations import quaternion_2_20

__all__ = ["rotation_from_quaternion_441", "quaternion_441_from_rotation", "quaternion_4_41"]

_I3 = np.eye(3)


def rotation_from_quaternion_441(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion in the convention of (4-41).

    ``R = (q0^2 - qv.qv) I + 2 qv qv^T + 2 q0 [qv]x``, the transpose of (2-15).

    Parameters
    ----------
    q : array_like, shape (4,)
        ``(q0, qv)``; normalized first.

    Returns
    -------
    numpy.ndarray, shape (3, 3)

    Raises
    ------
    InvalidMeasurementError
        Not 4 finite numbers, or a zero quaternion.
    """
    q = as_vector(q, 4, "quaternion")
    n = math.sqrt(float(q @ q))
    if not math.isfinite(n) or n < 1e-12:
        raise InvalidMeasurementError(f"not a unit quaternion: {q}")
    q0, q1, q2, q3 = (q / n).tolist()
    qv = np.array((q1, q2, q3))
    qx = np.array([[0.0, -q3, q2], [q3, 0.0, -q1], [-q2, q1, 0.0]])
    return (q0 * q0 - qv @ qv) * _I3 + 2.0 * np.outer(qv, qv) + 2.0 * q0 * qx  # (4-41)


def quaternion_441_from_rotation(R: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Unit quaternion ``q`` with ``rotation_from_quaternion_441(q) == R``, q0 >= 0.

    Since the (4-41) matrix of ``q`` is the (2-15) matrix of ``q`` transposed, this is
    the (2-15) quaternion of ``R^T`` (equivalently the conjugate of the (2-15)
    quaternion of ``R``). With ``q = q441(R')`` and ``q_d = q441(R_rd)``, the (3-5)
    error quaternion equals (4-44) and its (2-15) matrix is ``R'^T R_rd`` (4-43).

    Parameters
    ----------
    R : numpy.ndarray, shape (3, 3)
    out : numpy.ndarray, shape (4,), optional

    Raises
    ------
    InvalidMeasurementError
        Not a finite 3x3 matrix.
    """
    q = quaternion_4_41(as_matrix3(R, "rotation"))
    if out is None:
        return q
    out[:] = q
    return out


@kernel
def quaternion_4_41(R: np.ndarray) -> np.ndarray:
    """:func:`quaternion_441_from_rotation` of a finite 3x3 matrix: the (2-20) quaternion
    of ``R^T``."""
    return quaternion_2_20(R.T)
