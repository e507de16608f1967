"""Quaternion-based adaptive visual servo tracking, camera-in-hand (Section 3.3).

Inputs are the current pixels, the reference pixels ``p*``, the desired image
trajectory and the calibration ``A``; the output is the camera's body twist
``(v_c, w_c)`` expressed in the camera frame F.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from armservo.control.desired import DesiredImageTrajectory
from armservo.geometry.homography import EuclideanReconstructor
from armservo.geometry.rotations import (
    error_quaternion,
    quaternion_from_rotation,
    rotation_from_quaternion,
)

__all__ = ["TrackingGains", "ServoOutput", "CameraInHandTracker", "interaction_Lv"]


@dataclass(frozen=True)
class TrackingGains:
    """Gains of (3-19), (3-21) and (3-22).

    Attributes
    ----------
    K_w, K_v : numpy.ndarray, shape (3,)
        Diagonals of the positive definite gain matrices.
    gamma : float
        Adaptation gain of the depth estimate.
    """

    K_w: np.ndarray = field(default_factory=lambda: np.full(3, 3.0))
    K_v: np.ndarray = field(default_factory=lambda: np.full(3, 15.0))
    gamma: float = 2e-4

    def __post_init__(self) -> None:
        from armservo.errors import GainConditionError

        for name in ("K_w", "K_v"):
            val = np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (3,)).copy()
            if not np.all(np.isfinite(val)) or np.any(val <= 0):
                raise GainConditionError(f"{name} must be positive, got {val}")
            object.__setattr__(self, name, val)
        if not (math.isfinite(self.gamma) and self.gamma >= 0):
            raise GainConditionError(f"gamma must be non-negative, got {self.gamma}")


@dataclass
class ServoOutput:
    """What the controller computed at one tick (for the log).

    Attributes
    ----------
    twist : numpy.ndarray, shape (6,)
        ``(v_c, w_c)``, the commanded body twist of the camera.
    e : numpy.ndarray, shape (3,)
        Translation error (3-6).
    q_tilde : numpy.ndarray, shape (4,)
        Error quaternion (3-5).
    z_hat : float
        Depth estimate ``z_i*-hat``.
    p_d : numpy.ndarray, shape (N, 2)
        Desired pixels at this instant.
    extra : dict
        Controller-specific signals to log (shapes from ``controller.log_shapes()``).
    """

    twist: np.ndarray
    e: np.ndarray
    q_tilde: np.ndarray
    z_hat: float
    p_d: np.ndarray
    extra: dict = field(default_factory=dict)


def interaction_Lv(A: np.ndarray, m: np.ndarray) -> np.ndarray:
    """The upper triangular matrix ``L_v`` of (3-18) for normalized coordinates ``m``."""
    x, y = float(m[0]), float(m[1])
    a11, a12, a22 = float(A[0, 0]), float(A[0, 1]), float(A[1, 1])
    # (3-18): (A - [[0,0,u0],[0,0,v0],[0,0,0]]) [[1,0,-x],[0,1,-y],[0,0,1]]
    return np.array([[a11, a12, -a11 * x - a12 * y], [0.0, a22, -a22 * y], [0.0, 0.0, 1.0]])


class CameraInHandTracker:
    """Adaptive tracking controller (3-19), (3-21) with the update law (3-22).

    Regulation is the case of a desired trajectory with one image.

    Parameters
    ----------
    reconstructor : EuclideanReconstructor
        Built from ``A`` and the reference pixels ``p*``.
    desired : DesiredImageTrajectory
        The fitted desired image sequence.
    gains : TrackingGains
    z_star_hat0 : float
        Initial estimate of the unknown depth ``z_i*`` of the controlled feature, m.
    """

    def __init__(self, reconstructor: EuclideanReconstructor, desired: DesiredImageTrajectory,
                 gains: TrackingGains, z_star_hat0: float):
        self.rec = reconstructor
        self.desired = desired
        self.gains = gains
        self.i = desired.feature
        self.A = reconstructor.A
        self.z_hat = float(z_star_hat0)
        self.z_hat0 = float(z_star_hat0)
        self._q = np.empty(4)
        self._qt = np.empty(4)

    def reset(self) -> None:
        """Restore the initial depth estimate and forget the decomposition history."""
        self.z_hat = self.z_hat0
        self.rec.previous_R = None

    def update(self, p: np.ndarray, t: float, dt: float) -> ServoOutput:
        """One control tick from the current pixels.

        Parameters
        ----------
        p : numpy.ndarray, shape (N, 2)
            Current pixels ``p_i(t)``.
        t : float
            Time, s, at which the desired trajectory is sampled.
        dt : float
            Step of the adaptive law's integration, s.

        Returns
        -------
        ServoOutput
        """
        g = self.gains
        rec = self.rec.reconstruct(p)
        d = self.desired.sample(t)
        q = quaternion_from_rotation(rec.R, out=self._q)
        qt = error_quaternion(q, d.q_d, out=self._qt)  # (3-5)
        if qt[0] < 0.0:  # same rotation; the minimal error has q~0 >= 0
            np.negative(qt, out=qt)
        R_tilde = rotation_from_quaternion(qt)  # (3-4): R~ = R Rd^T
        w_c = -g.K_w * qt[1:] + R_tilde @ d.w_cd  # (3-19)
        i = self.i
        alpha_i = float(rec.alpha[i])
        m_i = rec.m[i]
        p_e = np.array((p[i, 0], p[i, 1], -math.log(alpha_i)))  # (3-7)
        e = p_e - d.p_ed  # (3-6)
        Lv = interaction_Lv(self.A, m_i)
        mx, my = float(m_i[0]), float(m_i[1])
        wx, wy, wz = w_c.tolist()
        m_cross_w = np.array((my * wz - wy, wx - mx * wz, mx * wy - my * wx))  # m_i^x w_c
        W = Lv @ m_cross_w - d.p_ed_dot
        v_c = np.linalg.solve(Lv, g.K_v * e + self.z_hat * W) / alpha_i  # (3-21)
        self.z_hat += g.gamma * float(e @ W) * dt  # (3-22)
        return ServoOutput(np.concatenate((v_c, w_c)), e, qt.copy(), self.z_hat, d.p_d)
