"""Collaborative visual servo tracking by daisy chaining, moving camera (Chapter 4).

A moving camera I (e.g. on a UAV; its motion is unknown to the controller) films the
controlled patch pi and the fixed reference patch pi*. A fixed reference camera I_R
filmed pi* (``p_ri*``) and, beforehand, the desired patch pi_d moving relative to pi*
(the desired video ``p_rd(t)``). The controller (4-52), (4-54) with the adaptive law
(4-55) drives the pose of F relative to I_R to that of F_d.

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

from armservo._jit import kernel
from armservo.control.base import (
    ServoController,
    ServoOutput,
    TrackingGains,
    angular_velocity_3_19,
    depth_update,
    minimal_error_quaternion,
)
from armservo.control.desired import DesiredImageTrajectory
from armservo.errors import ConfigError, InvalidMeasurementError
from armservo.geometry.camera import as_scalar, as_vector
from armservo.geometry.daisy_chain import (
    DaisyChainReconstructor,
    depths_from_known_patch,
    desired_rotation_map_441,
    quaternion_441_from_rotation,
)
from armservo.geometry.linalg3 import cross, mv

__all__ = ["DaisyChainTracker", "translation_error", "interaction_4_51",
           "interaction_Lv_prime", "linear_velocity_4_54"]


@kernel
def interaction_4_51(m_prime: np.ndarray) -> np.ndarray:
    """``L_v' = [[1, 0, -x'/z'], [0, 1, -y'/z'], [0, 0, 1]]``, (4-51)."""
    return np.array(((1.0, 0.0, -m_prime[0]), (0.0, 1.0, -m_prime[1]), (0.0, 0.0, 1.0)))


def interaction_Lv_prime(m_prime: np.ndarray) -> np.ndarray:
    """``L_v'`` of (4-51)."""
    return interaction_4_51(np.asarray(m_prime, dtype=float))


@kernel
def linear_velocity_4_54(z_ratio: float, R_prime: np.ndarray, m_prime: np.ndarray,
                         e: np.ndarray, m_ed_dot: np.ndarray, K_v: np.ndarray, z_hat: float,
                         w_c: np.ndarray, s_i: np.ndarray) -> np.ndarray:
    """``v_c = -(z_i'/z_ri*) R'^T L_v'^-1 (K_v e - z_hat m_ed_dot) - w_c^x s_i``, (4-54).

    ``L_v'^-1 = [[1, 0, x'], [0, 1, y'], [0, 0, 1]]`` (4-51)."""
    L_inv = np.array(((1.0, 0.0, m_prime[0]), (0.0, 1.0, m_prime[1]), (0.0, 0.0, 1.0)))
    return -z_ratio * mv(R_prime.T, mv(L_inv, K_v * e - z_hat * m_ed_dot)) - cross(w_c, s_i)


def translation_error(m_prime_i: np.ndarray, ln_z_ratio: float, m_rd_i: np.ndarray,
                      ln_z_rd_ratio: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Translation error ``e = m_e - m_ed`` of (4-46), (4-47).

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
    m_e = np.array((float(m_prime_i[0]), float(m_prime_i[1]), float(ln_z_ratio)))  # (4-47)
    m_ed = np.array((float(m_rd_i[0]), float(m_rd_i[1]), float(ln_z_rd_ratio)))  # (4-47)
    return m_e - m_ed, m_e, m_ed  # (4-46)


class DaisyChainTracker(ServoController):
    """Adaptive daisy-chaining tracker (4-52), (4-54), (4-55).

    Parameters
    ----------
    chain : DaisyChainReconstructor
        Holds A1, A2, ``p_ri*`` and ``R_r*``; reconstructs (4-35)-(4-40) each tick.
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
    """

    _state_names = ("z_hat", "chain", "last")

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
        self.z_hat = self.z_hat0
        self.last = None  # last DaisyChainReconstruction (for diagnostics)
        self._p_d = np.empty((2 * self.n, 2))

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

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """Extra logged signals: desired pixels in I_R and ``w_cd``."""
        return {"p_rd": (self.n, 2), "w_cd": (3,), "z_prime_ratio": ()}

    def reset(self) -> None:
        """Restore the initial estimate and forget the decomposition history."""
        self.z_hat = self.z_hat0
        self.chain.reset()

    def desired_pixels_in_I(self, rec, p_rd: np.ndarray, alpha_rd_i: float,
                            out: np.ndarray) -> np.ndarray:
        """Pixels of pi at the desired pose F_d, seen by camera I, from measured signals.

        The desired points in I_R in units of d*: ``m_bar_rdj/d* = (z_rj*/d*) m_rdj /
        alpha_rdj`` with ``z_rj*/d* = (x_hr + R_r m_j*/(n*^T m_j*))_z`` (4-22) and
        ``alpha_rdj`` of (4-37) at the fitted desired image; then into I by the inverse
        of (4-12): ``m_bar/d* = R_r^T (m_bar_rdj/d* - x_hr)``; then A1 (4-31).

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
        m_rd = np.empty((self.n, 3))
        m_rd[:, :2] = p_rd
        m_rd[:, 2] = 1.0
        m_rd = m_rd @ ch.A2_inv.T
        alpha_rd = ch.desired_depth_ratios(m_rd, self.i, alpha_rd_i)  # (4-37)
        X_star = rec.m_star / (rec.m_star @ rec.n_star)[:, None]  # m_bar_j*/d* in I
        z_r_star = X_star @ rec.R_r[2] + rec.x_hr[2]  # z_rj*/d* (4-22)
        X_rd = m_rd * (z_r_star / alpha_rd)[:, None]  # m_bar_rdj/d* in I_R
        X_I = (X_rd - rec.x_hr) @ rec.R_r  # R_r^T (X - x_hr), row-wise
        pix = (X_I / X_I[:, 2:3]) @ ch.A1.T
        out[:, :] = pix[:, :2]
        return out

    def _update(self, p: np.ndarray, t: float, dt: float) -> ServoOutput:
        # p is (2N, 2) float64 and finite, pi then pi* (ServoController.update)
        n = self.n
        g, i = self.gains, self.i
        rec = self.chain.reconstruct(p[:n], p[n:])  # (4-35)-(4-40)
        d = self.desired.sample(t)  # desired signals at the measurement time
        f = self.desired.sample(t + self.feedforward_lead * dt) if self.feedforward_lead \
            else d  # feedforward at the middle of the hold
        q = quaternion_441_from_rotation(rec.R_prime)  # (4-41)
        qt = minimal_error_quaternion(q, d.q_d)  # (4-44)
        w_c = angular_velocity_3_19(g.K_w, qt, f.w_cd)  # (4-52), R~ = R'^T R_rd (4-43)
        ln_ratio = rec.log_z_prime_over_z_r_star(i)  # ln(z_i'/z_ri*) (Section 4.5)
        A2_inv = self.chain.A2_inv
        m_rd_i = A2_inv @ np.array((d.p_ed[0], d.p_ed[1], 1.0))  # (4-32)
        m_ed_dot = A2_inv @ np.array((f.p_ed_dot[0], f.p_ed_dot[1], 0.0))  # rate of (4-47)
        m_ed_dot[2] = f.p_ed_dot[2]
        e, _, _ = translation_error(rec.m_prime[i], ln_ratio, m_rd_i,
                                    float(d.p_ed[2]))  # (4-46), (4-47)
        z_used = self.z_hat
        v_c = linear_velocity_4_54(math.exp(ln_ratio), rec.R_prime, rec.m_prime[i], e,
                                   m_ed_dot, g.K_v, z_used, w_c, self.s_i)  # (4-54)
        self.z_hat = depth_update(z_used, g.gamma, e, -m_ed_dot, dt)  # (4-55)
        p_d = self._p_d
        self.desired_pixels_in_I(rec, d.p_d, math.exp(-float(d.p_ed[2])), p_d[:n])
        p_d[n:] = p[n:]  # pi* is not controlled: its desired pixels are its pixels
        self.last = rec  # restored with the state if the base rejects the sample
        return ServoOutput(np.concatenate((v_c, w_c)), e, qt, z_used, p_d.copy(),
                           {"p_rd": d.p_d, "w_cd": f.w_cd,
                            "z_prime_ratio": math.exp(ln_ratio)})
