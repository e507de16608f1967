"""2 1/2-D visual servoing (Malis, Chaumette and Boudet 1999): the baseline of Hu's family.

The error is the extended image coordinates of one point and the rotation from the
homography: ``e_v = (x_i - x_di, y_i - y_di, ln(Z_i / Z_di))`` (normalized coordinates)
and ``theta u`` of ``R_d R^T`` (the rotation of F in F_d; ``R``, ``R_d`` from (2-4)).
With ``Z_i = z*_i_hat / alpha_i`` (a fixed estimate of ``z*_i``), the extended
coordinates move as ``s_e_dot = L_v v + L_w w``::

    L_v = (1/Z_i) [[-1, 0, x], [0, -1, y], [0, 0, -1]]
    L_w = [[x y, -(1 + x^2), y], [1 + y^2, -x y, -x], [-y, x, 0]]

and the law, with the tracking feedforward of the fitted desired sequence::

    w = -lambda_w theta u + R~ w_cd                      ((3-19) with theta u for K_w q~_v)
    v = L_v^-1 (-lambda_v e_v + s_ed_dot - L_w w)

Hu's (3-19), (3-21) are this law in pixels with the quaternion, and an adaptive
``z*_i`` instead of a fixed one.
"""

from __future__ import annotations

import math

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo._values import mat3, vec3
from armservo.control.base import (
    KernelController,
    minimal_error_quaternion,
    positive_scalars,
)
from armservo.control.desired import desired_3_7, desired_from_images
from armservo.geometry.camera import normalize_2_6
from armservo.geometry.homography import reconstruct_2_4
from armservo.geometry.linalg3 import all_finite, inverse3, mv
from armservo.geometry.rotations import quaternion_2_20, rotation_2_15, theta_u

__all__ = ["interaction_2_5d", "velocity_2_5d", "step_2_5d", "Servo25D"]


@kernel
def interaction_2_5d(m: np.ndarray, Z: float) -> tuple[np.ndarray, np.ndarray]:
    """``(L_v, L_w)`` of the extended coordinates ``(x, y, ln Z)`` of the point ``m``."""
    x, y = m[0], m[1]
    L_v = mat3(vec3(-1.0, 0.0, x), vec3(0.0, -1.0, y), vec3(0.0, 0.0, -1.0)) / Z
    L_w = mat3(vec3(x * y, -(1.0 + x * x), y), vec3(1.0 + y * y, -x * y, -x), vec3(-y, x, 0.0))
    return L_v, L_w


@kernel
def velocity_2_5d(L_v: np.ndarray, L_w: np.ndarray, e_v: np.ndarray, s_ed_dot: np.ndarray,
                  w: np.ndarray, lam_v: float) -> np.ndarray:
    """``v = L_v^-1 (-lambda_v e_v + s_ed_dot - L_w w)``."""
    return mv(inverse3(L_v), -lam_v * e_v + s_ed_dot - mv(L_w, w))


@kernel
def step_2_5d(p: np.ndarray, t: float, dt: float, geo: np.ndarray, m_ref: np.ndarray,
              times: np.ndarray, coef: np.ndarray, par: np.ndarray, out: np.ndarray) -> int:
    """One 2 1/2-D tick from the pixels ``p`` (N, 2).

    ``geo`` (5, 3, 3): ``A, A^-1, T_ref, C_ref``, the plane basis; the desired channels of
    :class:`~armservo.control.desired.DesiredImageTrajectory`; ``par``: ``h, lambda_v,
    lambda_w, i, z*_i_hat``. ``out``: the twist, ``e_v``, ``q~``, ``z*_i_hat``, ``p_d``.
    """
    n = p.shape[0]
    A_inv = geo[1]
    m = normalize_2_6(A_inv, p)
    status, R, _, _, alpha, _ = reconstruct_2_4(m, m_ref, geo[2], geo[3], geo[4], True,
                                                geo[4], False)
    if status != st.OK:
        return status
    h, lam_v, lam_w, i, z_star = par[0], par[1], par[2], int(par[3]), par[4]
    p_d, p_ed, p_ed_dot, q_d, w_cd = desired_3_7(times, coef, h, t, n, i)
    qt = minimal_error_quaternion(quaternion_2_20(R), q_d)  # (3-5)
    w = -lam_w * theta_u(qt) + mv(rotation_2_15(qt), w_cd)
    m_d = mv(A_inv, vec3(p_ed[0], p_ed[1], 1.0))
    e_v = vec3(m[i, 0] - m_d[0], m[i, 1] - m_d[1], -math.log(alpha[i]) - p_ed[2])
    r = mv(A_inv, vec3(p_ed_dot[0], p_ed_dot[1], 0.0))
    s_ed_dot = vec3(r[0], r[1], p_ed_dot[2])
    L_v, L_w = interaction_2_5d(m[i], z_star / alpha[i])  # Z_i = z*_i / alpha_i
    v = velocity_2_5d(L_v, L_w, e_v, s_ed_dot, w, lam_v)
    if not (all_finite(v) and all_finite(w)):
        return st.NONFINITE
    out[0:3], out[3:6], out[6:9], out[9:13], out[13] = v, w, e_v, qt, z_star
    out[14:14 + 2 * n] = p_d.ravel()
    return st.OK


class Servo25D(KernelController):
    """2 1/2-D visual servoing with the tracking feedforward (see the module).

    Parameters
    ----------
    A : numpy.ndarray, shape (3, 3)
        Intrinsics.
    p_star : numpy.ndarray, shape (N, 2)
        The reference image.
    times, images : numpy.ndarray
        The desired image sequence (K,), (K, N, 2).
    p0 : numpy.ndarray, shape (N, 2)
        The first image (a view for the normal estimate, with ``views``).
    lam_v, lam_w : float
        Gains, 1/s.
    z_star_hat : float
        Fixed estimate of ``z*_i``, m.
    views : sequence of numpy.ndarray
        Other taught images (views for the normal estimate).
    feature : int
        The point ``i`` of the extended coordinates.
    normal : numpy.ndarray, optional
        The target plane's normal ``n*`` in the reference frame when it is known (else
        estimated from ``p0``, the desired images and ``views``).

    Raises
    ------
    GainConditionError
        A gain not positive.
    ConfigError
        ``z_star_hat`` not positive.
    """

    where = "2.5-D VS"

    def __init__(self, A, p_star, times, images, p0, lam_v: float, lam_w: float,
                 z_star_hat: float, views=(), feature: int = 0, normal=None):
        *gains, z = self.check_gains(lam_v, lam_w, z_star_hat)
        self.rec, desired = desired_from_images(A, p_star, times, images, p0, views, feature,
                                                normal)
        n = desired.n_points
        self.i, self.n_rows, self.z_hat0 = desired.feature, n, z
        self.lam_v, self.lam_w = gains
        m_ref, T_ref, C_ref, basis = self.rec.kernel_data
        sig = desired._signal
        self.out = np.zeros(14 + 2 * n)
        self.kernel_args = (np.stack((self.rec.A, self.rec.A_inv, T_ref, C_ref, basis)), m_ref,
                            sig.times, sig.coef,
                            np.array([sig.h, gains[0], gains[1], self.i, z]), self.out)

    kernel = staticmethod(step_2_5d)

    @staticmethod
    def check_gains(lam_v: float, lam_w: float, z_star_hat: float) -> tuple[float, ...]:
        """The gains and ``z_star_hat`` as positive floats.

        Raises
        ------
        GainConditionError
            One not a positive finite number.
        """
        return positive_scalars((lam_v, "lambda_v"), (lam_w, "lambda_w"),
                                (z_star_hat, "z_star_hat"))

    def _explain(self, p: np.ndarray, status: int) -> None:
        self.rec.reconstruct(p)

    def reset(self) -> None:
        """Nothing to reset: the estimate of ``z*_i`` is fixed."""
