"""Collaborative visual servo tracking by daisy chaining, moving camera (Chapter 4).

A moving camera I (e.g. on a UAV; its motion is unknown to the controller) films the
controlled patch pi and the fixed reference patch pi*. A fixed reference camera I_R
filmed pi* (``p_ri*``) and, beforehand, the desired patch pi_d moving relative to pi*
(the desired video ``p_rd(t)``). The controller (4-52), (4-54) with the adaptive law
(4-55) drives the pose of F relative to I_R to that of F_d. Each tick is one compiled
:func:`step_4`::

    w_c = -K_w q~_v + R~ w_cd                                                   (4-52)
    v_c = -(z_i'/z_ri*) R'^T L_v'^-1 (K_v e - z_hat m_ed_dot) - w_c^x s_i      (4-54)
    z_hat_dot = -gamma e^T m_ed_dot                                             (4-55)

What the controller receives each tick (``p`` of :meth:`DaisyChainTracker.update`),
shape (2N, 2): the pixels of pi in camera I (rows 0..N-1, (4-31)) stacked over the
pixels of pi* in camera I (rows N..2N-1, (4-33)). It also uses the calibrations A1,
A2, the constant ``p_ri*``, the known ``R_r*``, the feature point ``s_i`` of (4-54) and
the desired video, fitted by smooth splines (:class:`DesiredImageTrajectory`): the
feedforward ``m_ed_dot`` and ``w_cd`` (4-50) come from those images only.

Output: the BODY twist ``(v_c, w_c)`` of the patch frame F relative to the fixed I_R
(the world), expressed in F (Appendix C, (C-2)).

``ServoOutput.p_d`` has the shape of ``p``. Rows 0..N-1 are the pixels pi would have
in camera I if it were at the desired pose F_d(t): the desired points of the video,
``m_rdi / alpha_rdi`` in I_R, moved into I through the measured daisy-chain link
(``R_r``, ``x_hr`` of G_r) and projected with A1, all in units of d* (no ground
truth). Rows N..2N-1 are the measured pixels of pi*: pi* is not controlled, so its
desired pixels are its current ones (zero error). ``p - p_d`` is thus the pixel
tracking error of pi in the image of the moving camera.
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
    TrackingGains,
    angular_velocity_3_19,
    bound_output,
    depth_update,
    estimate_error,
    minimal_error_quaternion,
    twist_error,
)
from armservo.control.desired import DesiredImageTrajectory, desired_3_7
from armservo.errors import ConfigError, InvalidMeasurementError
from armservo.geometry.camera import as_scalar, as_vector, normalize_2_6
from armservo.geometry.daisy_chain import (
    DaisyChainReconstructor,
    daisy_chain_4_38,
    daisy_chain_4_39,
    depths_from_known_patch,
    desired_depth_ratios_4_37,
    desired_rotation_map_441,
    quaternion_4_41,
    raise_desired,
)
from armservo.geometry.homography import features_status
from armservo.geometry.linalg3 import cross, mv, rows_dot, rows_mv

__all__ = ["DaisyChainTracker", "translation_error", "translation_error_4_46",
           "interaction_4_51", "interaction_Lv_prime", "linear_velocity_4_54",
           "desired_pixels_4_31", "step_4"]


@kernel
def interaction_4_51(m_prime: np.ndarray) -> np.ndarray:
    """``L_v' = [[1, 0, -x'/z'], [0, 1, -y'/z'], [0, 0, 1]]``, (4-51)."""
    return mat3(vec3(1.0, 0.0, -m_prime[0]), vec3(0.0, 1.0, -m_prime[1]), vec3(0.0, 0.0, 1.0))


def interaction_Lv_prime(m_prime: np.ndarray) -> np.ndarray:
    """``L_v'`` of (4-51)."""
    return interaction_4_51(np.asarray(m_prime, dtype=float))


@kernel
def linear_velocity_4_54(z_ratio: float, R_prime: np.ndarray, m_prime: np.ndarray,
                         e: np.ndarray, m_ed_dot: np.ndarray, K_v: np.ndarray, z_hat: float,
                         w_c: np.ndarray, s_i: np.ndarray) -> np.ndarray:
    """``v_c = -(z_i'/z_ri*) R'^T L_v'^-1 (K_v e - z_hat m_ed_dot) - w_c^x s_i``, (4-54).

    ``L_v'^-1 = [[1, 0, x'], [0, 1, y'], [0, 0, 1]]`` (4-51)."""
    L_inv = mat3(vec3(1.0, 0.0, m_prime[0]), vec3(0.0, 1.0, m_prime[1]), vec3(0.0, 0.0, 1.0))
    return -z_ratio * mv(R_prime.T, mv(L_inv, K_v * e - z_hat * m_ed_dot)) - cross(w_c, s_i)


@kernel
def translation_error_4_46(m_prime_i: np.ndarray, ln_z_ratio: float, m_rd_i: np.ndarray,
                           ln_z_rd_ratio: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``e = m_e - m_ed`` (4-46) with ``m_e = [x_i', y_i', ln(z_i'/z_ri*)]`` and
    ``m_ed = [x_rdi, y_rdi, ln(z_rdi/z_ri*)]`` (4-47)."""
    m_e = vec3(m_prime_i[0], m_prime_i[1], ln_z_ratio)  # (4-47)
    m_ed = vec3(m_rd_i[0], m_rd_i[1], ln_z_rd_ratio)  # (4-47)
    return m_e - m_ed, m_e, m_ed  # (4-46)


def translation_error(m_prime_i: np.ndarray, ln_z_ratio: float, m_rd_i: np.ndarray,
                      ln_z_rd_ratio: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Translation error ``e = m_e - m_ed`` of (4-46), (4-47) (:func:`translation_error_4_46`).

    Parameters
    ----------
    m_prime_i : numpy.ndarray, shape (3,)
        ``m_i'``, normalized coordinates of the feature of pi in I_R.
    ln_z_ratio : float
        ``ln(z_i'/z_ri*)``.
    m_rd_i : numpy.ndarray, shape (3,) or (2,)
        ``m_rdi``, normalized coordinates of the desired feature in I_R.
    ln_z_rd_ratio : float
        ``ln(z_rdi/z_ri*) = -ln(alpha_rdi)``.

    Returns
    -------
    e, m_e, m_ed : numpy.ndarray, shape (3,)
    """
    return translation_error_4_46(np.array((float(m_prime_i[0]), float(m_prime_i[1]))),
                                  float(ln_z_ratio),
                                  np.array((float(m_rd_i[0]), float(m_rd_i[1]))),
                                  float(ln_z_rd_ratio))


@kernel
def desired_pixels_4_31(A1: np.ndarray, m_rd: np.ndarray, alpha_rd: np.ndarray,
                        m_star: np.ndarray, n_star: np.ndarray, R_r: np.ndarray,
                        x_hr: np.ndarray) -> np.ndarray:
    """Pixels (N, 2) of pi at the desired pose F_d, seen by camera I, from measured signals.

    The desired points in I_R in units of d*: ``m_bar_rdj/d* = (z_rj*/d*) m_rdj /
    alpha_rdj`` with ``z_rj*/d* = (x_hr + R_r m_j*/(n*^T m_j*))_z`` (4-22); then into I
    by the inverse of (4-12): ``m_bar/d* = R_r^T (m_bar_rdj/d* - x_hr)``; then A1 (4-31).
    """
    N = m_rd.shape[0]
    X_star = m_star / rows_dot(m_star, n_star).reshape((N, 1))  # m_bar_j*/d* in I
    z_r_star = rows_dot(X_star, R_r[2]) + x_hr[2]  # z_rj*/d* (4-22)
    X_rd = m_rd * (z_r_star / alpha_rd).reshape((N, 1))  # m_bar_rdj/d* in I_R
    for j in range(N):
        X_rd[j] = X_rd[j] - x_hr
    X_I = rows_mv(R_r.T, X_rd)  # R_r^T (X - x_hr) (4-12)
    pix = rows_mv(A1, X_I / X_I[:, 2:3])  # (4-31)
    return np.ascontiguousarray(pix[:, :2])


@kernel
def step_4(p: np.ndarray, t: float, dt: float, geo: np.ndarray, m_r_star: np.ndarray,
           times: np.ndarray, coef: np.ndarray, par: np.ndarray, state: np.ndarray,
           out: np.ndarray) -> int:
    """One tick of Chapter 4 from the pixels ``p`` (2N, 2) of pi then pi* in camera I: the
    feature checks, the daisy chain (4-35)-(4-40), the desired signals of the video in
    I_R, then (4-41)-(4-55) and the desired pixels in I.

    ``geo`` (9, 3, 3): ``A1, A1^-1, A2^-1``, the plane basis ``(a1, a2, n_r*)`` of pi* in
    I_R, ``R_r*``, the reference homography data ``T_ref, C_ref`` of ``p_ri*``, and the
    previous ``R_r``, ``R_bar`` (the continuity prior of the ``"decompose"`` branch);
    ``m_r_star`` (N, 3): pi* in I_R; ``times, coef``: the fitted desired channels;
    ``par``: ``h, gamma, i, feedforward_lead, K_w (3), K_v (3), s_i (3)``, the bound of
    the twist and the estimate, whether the branch is ``"known-normal"``; ``state``:
    ``z_hat``, whether a previous ``R_r``, ``R_bar`` exists. ``out``: the twist ``(v_c, w_c)``
    (6), ``e`` (3), ``q~`` (4), the ``z_hat`` used (1), ``p_d`` (4N), then ``p_rd`` (2N),
    ``w_cd`` (3), ``z_i'/z_ri*`` (1). The state changes only when the tick succeeds.
    Returns a status: ``UNBOUNDED`` when the twist (``out[13] = 0``) or ``z_hat`` (1)
    would be NaN, inf or beyond the bound; a failure of the desired depth ratios (4-37)
    leaves its ``which`` in ``out[13]`` (:func:`~armservo.geometry.daisy_chain.
    raise_desired`).
    """
    n = p.shape[0] // 2
    p_pi, p_star = np.ascontiguousarray(p[:n]), np.ascontiguousarray(p[n:])
    if n != 4:  # four points: the exact homography refuses degenerate ones itself
        status = features_status(p_pi)[0]
        if status != st.OK:
            return status
        status = features_status(p_star)[0]
        if status != st.OK:
            return status
    A1, A1_inv, A2_inv, basis_r, R_r_star, T_ref, C_ref = geo[0], geo[1], geo[2], geo[3], \
        geo[4], geo[5], geo[6]
    m, m_s = normalize_2_6(A1_inv, p_pi), normalize_2_6(A1_inv, p_star)  # (4-31)
    status, _, H_r, H, R_r, x_hr, n_star, R_bar, _ = daisy_chain_4_38(
        m, m_s, m_r_star, basis_r, par[14] > 0.0, geo[7:9], state[1] > 0.0)  # (4-38), (4-35)
    if status != st.OK:
        return status
    status, _, alpha, alpha_r, _, _, _, _, _, _, R_prime, m_prime, z_ratio = \
        daisy_chain_4_39(H_r, H, m, m_s, m_r_star, R_r, x_hr, n_star, R_bar,
                         R_r_star)  # (4-36), (4-13), (4-1), (4-39), (4-40)
    if status != st.OK:
        return status
    h, gamma, i, lead = par[0], par[1], int(par[2]), par[3]
    K_w, K_v, s_i, limit = par[4:7], par[7:10], par[10:13], par[13]
    p_rd, p_ed, p_ed_dot, q_d, w_cd = desired_3_7(times, coef, h, t, n, i)  # at t
    if lead > 0.0:  # the feedforward at the middle of the hold
        _, _, p_ed_dot, _, w_cd = desired_3_7(times, coef, h, t + lead * dt, n, i)
    qt = minimal_error_quaternion(quaternion_4_41(R_prime), q_d)  # (4-41), (4-44)
    w_c = angular_velocity_3_19(K_w, qt, w_cd)  # (4-52), R~ = R'^T R_rd (4-43)
    ln_ratio = math.log(z_ratio[i] * alpha_r[i] / alpha[i])  # ln(z_i'/z_ri*) (Section 4.5)
    m_rd_i = mv(A2_inv, vec3(p_ed[0], p_ed[1], 1.0))  # (4-32)
    m_ed_dot = mv(A2_inv, vec3(p_ed_dot[0], p_ed_dot[1], 0.0))  # rate of (4-47)
    m_ed_dot = vec3(m_ed_dot[0], m_ed_dot[1], p_ed_dot[2])
    e = translation_error_4_46(m_prime[i], ln_ratio, m_rd_i, p_ed[2])[0]  # (4-46), (4-47)
    z_hat = state[0]
    v_c = linear_velocity_4_54(math.exp(ln_ratio), R_prime, m_prime[i], e, m_ed_dot, K_v,
                               z_hat, w_c, s_i)  # (4-54)
    z_next = depth_update(z_hat, gamma, e, -m_ed_dot, dt)  # (4-55)
    m_rd = normalize_2_6(A2_inv, p_rd)  # (4-32)
    status, which, alpha_rd = desired_depth_ratios_4_37(m_r_star, T_ref, C_ref, m_rd, i,
                                                        math.exp(-p_ed[2]))  # (4-37)
    if status != st.OK:
        out[13] = which
        return status
    p_d = desired_pixels_4_31(A1, m_rd, alpha_rd, m_s, n_star, R_r, x_hr)
    if not bound_output(out, v_c, w_c, z_next, limit):
        return st.UNBOUNDED
    out[6:9], out[9:13], out[13] = e, qt, z_hat
    j = 14 + 4 * n
    out[14:14 + 2 * n] = p_d.ravel()
    out[14 + 2 * n:j] = p_star.ravel()  # pi* is not controlled: its desired pixels are its pixels
    out[j:j + 2 * n] = p_rd.ravel()
    out[j + 2 * n:j + 2 * n + 3] = w_cd
    out[j + 2 * n + 3] = math.exp(ln_ratio)
    state[0], state[1] = z_next, 1.0
    geo[7], geo[8] = R_r, R_bar
    return st.OK


class DaisyChainTracker(DepthEstimate, KernelController):
    """Adaptive daisy-chaining tracker (4-52), (4-54), (4-55). Each tick is one compiled
    :func:`step_4`.

    Parameters
    ----------
    chain : DaisyChainReconstructor
        Holds A1, A2, ``p_ri*``, ``R_r*`` and the branch of the decompositions; the tick
        reconstructs (4-35)-(4-40) as :meth:`DaisyChainReconstructor.reconstruct` does.
    desired : DesiredImageTrajectory
        The desired video of I_R, reconstructed against ``p_ri*`` by (4-37) with
        ``rotation_map = desired_rotation_map_441(R_r*)``: its ``q_d`` is the (4-42)
        quaternion of ``R_rd`` and its ``w_cd`` that of (4-50); its pixel channels are
        those of I_R (A2).
    s_i : numpy.ndarray, shape (3,)
        The feature point ``s_i`` of (4-54), in F (the one ``desired.feature`` indexes).
    gains : TrackingGains
        ``K_w`` (4-52), ``K_v`` (4-54), ``gamma`` (4-55).
    z_star_hat0 : float
        Initial estimate of the unknown depth ``z_ri*`` of feature i of pi* in I_R, m.
    feedforward_lead : float
        The twist is held over ``[t, t + dt]`` (zero-order hold). The feedforward terms
        ``w_cd`` (4-52) and ``m_ed_dot`` (4-54), (4-55) are sampled at
        ``t + feedforward_lead * dt``; the default 0.5 (the middle of the hold) removes
        the O(dt) lag of the hold, which otherwise leaves ``||q~_v|| ~ dt |w_cd_dot| /
        (2 K_w)``. The errors ``q~`` and ``e`` use the desired signals at ``t``. 0 gives
        the literal sampled law.

    Raises
    ------
    ConfigError
        A bad ``z_star_hat0`` or ``feedforward_lead``.
    InvalidMeasurementError
        A bad ``s_i``, or desired images with another number of points than ``p_r*``.
    """

    _state_names = ("state", "geo", "chain")  # the kernel changes state, geo[7:9] on success
    _estimate_names = ("state",)
    where = "daisy-chain tracker (4-54)"
    kernel = staticmethod(step_4)

    def __init__(self, chain: DaisyChainReconstructor, desired: DesiredImageTrajectory,
                 s_i: np.ndarray, gains: TrackingGains, z_star_hat0: float,
                 feedforward_lead: float = 0.5):
        s_i = as_vector(np.ravel(s_i) if isinstance(s_i, np.ndarray) else s_i, 3, "s_i")
        if desired.n_points != chain.n_points:
            raise InvalidMeasurementError(
                f"desired images have {desired.n_points} points, p_r* has {chain.n_points}")
        z_star_hat0 = as_scalar(z_star_hat0, "z_star_hat0", positive=True, error=ConfigError)
        feedforward_lead = as_scalar(feedforward_lead, "feedforward_lead", error=ConfigError)
        if not 0.0 <= feedforward_lead <= 1.0:
            raise ConfigError(f"feedforward_lead must be in [0, 1], got {feedforward_lead}")
        self.feedforward_lead = feedforward_lead
        self.chain = chain
        self.desired = desired
        self.s_i = s_i
        self.gains = gains
        self.i = desired.feature
        self.n = chain.n_points
        self.n_rows = 2 * self.n
        self.z_hat0 = z_star_hat0
        self.extra_signals = (("p_rd", (self.n, 2)), ("w_cd", (3,)), ("z_prime_ratio", ()))
        ref = chain._ref_r
        self.geo = np.stack((chain.A1, chain.A1_inv, chain.A2_inv, chain._basis_r,
                             chain.R_r_star, ref.T_ref, ref.C_ref, np.eye(3), np.eye(3)))
        sig = desired._signal
        self.state = np.array([self.z_hat0, 0.0])
        self.out = np.zeros(14 + 6 * self.n + 4)
        par = np.concatenate(([sig.h, gains.gamma, self.i, feedforward_lead], gains.K_w,
                              gains.K_v, s_i, [self.limit, chain.branch == "known-normal"]))
        self.kernel_args = (self.geo, chain.m_r_star, sig.times, sig.coef, par, self.state,
                            self.out)

    @classmethod
    def from_images(cls, A1: np.ndarray, A2: np.ndarray, p_r_star: np.ndarray,
                    R_r_star: np.ndarray, times: np.ndarray, images: np.ndarray,
                    s: np.ndarray, gains: TrackingGains,
                    z_star_hat0: float | None = None) -> DaisyChainTracker:
        """The controller from measurable signals, the known ``R_r*`` and the feature
        geometry ``s`` (feature 0 is the one of (4-54)). ``z_star_hat0`` None: from the
        reference image ``p_r*`` and ``s`` (:func:`depths_from_known_patch`)."""
        if z_star_hat0 is None:
            z_star_hat0 = float(depths_from_known_patch(A2, p_r_star, s)[0])
        chain = DaisyChainReconstructor(A1, A2, p_r_star, R_r_star)
        desired = DesiredImageTrajectory(times, images, chain.desired_reconstructor(), 0,
                                         rotation_map=desired_rotation_map_441(R_r_star))
        return cls(chain, desired, s[0], gains, z_star_hat0)

    def reset(self) -> None:
        """Restore the initial estimate and forget the decomposition history."""
        self.state[:] = (self.z_hat0, 0.0)
        self.chain.reset()

    def desired_pixels_in_I(self, rec, p_rd: np.ndarray, alpha_rd_i: float,
                            out: np.ndarray) -> np.ndarray:
        """Pixels of pi at the desired pose F_d, seen by camera I, from measured signals
        (:func:`desired_pixels_4_31` with ``alpha_rdj`` of (4-37) at the fitted desired
        image).

        Parameters
        ----------
        rec : DaisyChainReconstruction
            This tick's reconstruction.
        p_rd : numpy.ndarray, shape (N, 2)
            Fitted desired pixels in I_R.
        alpha_rd_i : float
            Fitted depth ratio ``alpha_rdi`` of the feature.
        out : numpy.ndarray, shape (N, 2)
        """
        ch = self.chain
        m_rd = normalize_2_6(ch.A2_inv, np.ascontiguousarray(p_rd, dtype=float))  # (4-32)
        alpha_rd = ch.desired_depth_ratios(m_rd, self.i, alpha_rd_i)  # (4-37)
        out[:, :] = desired_pixels_4_31(ch.A1, m_rd, alpha_rd, rec.m_star, rec.n_star,
                                        np.ascontiguousarray(rec.R_r),
                                        np.ascontiguousarray(rec.x_hr))
        return out

    def _explain(self, p: np.ndarray, status: int) -> None:
        """An unbounded twist or estimate by its name; a failed reconstruction by the
        chain's (its detail, given the kernel's continuity prior; ``chain`` is restored);
        then the desired depth ratios (4-37)."""
        if status == st.UNBOUNDED:
            if int(self.out[13]) == 0:
                raise twist_error(self.out[0:6].copy())
            raise estimate_error("z_hat", self.limit)
        n, ch = self.n, self.chain
        has_prev = self.state[1] > 0.0
        ch.previous_R_r = self.geo[7].copy() if has_prev else None
        ch.previous_R_bar = self.geo[8].copy() if has_prev else None
        ch.reconstruct(p[:n], p[n:])
        raise_desired(status, int(self.out[13]))
