"""Ground truth of a run, vectorized over its logged ticks (checks only, never control).

Poses are logged as ``[x, y, z, qx, qy, qz, qw]`` rows (pinocchio's order); these helpers
turn them into rotation batches and evaluate the true errors the laws' Lyapunov
functions need.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from armservo._jit import kernel
from armservo.control.base import minimal_error_quaternion
from armservo.geometry.rotations import quaternion_2_20

__all__ = ["Poses", "quaternions", "error_quaternions", "continuous", "project_pinhole"]


class Poses:
    """A batch of world poses: rotations ``R`` (K, 3, 3) and translations ``x`` (K, 3).

    Parameters
    ----------
    rows : numpy.ndarray, shape (K, 7)
        ``[x, y, z, qx, qy, qz, qw]`` per pose.
    """

    def __init__(self, rows: np.ndarray):
        rows = np.atleast_2d(np.asarray(rows, dtype=float))
        self.x = rows[:, :3]
        qx, qy, qz, qw = rows[:, 3], rows[:, 4], rows[:, 5], rows[:, 6]
        R = np.empty((len(rows), 3, 3))  # Hamilton quaternion to matrix
        R[:, 0, 0] = 1 - 2 * (qy * qy + qz * qz)
        R[:, 0, 1] = 2 * (qx * qy - qz * qw)
        R[:, 0, 2] = 2 * (qx * qz + qy * qw)
        R[:, 1, 0] = 2 * (qx * qy + qz * qw)
        R[:, 1, 1] = 1 - 2 * (qx * qx + qz * qz)
        R[:, 1, 2] = 2 * (qy * qz - qx * qw)
        R[:, 2, 0] = 2 * (qx * qz - qy * qw)
        R[:, 2, 1] = 2 * (qy * qz + qx * qw)
        R[:, 2, 2] = 1 - 2 * (qx * qx + qy * qy)
        self.R = R

    @classmethod
    def of(cls, T: pin.SE3, n: int = 1) -> Poses:
        """``n`` copies of one pose."""
        return cls(np.tile(pin.SE3ToXYZQUAT(T), (n, 1)))

    def __len__(self) -> int:
        return len(self.x)

    def compose(self, T: pin.SE3) -> Poses:
        """``self * T`` for a fixed right factor."""
        out = Poses.__new__(Poses)
        out.R = self.R @ T.rotation
        out.x = self.x + self.R @ T.translation
        return out

    def rotation_of(self, other: Poses) -> np.ndarray:
        """Rotations of ``other`` relative to ``self``: ``R_self^T R_other`` (K, 3, 3)."""
        return np.einsum("kji,kjl->kil", self.R, other.R)

    def points(self, P: np.ndarray) -> np.ndarray:
        """World points ``P`` (3,) expressed in each frame: ``R^T (P - x)``, (K, 3)."""
        return np.einsum("kji,kj->ki", self.R, np.asarray(P, dtype=float) - self.x)

    def points_from(self, frames: Poses, s: np.ndarray) -> np.ndarray:
        """Points ``s`` (3,) of ``frames`` expressed in ``self``, (K, 3)."""
        P = frames.x + np.einsum("kij,j->ki", frames.R, np.asarray(s, dtype=float))
        return np.einsum("kji,kj->ki", self.R, P - self.x)


@kernel
def quaternions(R: np.ndarray) -> np.ndarray:
    """(2-20) of each rotation of a batch (K, 3, 3), ``q0 >= 0``, (K, 4)."""
    out = np.empty((R.shape[0], 4))
    for k in range(R.shape[0]):
        out[k] = quaternion_2_20(np.ascontiguousarray(R[k]))
    return out


@kernel
def error_quaternions(q: np.ndarray, q_d: np.ndarray) -> np.ndarray:
    """The minimal error quaternions (3-5) of two batches (K, 4)."""
    out = np.empty_like(q)
    for k in range(q.shape[0]):
        out[k] = minimal_error_quaternion(q[k], q_d[k])
    return out


def continuous(q: np.ndarray, before: np.ndarray | None = None) -> np.ndarray:
    """The quaternions of a batch with signs continuous along it: the first kept, or
    made continuous with ``before`` (the last of the previous batch)."""
    q = q.copy()
    if before is not None and len(q) and q[0] @ before < 0.0:
        q[0] = -q[0]
    for k in range(1, len(q)):
        if q[k] @ q[k - 1] < 0.0:
            q[k] = -q[k]
    return q


def project_pinhole(A: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Pixels ``A X / z`` of camera-frame points (K, 3), without checks, (K, 2)."""
    m = X / X[:, 2:3]
    return m @ np.asarray(A)[:2].T
