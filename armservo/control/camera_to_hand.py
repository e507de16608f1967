"""Quaternion-based adaptive tracking, camera-to-hand (Section 3.4).

A fixed camera I watches a planar patch carried by the controlled object. The
controller (3-37), (3-38) with the adaptive laws (3-39), (3-40) outputs the body
twist ``(v_e, w_e)`` of the patch frame F, expressed in F. It uses the pixels, the
calibration ``A``, the desired image sequence and the constant orientation ``R*`` of
the reference patch frame F* relative to the camera, known a priori (Section 3.4.1).
"""

from __future__ import annotations

import math

import numpy as np

from armservo.control.desired import DesiredImageTrajectory
from armservo.control.quaternion_tracking import ServoOutput, TrackingGains, interaction_Lv
from armservo.errors import GainConditionError
from armservo.geometry.homography import EuclideanReconstructor
from armservo.geometry.rotations import (
    error_quaternion,
    quaternion_from_rotation,
    rotation_from_quaternion,
)

__all__ = ["CameraToHandTracker", "desired_rotation_map"]


def desired_rotation_map(R_star: np.ndarray):
    """``R_bar_d -> R_d^T R*`` with ``R_d = R_bar_d R*`` (3-30), for the desired sequence."""
    R_star = np.asarray(R_star, dtype=float)

    def f(R_bar: np.ndarray) -> np.ndarray:
        return R_star.T @ R_bar.T @ R_star

    return f


class CameraToHandTracker:
    """Adaptive camera-to-hand tracking controller (3-37)-(3-40).

    Parameters
    ----------
    reconstructor : EuclideanReconstructor
        Built from ``A`` and the reference pixels ``p*`` of the patch at F*; it gives
        ``R_bar = R R*^T`` and ``alpha_i`` (3-29), (3-30).
    desired : DesiredImageTrajectory
        Desired images of the patch seen by the fixed camera, reconstructed against
        ``p*`` with ``rotation_map = desired_rotation_map(R*)``, so that its quaternion is
        that of ``R_d^T R*`` and its ``w_cd`` is ``w_ed`` (3-34).
    R_star : numpy.ndarray, shape (3, 3)
        Orientation of F* relative to the camera frame I, known a priori.
    gains : TrackingGains
        ``K_w``, ``K_v`` and ``gamma`` of (3-37)-(3-39).
    Gamma : array_like, shape (3,)
        Diagonal of the adaptation gain of ``s_i-hat`` (3-40).
    z_star_hat0 : float
        Initial estimate of ``z_i*``, m.
    s_hat0 : array_like, shape (3,)
        Initial estimate of ``s_i``, the feature point in the patch frame, m.
    """

    def __init__(self, reconstructor: EuclideanReconstructor, desired: DesiredImageTrajectory,
                 R_star: np.ndarray, gains: TrackingGains, Gamma, z_star_hat0: float,
                 s_hat0):
        Gamma = np.broadcast_to(np.asarray(Gamma, dtype=float), (3,)).copy()
        if not np.all(np.isfinite(Gamma)) or np.any(Gamma <= 0):
            raise GainConditionError(f"Gamma must be positive, got {Gamma}")
        self.rec = reconstructor
        self.desired = desired
        self.R_star = np.asarray(R_star, dtype=float)
        self.gains = gains
        self.Gamma = Gamma
        self.A = reconstructor.A
        self.i = desired.feature
        self.z_hat0 = float(z_star_hat0)
        self.s_hat0 = np.asarray(s_hat0, dtype=float).copy()
        self.z_hat = self.z_hat0
        self.s_hat = self.s_hat0.copy()

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """Extra logged signals: the estimate ``s_i-hat``."""
        return {"s_hat": (3,)}

    def reset(self) -> None:
        """Restore the initial estimates."""
        self.z_hat = self.z_hat0
        self.s_hat = self.s_hat0.copy()
        self.rec.previous_R = None

    def update(self, p: np.ndarray, t: float, dt: float) -> ServoOutput:
        """One tick: pixels of the patch in the fixed camera -> body twist of F.

        Parameters
        ----------
        p : numpy.ndarray, shape (N, 2)
        t, dt : float
            Time and step, s.
        """
        g = self.gains
        rec = self.rec.reconstruct(p)
        d = self.desired.sample(t)
        R = rec.R @ self.R_star  # (3-30): R = R_bar R*
        q = quaternion_from_rotation(R.T @ self.R_star)  # quaternion of R^T R*
        q_d, w_ed = d.q_d, d.w_cd  # of R_d^T R*: the desired sequence's rotation_map
        qt = error_quaternion(q, q_d)  # (3-33)
        if qt[0] < 0.0:  # same rotation; the minimal error has q~0 >= 0
            qt = -qt
        R_tilde = rotation_from_quaternion(qt)  # (3-32): R~ = R^T R_d
        w_e = -g.K_w * qt[1:] + R_tilde @ w_ed  # (3-37)
        i = self.i
        alpha_i = float(rec.alpha[i])
        p_e = np.array((p[i, 0], p[i, 1], -math.log(alpha_i)))  # (3-7)
        e = p_e - d.p_ed  # (3-6)
        Lv = interaction_Lv(self.A, rec.m[i])  # (3-18)
        wx, wy, wz = w_e.tolist()
        sx, sy, sz = self.s_hat.tolist()
        w_cross_s = np.array((wy * sz - wz * sy, wz * sx - wx * sz, wx * sy - wy * sx))
        v_e = -(R.T @ np.linalg.solve(Lv, g.K_v * e - self.z_hat * d.p_ed_dot)) / alpha_i \
            - w_cross_s  # (3-38)
        self.z_hat += -g.gamma * float(e @ d.p_ed_dot) * dt  # (3-39)
        r = R.T @ (Lv.T @ e)  # R^T L_v^T e
        rx, ry, rz = r.tolist()
        w_cross_r = np.array((wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx))
        self.s_hat += -alpha_i * self.Gamma * w_cross_r * dt  # (3-40)
        return ServoOutput(np.concatenate((v_e, w_e)), e, qt, self.z_hat, d.p_d,
                           {"s_hat": self.s_hat.copy()})
