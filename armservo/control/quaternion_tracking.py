"""Quaternion-based adaptive visual servo tracking, camera-in-hand (Section 3.3).

Inputs are the current pixels, the reference pixels ``p*``, the desired image
trajectory and the calibration ``A``; the output is the camera's body twist
``(v_c, w_c)`` expressed in the camera frame F::

    w_c = -K_w q~_v + R~ w_cd                                        (3-19)
    v_c = (1/alpha_i) L_v^-1 (K_v e + z_hat (L_v m_i^x w_c - p_ed_dot))  (3-21)
    z_hat_dot = gamma e^T (L_v m_i^x w_c - p_ed_dot)                   (3-22)
"""

from __future__ import annotations

import math

import numpy as np

from armservo._jit import kernel
from armservo.control.base import (
    ServoController,
    ServoOutput,
    TrackingGains,
    angular_velocity_3_19,
    depth_update,
    minimal_error_quaternion,
)
from armservo.control.desired import DesiredImageTrajectory, sample_views
from armservo.geometry.homography import EuclideanReconstructor, estimate_reference_normal
from armservo.geometry.linalg3 import cross, inverse3, mm, mv
from armservo.geometry.rotations import quaternion_2_20

__all__ = ["TrackingGains", "ServoOutput", "CameraInHandTracker", "interaction_3_18",
           "interaction_Lv", "translation_error_3_6", "linear_velocity_3_21"]


@kernel
def interaction_3_18(A: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``L_v = (A - [0 0 u0; 0 0 v0; 0 0 0]) [1 0 -x; 0 1 -y; 0 0 1]`` for ``m = (x, y, 1)``,
    (3-18)."""
    A_e = np.array(((A[0, 0], A[0, 1], 0.0), (0.0, A[1, 1], 0.0), (0.0, 0.0, 1.0)))
    M = np.array(((1.0, 0.0, -m[0]), (0.0, 1.0, -m[1]), (0.0, 0.0, 1.0)))
    return mm(A_e, M)


def interaction_Lv(A: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``L_v`` of (3-18) for normalized coordinates ``m``."""
    return interaction_3_18(np.ascontiguousarray(A, float), np.asarray(m, dtype=float))


@kernel
def translation_error_3_6(p_i: np.ndarray, alpha_i: float, p_ed: np.ndarray) -> np.ndarray:
    """``e = p_e - p_ed`` with ``p_e = [u_i, v_i, -ln alpha_i]``, (3-6), (3-7)."""
    return np.array((p_i[0], p_i[1], -math.log(alpha_i))) - p_ed


@kernel
def linear_velocity_3_21(L_v: np.ndarray, m_i: np.ndarray, alpha_i: float, e: np.ndarray,
                         p_ed_dot: np.ndarray, w_c: np.ndarray, K_v: np.ndarray,
                         z_hat: float) -> tuple[np.ndarray, np.ndarray]:
    """``v_c = (1/alpha_i) L_v^-1 (K_v e + z_hat W)``, ``W = L_v m_i^x w_c - p_ed_dot``,
    (3-21). Returns ``(v_c, W)``; ``W`` is also the regressor of (3-22)."""
    W = mv(L_v, cross(m_i, w_c)) - p_ed_dot
    return mv(inverse3(L_v), K_v * e + z_hat * W) / alpha_i, W


class CameraInHandTracker(ServoController):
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

    _state_names = ("z_hat", "rec")

    def __init__(self, reconstructor: EuclideanReconstructor, desired: DesiredImageTrajectory,
                 gains: TrackingGains, z_star_hat0: float):
        self.rec = reconstructor
        self.desired = desired
        self.gains = gains
        self.i = desired.feature
        self.A = reconstructor.A
        self.z_hat0 = float(z_star_hat0)
        self.z_hat = self.z_hat0

    @classmethod
    def from_images(cls, A: np.ndarray, p_star: np.ndarray, times: np.ndarray,
                    images: np.ndarray, p0: np.ndarray, gains: TrackingGains,
                    z_star_hat0: float) -> CameraInHandTracker:
        """The tracker from measurable signals only: the normal ``n*`` is the one shared by
        the first image ``p0`` and the desired images (:func:`estimate_reference_normal`).
        """
        normal = estimate_reference_normal(A, p_star, [p0, *sample_views(images)])
        desired = DesiredImageTrajectory(times, images, EuclideanReconstructor(A, p_star, normal))
        return cls(EuclideanReconstructor(A, p_star, normal), desired, gains, z_star_hat0)

    def reset(self) -> None:
        """Restore the initial depth estimate and forget the decomposition history."""
        self.z_hat = self.z_hat0
        self.rec.reset()

    def _update(self, p: np.ndarray, t: float, dt: float) -> ServoOutput:
        g, i = self.gains, self.i
        rec = self.rec.reconstruct(p)
        d = self.desired.sample(t)
        qt = minimal_error_quaternion(quaternion_2_20(rec.R), d.q_d)  # (3-5)
        w_c = angular_velocity_3_19(g.K_w, qt, d.w_cd)  # (3-19)
        alpha_i = float(rec.alpha[i])
        e = translation_error_3_6(np.asarray(p, dtype=float)[i], alpha_i, d.p_ed)  # (3-6)
        L_v = interaction_3_18(self.A, rec.m[i])  # (3-18)
        v_c, W = linear_velocity_3_21(L_v, rec.m[i], alpha_i, e, d.p_ed_dot, w_c, g.K_v,
                                      self.z_hat)  # (3-21)
        z_used = self.z_hat
        self.z_hat = depth_update(self.z_hat, g.gamma, e, W, dt)  # (3-22)
        return ServoOutput(np.concatenate((v_c, w_c)), e, qt, z_used, d.p_d)


def lyapunov_3_26(q_tilde: np.ndarray, e: np.ndarray, z_tilde: np.ndarray, z_star: float,
                  gamma: float) -> np.ndarray:
    """``V = q~_v^T q~_v + (1 - q~0)^2 + (z_i*/2) e^T e + z~*^2 / (2 gamma)``, (3-26),
    over a batch (the same form is (4-59) and (5-42) with their own ``e`` and ``z*``)."""
    qv = q_tilde[..., 1:]
    V = (qv * qv).sum(-1) + (1.0 - q_tilde[..., 0]) ** 2 + 0.5 * z_star * (e * e).sum(-1)
    return V + (z_tilde * z_tilde / (2.0 * gamma) if gamma > 0 else 0.0)
