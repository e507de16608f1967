"""Quaternion-based adaptive tracking, camera-to-hand (Section 3.4).

A fixed camera I watches a planar patch carried by the controlled object. The
controller outputs the body twist ``(v_e, w_e)`` of the patch frame F, expressed in F.
It uses the pixels, the calibration ``A``, the desired image sequence and the constant
orientation ``R*`` of the reference patch frame F* relative to the camera, known a
priori (Section 3.4.1)::

    w_e = -K_w q~_v + R~ w_ed                                              (3-37)
    v_e = -(1/alpha_i) R^T L_v^-1 (K_v e - z_hat p_ed_dot) - w_e^x s_hat  (3-38)
    z_hat_dot = -gamma e^T p_ed_dot                                        (3-39)
    s_hat_dot = -alpha_i Gamma w_e^x R^T L_v^T e                           (3-40)
"""

from __future__ import annotations

import numpy as np

from armservo._jit import kernel
from armservo.control.base import (
    ServoController,
    ServoOutput,
    TrackingGains,
    angular_velocity_3_19,
    depth_update,
    minimal_error_quaternion,
    positive_gains,
)
from armservo.control.desired import DesiredImageTrajectory, check_reference_points, sample_views
from armservo.control.quaternion_tracking import interaction_3_18, translation_error_3_6
from armservo.errors import ConfigError
from armservo.geometry.camera import as_matrix3, as_scalar, as_vector
from armservo.geometry.homography import EuclideanReconstructor, estimate_reference_normal
from armservo.geometry.linalg3 import cross, inverse3, mm, mv
from armservo.geometry.rotations import quaternion_2_20

__all__ = ["CameraToHandTracker", "desired_rotation_map", "linear_velocity_3_38",
           "patch_point_update_3_40"]


def _rotation(R: np.ndarray, name: str) -> np.ndarray:
    R = as_matrix3(R, f"{name} (a 3x3 rotation matrix)", error=ConfigError)
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-9 or np.linalg.det(R) < 0.0:
        raise ConfigError(f"{name} is not a rotation matrix:\n{R}")
    return R


def desired_rotation_map(R_star: np.ndarray):
    """``R_bar_d -> R_d^T R*`` with ``R_d = R_bar_d R*`` (3-30), for the desired sequence.

    Raises
    ------
    ConfigError
        ``R_star`` not a rotation matrix.
    """
    R_star = _rotation(R_star, "R*")

    def f(R_bar: np.ndarray) -> np.ndarray:
        return R_star.T @ R_bar.T @ R_star

    return f


@kernel
def linear_velocity_3_38(R: np.ndarray, L_v: np.ndarray, alpha_i: float, e: np.ndarray,
                         p_ed_dot: np.ndarray, K_v: np.ndarray, z_hat: float,
                         w_e: np.ndarray, s_hat: np.ndarray) -> np.ndarray:
    """``v_e = -(1/alpha_i) R^T L_v^-1 (K_v e - z_hat p_ed_dot) - w_e^x s_hat``, (3-38)."""
    return -mv(R.T, mv(inverse3(L_v), K_v * e - z_hat * p_ed_dot)) / alpha_i \
        - cross(w_e, s_hat)


@kernel
def patch_point_update_3_40(s_hat: np.ndarray, alpha_i: float, Gamma: np.ndarray,
                            w_e: np.ndarray, R: np.ndarray, L_v: np.ndarray, e: np.ndarray,
                            dt: float) -> np.ndarray:
    """One Euler step of ``s_hat_dot = -alpha_i Gamma w_e^x R^T L_v^T e``, (3-40)."""
    return s_hat - alpha_i * Gamma * cross(w_e, mv(R.T, mv(L_v.T, e))) * dt


class CameraToHandTracker(ServoController):
    """Adaptive camera-to-hand tracking controller (3-37)-(3-40).

    Parameters
    ----------
    reconstructor : EuclideanReconstructor
        Built from ``A`` and the reference pixels ``p*`` of the patch at F*; it gives
        ``R_bar = R R*^T`` and ``alpha_i`` (3-29), (3-30).
    desired : DesiredImageTrajectory
        Reconstructed against ``p*`` with ``rotation_map = desired_rotation_map(R*)``: its
        quaternion is that of ``R_d^T R*`` and its ``w_cd`` is ``w_ed`` (3-34).
    R_star : numpy.ndarray, shape (3, 3)
        Orientation of F* relative to the camera frame I, known a priori.
    gains : TrackingGains
    Gamma : array_like, shape (3,)
        Diagonal of the adaptation gain of ``s_i-hat`` (3-40).
    z_star_hat0 : float
        Initial estimate of ``z_i*``, m.
    s_hat0 : array_like, shape (3,)
        Initial estimate of ``s_i``, the feature point in the patch frame, m.

    Raises
    ------
    ConfigError
        ``R_star`` not a rotation, ``z_star_hat0`` or ``s_hat0`` not finite, or the
        reference and the desired images with different numbers of points.
    GainConditionError
        ``Gamma`` not positive.
    """

    _state_names = ("z_hat", "s_hat", "rec")

    def __init__(self, reconstructor: EuclideanReconstructor, desired: DesiredImageTrajectory,
                 R_star: np.ndarray, gains: TrackingGains, Gamma, z_star_hat0: float,
                 s_hat0):
        self.Gamma = positive_gains(Gamma, 3, "Gamma")
        check_reference_points(reconstructor.p_ref.shape[0], desired.n_points)
        self.rec = reconstructor
        self.desired = desired
        self.R_star = _rotation(R_star, "R*")
        self.gains = gains
        self.A = reconstructor.A
        self.i = desired.feature
        self.n_rows = desired.n_points
        self.z_hat0 = as_scalar(z_star_hat0, "z_star_hat0", error=ConfigError)
        self.s_hat0 = as_vector(s_hat0, 3, "s_hat0", error=ConfigError).copy()
        self.z_hat = self.z_hat0
        self.s_hat = self.s_hat0.copy()

    @classmethod
    def from_images(cls, A: np.ndarray, p_star: np.ndarray, times: np.ndarray,
                    images: np.ndarray, p0: np.ndarray, R_star: np.ndarray,
                    gains: TrackingGains, Gamma, z_star_hat0: float,
                    s_hat0) -> CameraToHandTracker:
        """The controller from measurable signals and the a-priori ``R*`` (the normal is
        the one shared by ``p0`` and the desired images)."""
        normal = estimate_reference_normal(A, p_star, [p0, *sample_views(images)])
        desired = DesiredImageTrajectory(times, images, EuclideanReconstructor(A, p_star, normal),
                                         0, rotation_map=desired_rotation_map(R_star))
        return cls(EuclideanReconstructor(A, p_star, normal), desired, R_star, gains, Gamma,
                   z_star_hat0, s_hat0)

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """Extra logged signal: the estimate ``s_i-hat`` this tick used."""
        return {"s_hat": (3,)}

    def reset(self) -> None:
        """Restore the initial estimates and forget the decomposition history."""
        self.z_hat = self.z_hat0
        self.s_hat[:] = self.s_hat0
        self.rec.reset()

    def _update(self, p: np.ndarray, t: float, dt: float) -> ServoOutput:
        # p is (N, 2) float64 and finite (ServoController.update)
        g, i = self.gains, self.i
        rec = self.rec.reconstruct(p)
        d = self.desired.sample(t)
        R = mm(rec.R, self.R_star)  # (3-30): R = R_bar R*
        q = quaternion_2_20(mm(R.T, self.R_star))  # of R^T R*
        qt = minimal_error_quaternion(q, d.q_d)  # (3-33); q_d of R_d^T R*
        w_e = angular_velocity_3_19(g.K_w, qt, d.w_cd)  # (3-37), R~ = R^T R_d (3-32)
        alpha_i = float(rec.alpha[i])
        e = translation_error_3_6(p[i], alpha_i, d.p_ed)  # (3-6)
        L_v = interaction_3_18(self.A, rec.m[i])  # (3-18)
        s_used, z_used = self.s_hat.copy(), self.z_hat
        v_e = linear_velocity_3_38(R, L_v, alpha_i, e, d.p_ed_dot, g.K_v, z_used, w_e,
                                   s_used)  # (3-38)
        self.z_hat = depth_update(z_used, g.gamma, e, -d.p_ed_dot, dt)  # (3-39)
        self.s_hat[:] = patch_point_update_3_40(s_used, alpha_i, self.Gamma, w_e, R, L_v, e,
                                                dt)  # (3-40)
        return ServoOutput(np.concatenate((v_e, w_e)), e, qt, z_used, d.p_d,
                           {"s_hat": s_used})


def lyapunov_3_45(q_tilde: np.ndarray, e: np.ndarray, z_tilde: np.ndarray,
                  s_tilde: np.ndarray, z_star: float, gamma: float,
                  Gamma: np.ndarray) -> np.ndarray:
    """(3-45): (3-26) plus ``s~_i^T Gamma^-1 s~_i / 2``, over a batch."""
    from armservo.control.quaternion_tracking import lyapunov_3_26

    return lyapunov_3_26(q_tilde, e, z_tilde, z_star, gamma) \
        + 0.5 * (s_tilde * s_tilde / np.asarray(Gamma)).sum(-1)
