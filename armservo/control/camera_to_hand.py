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

from armservo import status as st
from armservo._jit import kernel
from armservo.control.base import (
    DepthEstimate,
    KernelController,
    TrackingGains,
    angular_velocity_3_19,
    bound_output,
    depth_update,
    estimate_error,
    minimal_error_quaternion,
    positive_gains,
    twist_error,
)
from armservo.control.desired import (
    DesiredImageTrajectory,
    check_reference_points,
    desired_3_7,
    sample_views,
)
from armservo.control.quaternion_tracking import interaction_3_18, translation_error_3_6
from armservo.errors import ConfigError
from armservo.geometry.camera import as_matrix3, as_scalar, as_vector, normalize_2_6
from armservo.geometry.homography import (
    EuclideanReconstructor,
    estimate_reference_normal,
    features_status,
    reconstruct_2_4,
)
from armservo.geometry.linalg3 import cross, inverse3, mm, mv, within
from armservo.geometry.rotations import quaternion_2_20

__all__ = ["CameraToHandTracker", "check_rotation", "desired_rotation_map", "linear_velocity_3_38",
           "patch_point_update_3_40", "step_3_4"]


def check_rotation(R: np.ndarray, name: str) -> np.ndarray:
    """``R`` as a 3x3 rotation matrix (orthonormal to 1e-9, determinant +1).

    Raises
    ------
    ConfigError
        Otherwise.
    """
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
    R_star = check_rotation(R_star, "R*")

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


@kernel
def step_3_4(p: np.ndarray, t: float, dt: float, geo: np.ndarray, m_ref: np.ndarray,
             times: np.ndarray, coef: np.ndarray, par: np.ndarray, state: np.ndarray,
             out: np.ndarray) -> int:
    """One tick of Section 3.4 from the pixels ``p`` of the patch: the feature checks and
    the reconstruction (2-4) on the known normal, ``R`` (3-30), the desired signals (3-7),
    (3-34), then (3-37)-(3-40).

    ``geo`` (7, 3, 3): ``A, A^-1``, the reference homography data ``T_ref, C_ref``, the
    plane basis ``(a1, a2, n*)``, the previous ``R_bar`` and ``R*``; ``par``: ``h, gamma,
    i, K_w (3), K_v (3), Gamma (3)``, the bound of the twist and the estimates; ``state``:
    ``z_hat``, ``s_hat`` (3), whether a previous ``R_bar`` exists. ``out``: the twist
    ``(v_e, w_e)`` (6), ``e`` (3), ``q~`` (4), the ``z_hat`` used (1), ``p_d`` (2N), the
    ``s_hat`` used (3). The state changes only when the tick succeeds. Returns a status:
    ``UNBOUNDED`` when the twist (``out[13] = 0``, the twist in ``out[0:6]``), ``z_hat``
    (1) or ``s_hat`` (2) would be NaN, inf or beyond the bound.
    """
    n = p.shape[0]
    status = features_status(p)[0]  # the feature checks of the reconstruction
    if status != st.OK:
        return status
    A = geo[0]
    m = normalize_2_6(geo[1], p)
    status, R_bar, _, _, alpha, _ = reconstruct_2_4(m, m_ref, geo[2], geo[3], geo[4], True,
                                                    geo[5], state[4] > 0.0)  # (2-4)
    if status != st.OK:
        return status
    h, gamma, i = par[0], par[1], int(par[2])
    K_w, K_v, Gamma, limit = par[3:6], par[6:9], par[9:12], par[12]
    p_d, p_ed, p_ed_dot, q_d, w_ed = desired_3_7(times, coef, h, t, n, i)  # (3-7), (3-34)
    R_star = geo[6]
    R = mm(R_bar, R_star)  # (3-30): R = R_bar R*
    qt = minimal_error_quaternion(quaternion_2_20(mm(R.T, R_star)), q_d)  # (3-33)
    w_e = angular_velocity_3_19(K_w, qt, w_ed)  # (3-37), R~ = R^T R_d (3-32)
    e = translation_error_3_6(p[i], alpha[i], p_ed)  # (3-6)
    L_v = interaction_3_18(A, m[i])  # (3-18)
    z_hat, s_hat = state[0], state[1:4].copy()
    v_e = linear_velocity_3_38(R, L_v, alpha[i], e, p_ed_dot, K_v, z_hat, w_e,
                               s_hat)  # (3-38)
    z_next = depth_update(z_hat, gamma, e, -p_ed_dot, dt)  # (3-39)
    s_next = patch_point_update_3_40(s_hat, alpha[i], Gamma, w_e, R, L_v, e, dt)  # (3-40)
    if not bound_output(out, v_e, w_e, z_next, limit):
        return st.UNBOUNDED
    if not within(s_next, limit):
        out[13] = 2.0
        return st.UNBOUNDED
    out[6:9], out[9:13], out[13] = e, qt, z_hat
    out[14:14 + 2 * n] = p_d.ravel()
    out[14 + 2 * n:17 + 2 * n] = s_hat
    state[0], state[1:4], state[4] = z_next, s_next, 1.0
    geo[5] = R_bar
    return st.OK


class CameraToHandTracker(DepthEstimate, KernelController):
    """Adaptive camera-to-hand tracking controller (3-37)-(3-40). Each tick is one
    compiled :func:`step_3_4`.

    Parameters
    ----------
    reconstructor : EuclideanReconstructor
        Built from ``A`` and the reference pixels ``p*`` of the patch at F*, with the
        normal ``n*`` known; it gives ``R_bar = R R*^T`` and ``alpha_i`` (3-29), (3-30).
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
        ``R_star`` not a rotation, ``z_star_hat0`` or ``s_hat0`` not finite, the
        reconstructor without the normal, or the reference and the desired images with
        different numbers of points.
    GainConditionError
        ``Gamma`` not positive.
    """

    _state_names = ("state", "geo", "rec")  # the kernel changes state and geo[5] on success
    _estimate_names = ("state",)
    where = "tracker (3-38)"
    extra_signals = (("s_hat", (3,)),)  # the estimate s_i-hat this tick used

    def __init__(self, reconstructor: EuclideanReconstructor, desired: DesiredImageTrajectory,
                 R_star: np.ndarray, gains: TrackingGains, Gamma, z_star_hat0: float,
                 s_hat0):
        self.Gamma = positive_gains(Gamma, 3, "Gamma")
        if reconstructor.normal is None:
            raise ConfigError("the tracker needs the plane normal n* (estimate_reference_normal)")
        check_reference_points(reconstructor.p_ref.shape[0], desired.n_points)
        self.rec = reconstructor
        self.desired = desired
        self.R_star = check_rotation(R_star, "R*")
        self.gains = gains
        self.A = reconstructor.A
        self.i = desired.feature
        self.n_rows = desired.n_points
        self.z_hat0 = as_scalar(z_star_hat0, "z_star_hat0", error=ConfigError)
        self.s_hat0 = as_vector(s_hat0, 3, "s_hat0", error=ConfigError).copy()
        m_ref, T_ref, C_ref, basis = reconstructor.kernel_data
        self.geo = np.stack((self.A, reconstructor.A_inv, T_ref, C_ref, basis, np.eye(3),
                             self.R_star))
        sig = desired._signal
        self.state = np.array([self.z_hat0, *self.s_hat0, 0.0])
        self.out = np.zeros(17 + 2 * desired.n_points)
        self.kernel_args = (self.geo, m_ref, sig.times, sig.coef,
                            np.concatenate(([sig.h, gains.gamma, self.i], gains.K_w, gains.K_v,
                                            self.Gamma, [self.limit])),
                            self.state, self.out)

    kernel = staticmethod(step_3_4)

    @property
    def s_hat(self) -> np.ndarray:
        """The current estimate ``s_i-hat`` (a view of the state)."""
        return self.state[1:4]

    @s_hat.setter
    def s_hat(self, value) -> None:
        self.state[1:4] = as_vector(value, 3, "s_hat", error=ConfigError)

    @classmethod
    def from_images(cls, A: np.ndarray, p_star: np.ndarray, times: np.ndarray,
                    images: np.ndarray, p0: np.ndarray, R_star: np.ndarray,
                    gains: TrackingGains, Gamma, z_star_hat0: float,
                    s_hat0, views=(), normal=None) -> CameraToHandTracker:
        """The controller from measurable signals and the a-priori ``R*``: the normal is
        ``normal`` when the plane's is known, else the one shared by ``p0``, the other
        ``views`` and the desired images."""
        if normal is None:
            normal = estimate_reference_normal(A, p_star, [p0, *views, *sample_views(images)])
        desired = DesiredImageTrajectory(times, images, EuclideanReconstructor(A, p_star, normal),
                                         0, rotation_map=desired_rotation_map(R_star))
        return cls(EuclideanReconstructor(A, p_star, normal), desired, R_star, gains, Gamma,
                   z_star_hat0, s_hat0)

    def reset(self) -> None:
        """Restore the initial estimates and forget the decomposition history."""
        self.state[:] = (self.z_hat0, *self.s_hat0, 0.0)
        self.rec.reset()

    def _explain(self, p: np.ndarray, status: int) -> None:
        """An unbounded twist or estimate by its name; the other failures by the
        reconstruction, given the kernel's continuity prior (``rec`` is restored)."""
        if status == st.UNBOUNDED:
            k = int(self.out[13])
            if k == 0:
                raise twist_error(self.out[0:6].copy())
            raise estimate_error(("z_hat", "s_hat")[k - 1], self.limit)
        self.rec.previous_R = self.geo[5].copy() if self.state[4] > 0.0 else None
        self.rec.reconstruct(p)


def lyapunov_3_45(q_tilde: np.ndarray, e: np.ndarray, z_tilde: np.ndarray,
                  s_tilde: np.ndarray, z_star: float, gamma: float,
                  Gamma: np.ndarray) -> np.ndarray:
    """(3-45): (3-26) plus ``s~_i^T Gamma^-1 s~_i / 2``, over a batch."""
    from armservo.control.quaternion_tracking import lyapunov_3_26

    return lyapunov_3_26(q_tilde, e, z_tilde, z_star, gamma) \
        + 0.5 * (s_tilde * s_tilde / np.asarray(Gamma)).sum(-1)
