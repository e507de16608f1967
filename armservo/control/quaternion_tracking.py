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

from armservo import status as st
from armservo._jit import kernel
from armservo._values import mat3, vec3
from armservo.control.base import (
    DepthEstimate,
    KernelController,
    ServoOutput,
    TrackingGains,
    angular_velocity_3_19,
    depth_update,
    minimal_error_quaternion,
)
from armservo.control.desired import (
    DesiredImageTrajectory,
    check_reference_points,
    desired_3_7,
    desired_from_images,
)
from armservo.errors import ConfigError
from armservo.geometry.camera import as_matrix3, as_scalar, as_vector, normalize_2_6
from armservo.geometry.homography import (
    EuclideanReconstructor,
    features_status,
    reconstruct_2_4,
)
from armservo.geometry.linalg3 import all_finite, cross, inverse3, mm, mv
from armservo.geometry.rotations import quaternion_2_20

__all__ = ["TrackingGains", "ServoOutput", "CameraInHandTracker", "interaction_3_18",
           "interaction_Lv", "translation_error_3_6", "linear_velocity_3_21", "step_3_3",
           "lyapunov_3_26"]


@kernel
def interaction_3_18(A: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``L_v = (A - [0 0 u0; 0 0 v0; 0 0 0]) [1 0 -x; 0 1 -y; 0 0 1]`` for ``m = (x, y, 1)``,
    (3-18)."""
    A_e = mat3(vec3(A[0, 0], A[0, 1], 0.0), vec3(0.0, A[1, 1], 0.0), vec3(0.0, 0.0, 1.0))
    M = mat3(vec3(1.0, 0.0, -m[0]), vec3(0.0, 1.0, -m[1]), vec3(0.0, 0.0, 1.0))
    return mm(A_e, M)


def interaction_Lv(A: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``L_v`` of (3-18) for normalized coordinates ``m``.

    Raises
    ------
    InvalidMeasurementError
        ``A`` not a finite 3x3 matrix or ``m`` not 3 finite numbers.
    """
    return interaction_3_18(as_matrix3(A, "A"), as_vector(m, 3, "m"))


@kernel
def translation_error_3_6(p_i: np.ndarray, alpha_i: float, p_ed: np.ndarray) -> np.ndarray:
    """``e = p_e - p_ed`` with ``p_e = [u_i, v_i, -ln alpha_i]``, (3-6), (3-7)."""
    return vec3(p_i[0], p_i[1], -math.log(alpha_i)) - p_ed


@kernel
def linear_velocity_3_21(L_v: np.ndarray, m_i: np.ndarray, alpha_i: float, e: np.ndarray,
                         p_ed_dot: np.ndarray, w_c: np.ndarray, K_v: np.ndarray,
                         z_hat: float) -> tuple[np.ndarray, np.ndarray]:
    """``v_c = (1/alpha_i) L_v^-1 (K_v e + z_hat W)``, ``W = L_v m_i^x w_c - p_ed_dot``,
    (3-21). Returns ``(v_c, W)``; ``W`` is also the regressor of (3-22)."""
    W = mv(L_v, cross(m_i, w_c)) - p_ed_dot
    return mv(inverse3(L_v), K_v * e + z_hat * W) / alpha_i, W


@kernel
def step_3_3(p: np.ndarray, t: float, dt: float, geo: np.ndarray, m_ref: np.ndarray,
             times: np.ndarray, coef: np.ndarray, par: np.ndarray, state: np.ndarray,
             out: np.ndarray) -> int:
    """One tick of Section 3.3 from the pixels ``p``: the reconstruction (2-4) on the known
    normal, the desired signals (3-7), (3-14), then (3-19), (3-21), (3-22).

    ``geo`` (6, 3, 3): ``A, A^-1``, the reference homography data ``T_ref, C_ref``, the
    plane basis ``(a1, a2, n*)`` and the previous ``R``; ``par``: ``h, gamma, i, K_w (3),
    K_v (3)``; ``state``: ``z_hat``, whether a previous ``R`` exists. ``out``: the twist
    (6), ``e`` (3), ``q~`` (4), the ``z_hat`` used (1), ``p_d`` (2N). The state changes
    only when the tick succeeds. Returns a status.
    """
    n = p.shape[0]
    if n > 4:  # four points: the projective basis of the homography checks them
        status = features_status(p)[0]
        if status != st.OK:
            return status
    A = geo[0]
    m = normalize_2_6(geo[1], p)
    status, R, _, _, alpha, _ = reconstruct_2_4(m, m_ref, geo[2], geo[3], geo[4], True, geo[5],
                                                state[1] > 0.0)
    if status != st.OK:
        return status
    h, gamma, i = par[0], par[1], int(par[2])
    K_w, K_v = par[3:6], par[6:9]
    p_d, p_ed, p_ed_dot, q_d, w_cd = desired_3_7(times, coef, h, t, n, i)
    qt = minimal_error_quaternion(quaternion_2_20(R), q_d)  # (3-5)
    w_c = angular_velocity_3_19(K_w, qt, w_cd)  # (3-19)
    e = translation_error_3_6(p[i], alpha[i], p_ed)  # (3-6)
    L_v = interaction_3_18(A, m[i])  # (3-18)
    z_hat = state[0]
    v_c, W = linear_velocity_3_21(L_v, m[i], alpha[i], e, p_ed_dot, w_c, K_v, z_hat)  # (3-21)
    z_next = depth_update(z_hat, gamma, e, W, dt)  # (3-22)
    if not (all_finite(v_c) and all_finite(w_c) and np.isfinite(z_next)):
        return st.NONFINITE
    out[0:3], out[3:6], out[6:9], out[9:13], out[13] = v_c, w_c, e, qt, z_hat
    out[14:14 + 2 * n] = p_d.ravel()
    state[0], state[1] = z_next, 1.0
    geo[5] = R
    return st.OK


class CameraInHandTracker(DepthEstimate, KernelController):
    """Adaptive tracking controller (3-19), (3-21) with the update law (3-22).

    Regulation is the case of a desired trajectory with one image. Each tick is one
    compiled :func:`step_3_3`.

    Parameters
    ----------
    reconstructor : EuclideanReconstructor
        Built from ``A`` and the reference pixels ``p*``, with the normal ``n*`` known.
    desired : DesiredImageTrajectory
        The fitted desired image sequence.
    gains : TrackingGains
    z_star_hat0 : float
        Initial estimate of the unknown depth ``z_i*`` of the controlled feature, m.

    Raises
    ------
    ConfigError
        If the reconstructor does not know the normal, its reference has another number
        of points than the desired images, or ``z_star_hat0`` is not a finite number.
    """

    _state_names = ("state", "geo", "rec")  # the kernel changes state and geo[5] on success
    _estimate_names = ("state",)
    where = "tracker (3-21)"

    def __init__(self, reconstructor: EuclideanReconstructor, desired: DesiredImageTrajectory,
                 gains: TrackingGains, z_star_hat0: float):
        if reconstructor.normal is None:
            raise ConfigError("the tracker needs the plane normal n* (estimate_reference_normal)")
        check_reference_points(reconstructor.p_ref.shape[0], desired.n_points)
        self.rec = reconstructor
        self.desired = desired
        self.gains = gains
        self.i = desired.feature
        self.A = reconstructor.A
        self.n_rows = desired.n_points
        self.z_hat0 = as_scalar(z_star_hat0, "z_star_hat0", error=ConfigError)
        m_ref, T_ref, C_ref, basis = reconstructor.kernel_data
        self.geo = np.stack((self.A, reconstructor.A_inv, T_ref, C_ref, basis, np.eye(3)))
        sig = desired._signal
        self.kernel_args = (self.geo, m_ref, sig.times, sig.coef,
                            np.concatenate(([sig.h, gains.gamma, self.i], gains.K_w, gains.K_v)),
                            np.array([self.z_hat0, 0.0]),
                            np.zeros(14 + 2 * desired.n_points))
        self.state = self.kernel_args[5]
        self.out = self.kernel_args[6]

    kernel = staticmethod(step_3_3)

    @classmethod
    def from_images(cls, A: np.ndarray, p_star: np.ndarray, times: np.ndarray,
                    images: np.ndarray, p0: np.ndarray, gains: TrackingGains,
                    z_star_hat0: float, views=(), normal=None) -> CameraInHandTracker:
        """The tracker from measurable signals only: the normal ``n*`` is the one shared by
        the first image ``p0``, the desired images and the other taught ``views``
        (:func:`estimate_reference_normal`), or ``normal`` when the plane's is known.
        """
        rec, desired = desired_from_images(A, p_star, times, images, p0, views, 0, normal)
        return cls(rec, desired, gains, z_star_hat0)

    def reset(self) -> None:
        """Restore the initial depth estimate and forget the decomposition history."""
        self.state[:] = (self.z_hat0, 0.0)
        self.rec.reset()

    def _explain(self, p: np.ndarray, status: int) -> None:
        self.rec.reconstruct(p)  # the typed error with its detail (rec is restored)


def lyapunov_3_26(q_tilde: np.ndarray, e: np.ndarray, z_tilde: np.ndarray, z_star: float,
                  gamma: float) -> np.ndarray:
    """``V = q~_v^T q~_v + (1 - q~0)^2 + (z_i*/2) e^T e + z~*^2 / (2 gamma)``, (3-26),
    over a batch (the same form is (4-59) and (5-42) with their own ``e`` and ``z*``)."""
    qv = q_tilde[..., 1:]
    V = (qv * qv).sum(-1) + (1.0 - q_tilde[..., 0]) ** 2 + 0.5 * z_star * (e * e).sum(-1)
    return V + (z_tilde * z_tilde / (2.0 * gamma) if gamma > 0 else 0.0)
