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
from armservo.geometry.rotations import error_quaternion, quaternion_from_rotation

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
        self._kw = gains.K_w.tolist()
        self._kv = gains.K_v.tolist()
        self._a11, self._a12, self._a22 = (float(self.A[0, 0]), float(self.A[0, 1]),
                                           float(self.A[1, 1]))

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
        t0, t1, t2, t3 = qt.tolist()
        kw0, kw1, kw2 = self._kw
        # (3-4): R~ = R Rd^T; R~ w_cd by (2-15) without forming the matrix
        w0, w1, w2 = d.w_cd.tolist()
        a = t0 * t0 - (t1 * t1 + t2 * t2 + t3 * t3)
        dot = t1 * w0 + t2 * w1 + t3 * w2
        c0, c1, c2 = t2 * w2 - t3 * w1, t3 * w0 - t1 * w2, t1 * w1 - t2 * w0  # qv x w
        rw0 = a * w0 + 2.0 * t1 * dot - 2.0 * t0 * c0
        rw1 = a * w1 + 2.0 * t2 * dot - 2.0 * t0 * c1
        rw2 = a * w2 + 2.0 * t3 * dot - 2.0 * t0 * c2
        wx, wy, wz = -kw0 * t1 + rw0, -kw1 * t2 + rw1, -kw2 * t3 + rw2  # (3-19)
        i = self.i
        alpha_i = float(rec.alpha[i])
        u, v = p[i].tolist()
        ued, ved, led = d.p_ed.tolist()
        e0, e1, e2 = u - ued, v - ved, -math.log(alpha_i) - led  # (3-6), (3-7)
        mx, my = rec.m[i, 0].item(), rec.m[i, 1].item()
        # (3-18): L_v = [[a11, a12, -a11 x - a12 y], [0, a22, -a22 y], [0, 0, 1]]
        a11, a12, a22 = self._a11, self._a12, self._a22
        l02, l12 = -a11 * mx - a12 * my, -a22 * my
        # m_i^x w_c, with m_i = (x, y, 1)
        n0, n1, n2 = my * wz - wy, wx - mx * wz, mx * wy - my * wx
        pd0, pd1, pd2 = d.p_ed_dot.tolist()
        W0 = a11 * n0 + a12 * n1 + l02 * n2 - pd0  # L_v m^x w_c - p_ed_dot
        W1 = a22 * n1 + l12 * n2 - pd1
        W2 = n2 - pd2
        kv0, kv1, kv2 = self._kv
        zh = self.z_hat
        b0, b1, b2 = kv0 * e0 + zh * W0, kv1 * e1 + zh * W1, kv2 * e2 + zh * W2
        # (3-21): v_c = L_v^-1 b / alpha_i, by back substitution (L_v is upper triangular)
        x2 = b2
        x1 = (b1 - l12 * x2) / a22
        x0 = (b0 - a12 * x1 - l02 * x2) / a11
        ia = 1.0 / alpha_i
        self.z_hat = zh + g.gamma * (e0 * W0 + e1 * W1 + e2 * W2) * dt  # (3-22)
        twist = np.array((x0 * ia, x1 * ia, x2 * ia, wx, wy, wz))
        return ServoOutput(twist, np.array((e0, e1, e2)), qt.copy(), self.z_hat, d.p_d)
