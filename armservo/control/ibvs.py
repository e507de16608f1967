"""Image-based visual servoing (IBVS) on the feature points: the classical baseline.

With ``s`` the normalized coordinates ``(x_j, y_j)`` of the points, ``s_d(t)`` the
desired ones and ``e = s - s_d``, the points move as ``s_dot = L_s v_c`` for the camera's
body twist ``v_c``, with the interaction matrix of each point (Chaumette and Hutchinson
2006, "Visual servo control, Part I")::

    L_x = [[-1/Z, 0, x/Z, x y, -(1 + x^2), y],
           [0, -1/Z, y/Z, 1 + y^2, -x y, -x]]

and the law imposes ``e_dot = -lambda e``::

    v_c = -lambda L^+ e + L^+ s_d_dot

``L^+`` is the pseudo-inverse with its small singular values damped (:data:`SIGMA_DAMP`),
so a nearly singular ``L`` cannot command an unbounded twist; an ``L`` whose conditioning
is hopeless (:data:`SIGMA_STOP`) stops the run with a typed error.

``L`` is built at the current points and depths, at the desired ones, or is their mean
(ViSP's ``CURRENT``, ``DESIRED``, ``MEAN``). The depths come from measurable signals:
the homography of each view against ``p*`` gives ``alpha_j = z*_j / z_j`` (2-4), and a
fixed estimate of ``z*_i`` with the normal ``n*`` gives every ``z*_j``
(``z*_j = z*_i (n*^T m*_i) / (n*^T m*_j)``). ``s_d_dot`` is the rate of the fitted
desired image sequence.
"""

from __future__ import annotations

import math

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo._values import vec3
from armservo.control.base import (
    KernelController,
    minimal_error_quaternion,
    positive_scalars,
)
from armservo.control.desired import desired_from_images
from armservo.control.spline import SmoothSignal, sample_cubic
from armservo.errors import ConfigError, SingularInteractionError
from armservo.geometry.camera import normalize_2_6
from armservo.geometry.homography import reconstruct_2_4
from armservo.geometry.linalg3 import all_finite, mv
from armservo.geometry.rotations import quaternion_2_20

__all__ = ["INTERACTION", "SIGMA_DAMP", "SIGMA_STOP", "interaction_point",
           "interaction_points", "damped_solve", "ibvs_velocity", "step_ibvs",
           "IBVSController"]

INTERACTION = {"current": 0, "desired": 1, "mean": 2}
"""Where ``L`` is evaluated (ViSP's three choices)."""

SINGULAR_INTERACTION = 101
"""The status of :func:`step_ibvs` for a singular ``L`` (:data:`SIGMA_STOP`); the
controller raises :class:`~armservo.errors.SingularInteractionError`."""


@kernel
def interaction_point(x: float, y: float, Z: float) -> np.ndarray:
    """``L_x`` (2, 6) of a point at normalized ``(x, y)`` and depth ``Z``."""
    return np.array(((-1.0 / Z, 0.0, x / Z, x * y, -(1.0 + x * x), y),
                     (0.0, -1.0 / Z, y / Z, 1.0 + y * y, -x * y, -x)))


@kernel
def interaction_points(m: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """``L_s`` (2N, 6): the stacked ``L_x`` of the points ``m`` (N, 3 rows ``(x, y, 1)``)
    at depths ``Z`` (N,)."""
    n = m.shape[0]
    L = np.empty((2 * n, 6))
    for j in range(n):
        L[2 * j:2 * j + 2] = interaction_point(m[j, 0], m[j, 1], Z[j])
    return L


SIGMA_DAMP = 1e-4
"""Singular values of ``L`` below ``SIGMA_DAMP * sigma_max`` are damped: ``1 / sigma``
becomes ``sigma / (SIGMA_DAMP sigma_max)^2`` (continuous at the threshold, 0 at 0), so no
direction is amplified more than ``1 / (SIGMA_DAMP sigma_max)``. Above it the inverse is
the plain pseudo-inverse."""

SIGMA_STOP = 1e-6
"""``sigma_min / sigma_max`` below this: ``L`` is singular (e.g. the mean ``L`` at a
rotation of exactly 180 deg about the optical axis); the tick stops with
:class:`~armservo.errors.SingularInteractionError`."""


@kernel
def damped_solve(U: np.ndarray, s: np.ndarray, Vt: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``L^+ r`` from the thin SVD ``L = U diag(s) Vt``, the singular values below
    ``SIGMA_DAMP s[0]`` damped (:data:`SIGMA_DAMP`; a zero ``L`` gives zero)."""
    c = U.T @ r
    tau = SIGMA_DAMP * s[0]
    for k in range(s.shape[0]):
        if s[k] >= tau and s[k] > 0.0:
            c[k] /= s[k]
        elif tau > 0.0:
            c[k] *= s[k] / (tau * tau)
        else:
            c[k] = 0.0
    return Vt.T @ c


@kernel
def ibvs_velocity(L: np.ndarray, e: np.ndarray, s_d_dot: np.ndarray, lam: float) -> np.ndarray:
    """``v_c = -lambda L^+ e + L^+ s_d_dot``: ``e_dot = -lambda e`` for ``e = s - s_d``
    (``L`` finite; ``L^+`` of :func:`damped_solve`)."""
    U, s, Vt = np.linalg.svd(L, False)
    return damped_solve(U, s, Vt, -lam * e + s_d_dot)


@kernel
def step_ibvs(p: np.ndarray, t: float, dt: float, geo: np.ndarray, m_ref: np.ndarray,
              times: np.ndarray, coef: np.ndarray, par: np.ndarray, z_ref: np.ndarray,
              out: np.ndarray) -> int:
    """One IBVS tick from the pixels ``p`` (N, 2).

    ``geo`` (5, 3, 3): ``A, A^-1``, the reference homography data ``T_ref, C_ref`` and the
    plane basis ``(a1, a2, n*)``; the desired channels ``u (N), v (N), -ln alpha_d (N),
    q_d (4)``; ``par``: ``h, lambda, interaction, i``; ``z_ref``: the estimates of
    ``z*_j``. ``out``: the twist, ``e`` of point ``i`` (``x, y`` and ``ln z_i / z_di``),
    ``q~`` (3-5) of the homography (logged only), the fixed ``z*_i`` estimate, ``p_d``.
    Returns a status: :data:`SINGULAR_INTERACTION` when ``L`` is singular
    (:data:`SIGMA_STOP`; then ``out[13]`` holds its ``sigma_min / sigma_max``).
    """
    n = p.shape[0]
    A_inv = geo[1]
    m = normalize_2_6(A_inv, p)
    status, R, _, _, alpha, _ = reconstruct_2_4(m, m_ref, geo[2], geo[3], geo[4], True,
                                                geo[4], False)
    if status != st.OK:
        return status
    h, lam, mode, i = par[0], par[1], int(par[2]), int(par[3])
    y, yd = sample_cubic(times, coef, h, t)
    p_d = np.empty((n, 2))
    p_d[:, 0], p_d[:, 1] = y[:n], y[n:2 * n]
    m_d = normalize_2_6(A_inv, p_d)
    Z = z_ref / alpha  # alpha_j = z*_j / z_j (2-4)
    Z_d = z_ref * np.exp(y[2 * n:3 * n])
    e = np.empty(2 * n)
    s_d_dot = np.empty(2 * n)
    for j in range(n):
        e[2 * j], e[2 * j + 1] = m[j, 0] - m_d[j, 0], m[j, 1] - m_d[j, 1]
        r = mv(A_inv, vec3(yd[j], yd[n + j], 0.0))  # the rate of A^-1 p_d
        s_d_dot[2 * j], s_d_dot[2 * j + 1] = r[0], r[1]
    if mode == 0:
        L = interaction_points(m, Z)
    elif mode == 1:
        L = interaction_points(m_d, Z_d)
    else:
        L = 0.5 * (interaction_points(m, Z) + interaction_points(m_d, Z_d))
    if not all_finite(L.ravel()):
        return st.NONFINITE
    U, sv, Vt = np.linalg.svd(L, False)
    ratio = sv[-1] / sv[0] if sv[0] > 0.0 else 0.0
    if not ratio >= SIGMA_STOP:
        out[13] = ratio  # for the message
        return SINGULAR_INTERACTION
    v = damped_solve(U, sv, Vt, -lam * e + s_d_dot)  # ibvs_velocity, its SVD reused
    if not all_finite(v):
        return st.NONFINITE
    q_d = y[3 * n:3 * n + 4] / math.sqrt((y[3 * n:3 * n + 4] ** 2).sum())
    out[0:6] = v
    out[6], out[7], out[8] = e[2 * i], e[2 * i + 1], math.log(Z[i] / Z_d[i])
    out[9:13] = minimal_error_quaternion(quaternion_2_20(R), q_d)
    out[13] = z_ref[i]  # the fixed estimate of z*_i
    out[14:14 + 2 * n] = p_d.ravel()
    return st.OK


class IBVSController(KernelController):
    """IBVS on the points, with the tracking feedforward (see the module).

    Parameters
    ----------
    A : numpy.ndarray, shape (3, 3)
        Intrinsics.
    p_star : numpy.ndarray, shape (N, 2)
        The reference image (the depths' reference).
    times, images : numpy.ndarray
        The desired image sequence (K,), (K, N, 2).
    p0 : numpy.ndarray, shape (N, 2)
        The first image (a view for the normal estimate, with ``views``).
    lam : float
        Gain ``lambda``, 1/s.
    z_star_hat : float
        Fixed estimate of the depth ``z*_i`` of point ``i`` at the reference, m.
    interaction : str
        ``"current"``, ``"desired"`` or ``"mean"``.
    views : sequence of numpy.ndarray
        Other taught images (views for the normal estimate).
    feature : int
        The point ``i`` whose depth is estimated (and whose error is logged).
    normal : numpy.ndarray, optional
        The target plane's normal ``n*`` in the reference frame when it is known (else
        estimated from ``p0``, the desired images and ``views``).

    Raises
    ------
    GainConditionError
        ``lam`` not positive.
    ConfigError
        An unknown ``interaction``, or ``z_star_hat`` not positive.
    GeometryError
        Desired images that cannot be reconstructed against ``p*``.
    """

    where = "IBVS"

    def __init__(self, A, p_star, times, images, p0, lam: float, z_star_hat: float,
                 interaction: str = "current", views=(), feature: int = 0, normal=None):
        lam, z = self.check_gains(lam, z_star_hat)
        if interaction not in INTERACTION:
            raise ConfigError(f"unknown interaction {interaction!r}; known: "
                              f"{', '.join(INTERACTION)}")
        self.rec, desired = desired_from_images(A, p_star, times, images, p0, views, feature,
                                                normal)
        n = desired.n_points
        self.i, self.n_rows, self.lam, self.z_hat0 = desired.feature, n, lam, z
        self.interaction = interaction
        m_ref, T_ref, C_ref, basis = self.rec.kernel_data
        nm = m_ref @ basis[2]
        z_ref = z * nm[self.i] / nm  # z*_j = z*_i (n^T m*_i) / (n^T m*_j)
        sig = SmoothSignal(desired.times, np.concatenate(
            (desired.images[:, :, 0], desired.images[:, :, 1], -np.log(desired.alpha_d),
             desired.q_samples), axis=1))
        self.out = np.zeros(14 + 2 * n)
        self.kernel_args = (np.stack((self.rec.A, self.rec.A_inv, T_ref, C_ref, basis)), m_ref,
                            sig.times, sig.coef,
                            np.array([sig.h, lam, INTERACTION[interaction], self.i]), z_ref,
                            self.out)

    kernel = staticmethod(step_ibvs)

    @staticmethod
    def check_gains(lam: float, z_star_hat: float) -> tuple[float, float]:
        """``lambda`` and ``z_star_hat`` as positive floats.

        Raises
        ------
        GainConditionError
            Either not a positive finite number.
        """
        return positive_scalars((lam, "lambda"), (z_star_hat, "z_star_hat"))

    def _explain(self, p: np.ndarray, status: int) -> None:
        """A singular ``L`` raises :class:`SingularInteractionError`; other failures are
        explained by the homography."""
        if status == SINGULAR_INTERACTION:
            raise SingularInteractionError(
                f"IBVS: the {self.interaction} interaction matrix L is singular: "
                f"sigma_min / sigma_max = {self.out[13]:.3g} < {SIGMA_STOP:g} (as the mean L "
                f"at a rotation of 180 deg about the optical axis); use "
                f"interaction=current or another controller")
        self.rec.reconstruct(p)

    def reset(self) -> None:
        """Nothing to reset: IBVS has no estimates."""
