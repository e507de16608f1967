"""Combined robust and adaptive regulation with an uncalibrated camera (Chapter 7).

The controller never sees the intrinsic matrix ``A``. It uses the pixels of N >= 4
coplanar features followed by M >= 4 vanishing points, the same pixels in the desired
(reference) image, and the bounds (7-2), (7-3) on the elements of ``A`` (only to check
the rotation gains (7-26)).

* Rotation: the robust law ``w_c = -K_w q_bar_v`` (7-25) on the measurable quaternion
  (7-16), (7-17), whose gains must satisfy (7-26).
* Translation: ``e = p_e - p_e*`` (7-21), (7-22) and the adaptive law (7-35), (7-36)
  on the linear parameterization (7-34) of the open-loop terms.

Each tick is one compiled :func:`step_7`: the measurements, (7-25), (7-35) and the
update (7-36). The bounds and the gains live in
:mod:`armservo.control.uncalibrated_gains`, the in-house regressor (7-24), (7-34) in
:mod:`armservo.control.uncalibrated_regressor`; their names are re-exported here.
"""

from __future__ import annotations

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo._values import vec3
from armservo.control.base import KernelController, ServoOutput, positive_gains
from armservo.control.quaternion_tracking import translation_error_3_6
from armservo.control.uncalibrated_gains import (
    CalibrationBounds,
    RotationGainCheck,
    TranslationGains,
    check_rotation_gains,
    gamma_from_pixel_degrees,
)
from armservo.control.uncalibrated_regressor import (
    N_PARAMETERS,
    PIXEL_DEGREES,
    open_loop_terms,
    regressor_row1,
    regressor_row2,
    regressor_row3,
    true_parameters,
    true_parameters_symbols,
)
from armservo.errors import GainConditionError, InvalidMeasurementError
from armservo.geometry.camera import as_array, as_index
from armservo.geometry.linalg3 import within
from armservo.geometry.uncalibrated import UncalibratedReconstructor, uncalibrated_measurement

__all__ = [
    "CalibrationBounds",
    "RotationGainCheck",
    "check_rotation_gains",
    "TranslationGains",
    "PIXEL_DEGREES",
    "N_PARAMETERS",
    "regressor_row1",
    "regressor_row2",
    "regressor_row3",
    "true_parameters",
    "true_parameters_symbols",
    "open_loop_terms",
    "gamma_from_pixel_degrees",
    "rotation_law_7_25",
    "translation_law_7_35",
    "parameter_update_7_36",
    "step_7",
    "UncalibratedServo",
]


# --- the laws, compiled from the same regressor functions ----------------------------------
_Y1, _Y2, _Y3 = (kernel(f) for f in (regressor_row1, regressor_row2, regressor_row3))
_CUTS = (N_PARAMETERS[0], N_PARAMETERS[0] + N_PARAMETERS[1])  # phi = (phi1, phi2, phi3)


@kernel
def rotation_law_7_25(K_w: np.ndarray, q_bar: np.ndarray) -> np.ndarray:
    """``w_c = -K_w q_bar_v``, (7-25)."""
    return -K_w * q_bar[1:]


@kernel
def translation_law_7_35(p_i: np.ndarray, alpha: float, w: np.ndarray, e: np.ndarray,
                         K_v: np.ndarray, phi1: np.ndarray, phi2: np.ndarray,
                         phi3: np.ndarray):
    """``v_ck = (K_vk e_k + Y_k phi_hat_k) / alpha_i``, (7-35), rows 3, 2, 1 in turn (``Y2``
    needs ``v_c3``, ``Y1`` needs ``v_c2`` and ``v_c3``). Returns ``(v_c, Y1, Y2, Y3)``."""
    u, v = p_i[0], p_i[1]
    Y3 = np.array(_Y3(u, v, w[0], w[1], w[2]))
    vc3 = (K_v[2] * e[2] + Y3 @ phi3) / alpha
    Y2 = np.array(_Y2(u, v, alpha, w[0], w[1], w[2], vc3))
    vc2 = (K_v[1] * e[1] + Y2 @ phi2) / alpha
    Y1 = np.array(_Y1(u, v, alpha, w[0], w[1], w[2], vc2, vc3))
    vc1 = (K_v[0] * e[0] + Y1 @ phi1) / alpha
    return vec3(vc1, vc2, vc3), Y1, Y2, Y3


@kernel
def parameter_update_7_36(phi: np.ndarray, Gamma: np.ndarray, Y1: np.ndarray, Y2: np.ndarray,
                          Y3: np.ndarray, e: np.ndarray, dt: float) -> np.ndarray:
    """One explicit Euler step of ``phi_hat_k_dot = Gamma_k Y_k^T e_k``, k = 1, 2, 3 (7-36),
    on the stacked ``phi_hat`` (33) with the diagonals ``Gamma`` (33). Returns the new
    estimates."""
    Y = np.concatenate((Y1, Y2, Y3))
    e_k = np.empty(Y.shape[0])  # e_k multiplies the entries of row k
    e_k[:_CUTS[0]], e_k[_CUTS[0]:_CUTS[1]], e_k[_CUTS[1]:] = e[0], e[1], e[2]
    return phi + Gamma * Y * e_k * dt


@kernel
def step_7(p: np.ndarray, t: float, dt: float, x_ref_v: np.ndarray, x_ref_f: np.ndarray,
           bases: np.ndarray, p_star: np.ndarray, par: np.ndarray, phi: np.ndarray,
           phi_tick: np.ndarray, out: np.ndarray) -> int:
    """One tick of Section 7.4 from the pixels ``p`` (N features then M vanishing points):
    the measurements (7-8), (7-16)-(7-18), Appendix E
    (:func:`~armservo.geometry.uncalibrated.uncalibrated_measurement`), then (7-25),
    (7-21), (7-35) and the update (7-36).

    ``x_ref_v``, ``x_ref_f``: the reference rows ``(u*, v*, 1)`` of the vanishing points and
    of the features; ``bases`` (4, 3, 3): their ``T, C`` (vanishing points, then features);
    ``p_star`` (N + M, 2); ``par``: ``i, limit, K_w (3), K_v (3), Gamma (33)``; ``phi``:
    the estimates (33), ``phi_tick``: those the last tick used. ``out``: the twist (6),
    ``e`` (3), ``q_bar`` (4), NaN (no depth estimate), ``p*`` (2(N + M)), then ``phi_hat``
    used (33), ``alpha`` (N), ``q_bar`` (4). The state changes only when the tick
    succeeds. Returns a status: ``UNBOUNDED`` when the twist or the new estimates
    leave ``limit`` (then ``out`` holds the twist and, in place of ``phi_hat``, the
    rejected estimates).
    """
    n, rows = x_ref_f.shape[0], p.shape[0]
    status, _, q_bar, _, alpha = uncalibrated_measurement(
        p, x_ref_v, bases[0], bases[1], x_ref_f, bases[2], bases[3], p_star[:n])
    if status != st.OK:
        return status
    i, limit = int(par[0]), par[1]
    K_w, K_v, Gamma = par[2:5], par[5:8], par[8:]
    a = alpha[i]
    w_c = rotation_law_7_25(K_w, q_bar)  # (7-25)
    p_e_star = vec3(p_star[i, 0], p_star[i, 1], 0.0)  # (7-22)
    e = translation_error_3_6(p[i], a, p_e_star)  # (7-21): the form of (3-6)
    v_c, Y1, Y2, Y3 = translation_law_7_35(p[i], a, w_c, e, K_v, phi[:_CUTS[0]],
                                           phi[_CUTS[0]:_CUTS[1]], phi[_CUTS[1]:])  # (7-35)
    phi_next = parameter_update_7_36(phi, Gamma, Y1, Y2, Y3, e, dt)  # (7-36)
    j = 14 + 2 * rows
    out[0:3], out[3:6] = v_c, w_c
    if not (within(out[0:6], limit) and within(phi_next, limit)):
        out[j:j + phi.shape[0]] = phi_next  # for the message
        return st.UNBOUNDED
    out[6:9], out[9:13], out[13] = e, q_bar, np.nan
    out[14:j] = p_star.ravel()
    out[j:j + phi.shape[0]] = phi
    j += phi.shape[0]
    out[j:j + n], out[j + n:j + n + 4] = alpha, q_bar
    phi_tick[:] = phi
    phi[:] = phi_next
    return st.OK


# --- the controller ------------------------------------------------------------------
class UncalibratedServo(KernelController):
    """Robust rotation (7-25) and adaptive translation (7-35), (7-36) regulation.

    Each tick is one compiled :func:`step_7`.

    Parameters
    ----------
    p_star : numpy.ndarray, shape (N + M, 2)
        Desired image: the N feature pixels ``p_i*`` then the M vanishing points.
    n_features : int
        N (>= 4; M >= 4 as well).
    bounds : CalibrationBounds
        (7-2), (7-3); used to check (7-26) only.
    K_w : array_like, shape (3,)
        ``(k_w1, k_w2, k_w3)`` of (7-25).
    translation : TranslationGains
    phi_hat0 : sequence of three arrays, shapes (15,), (13,), (5,)
        Initial parameter estimates.
    feature : int
        Index ``i`` of the feature used in (7-22).
    damping : dict, optional
        Explicit damping gains for :func:`check_rotation_gains`.
    check_gains : bool
        Raise :class:`GainConditionError` when (7-26) fails (default). ``False`` only
        records the outcome in :attr:`gain_check_error`.

    Attributes
    ----------
    gain_check : RotationGainCheck or None
    gain_check_error : str or None
    phi_hat : list of numpy.ndarray
        Current estimates (after the last update).
    phi_hat_tick : numpy.ndarray, shape (33,)
        The estimates used by the last control tick (before its update).
    """

    _state_names = ("_phi", "phi_hat_tick")  # step_7 changes both on success
    where = "uncalibrated servo (7-35)"

    def __init__(self, p_star: np.ndarray, n_features: int, bounds: CalibrationBounds,
                 K_w, translation: TranslationGains, phi_hat0, feature: int = 0,
                 damping: dict | None = None, check_gains: bool = True):
        self.rec = UncalibratedReconstructor(p_star, n_features)
        self.n = self.rec.n
        self.n_rows = self.rec.p_star.shape[0]
        self.i = as_index(feature, self.n, "feature index")
        self.bounds = bounds
        self.gain_check, self.gain_check_error = None, None
        try:
            self.gain_check = check_rotation_gains(K_w, bounds, damping)  # (7-26)
        except GainConditionError as err:
            if check_gains:
                raise
            self.gain_check_error = str(err)
        self.K_w = positive_gains(K_w, 3, "K_w")
        self.gains = translation
        try:
            phi0 = [as_array(x, "phi_hat0") for x in phi_hat0]
        except (TypeError, InvalidMeasurementError) as exc:
            raise InvalidMeasurementError(f"phi_hat0 must be three finite arrays of "
                                          f"{N_PARAMETERS}: {exc}") from exc
        if [x.shape for x in phi0] != [(n,) for n in N_PARAMETERS]:
            raise InvalidMeasurementError(f"phi_hat0 must be finite arrays of {N_PARAMETERS}")
        self.phi_hat0 = np.concatenate(phi0)
        self.p_star = self.rec.p_star
        self._cuts = np.cumsum(N_PARAMETERS)[:2]
        self._phi = self.phi_hat0.copy()
        self.phi_hat_tick = self.phi_hat0.copy()
        self.extra_signals = (("phi_hat", (sum(N_PARAMETERS),)), ("alpha", (self.n,)),
                              ("q_bar", (4,)))
        x_v, T_v, C_v, x_f, T_f, C_f, _ = self.rec.kernel_data
        par = np.concatenate(([self.i, self.limit], self.K_w, translation.K_v,
                              np.concatenate(translation.Gamma)))
        self.out = np.zeros(14 + 2 * self.n_rows + sum(N_PARAMETERS) + self.n + 4)
        self.kernel_args = (x_v, x_f, np.stack((T_v, C_v, T_f, C_f)),
                            np.ascontiguousarray(self.p_star), par, self._phi,
                            self.phi_hat_tick, self.out)

    kernel = staticmethod(step_7)

    @property
    def phi_hat(self) -> list[np.ndarray]:
        """The estimates after the last update, as three arrays."""
        return [x.copy() for x in np.split(self._phi, self._cuts)]

    def reset(self) -> None:
        """Restore the initial parameter estimates."""
        self._phi[:] = self.phi_hat0
        self.phi_hat_tick[:] = self.phi_hat0

    def _explain(self, p: np.ndarray, status: int) -> None:
        """A twist or estimate beyond ``limit`` raises the error of every controller's
        output check, on the state the sample would have left (``update`` restores it);
        other failures are explained by the measurement."""
        if status == st.UNBOUNDED:
            j = 14 + 2 * p.shape[0]
            self.phi_hat_tick[:] = self._phi
            self._phi[:] = self.out[j:j + self._phi.shape[0]]
            self._check_output(ServoOutput(self.out[0:6].copy(), self.out[6:9].copy(),
                                           self.out[9:13].copy(), np.nan, self.p_star))
            return
        self.rec.measure_checked(p)  # the typed error with its detail


def lyapunov_7_28(q: np.ndarray) -> np.ndarray:
    """``V1 = q_v^T q_v + (1 - q0)^2``, (7-28), over a batch."""
    qv = q[..., 1:]
    return (qv * qv).sum(-1) + (1.0 - q[..., 0]) ** 2


def lyapunov_7_38(e: np.ndarray, phi_tilde: np.ndarray, A: np.ndarray, z_star: float,
                  Gamma: np.ndarray) -> np.ndarray:
    """``V2 = (z_i*/2) (e1^2/a11 + e2^2/a22 + e3^2) + phi~^T Gamma^-1 phi~ / 2``, (7-38)."""
    w = np.array([1.0 / A[0, 0], 1.0 / A[1, 1], 1.0])
    return 0.5 * z_star * (e * e * w).sum(-1) + 0.5 * (phi_tilde ** 2 / Gamma).sum(-1)
