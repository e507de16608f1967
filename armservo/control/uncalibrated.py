"""Combined robust and adaptive regulation with an uncalibrated camera (Chapter 7).

The controller never sees the intrinsic matrix ``A``. It uses the pixels of N >= 4
coplanar features followed by M >= 4 vanishing points, the same pixels in the desired
(reference) image, and the bounds (7-2), (7-3) on the elements of ``A`` (only to check
the rotation gains (7-26)).

* Rotation: the robust law ``w_c = -K_w q_bar_v`` (7-25) on the measurable quaternion
  (7-16), (7-17), whose gains must satisfy (7-26).
* Translation: ``e = p_e - p_e*`` (7-21), (7-22) and the adaptive law (7-35), (7-36)
  on the linear parameterization (7-34) of the open-loop terms.

The bounds and the gains live in :mod:`armservo.control.uncalibrated_gains`, the
in-house regressor (7-24), (7-34) in :mod:`armservo.control.uncalibrated_regressor`;
their names are re-exported here.
"""

from __future__ import annotations

import math

import numpy as np

from armservo._jit import kernel
from armservo.control.base import ServoController, ServoOutput, positive_gains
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
from armservo.geometry.uncalibrated import UncalibratedReconstructor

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
    "UncalibratedServo",
]


# --- the laws, compiled from the same regressor functions ----------------------------------
_Y1, _Y2, _Y3 = (kernel(f) for f in (regressor_row1, regressor_row2, regressor_row3))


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
    return np.array((vc1, vc2, vc3)), Y1, Y2, Y3


# --- the controller ------------------------------------------------------------------
class UncalibratedServo(ServoController):
    """Robust rotation (7-25) and adaptive translation (7-35), (7-36) regulation.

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

    _state_names = ("_phi", "phi_hat_tick", "last")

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
        self.last = None

    @property
    def phi_hat(self) -> list[np.ndarray]:
        """The estimates after the last update, as three arrays."""
        return [x.copy() for x in np.split(self._phi, self._cuts)]

    def reset(self) -> None:
        """Restore the initial parameter estimates."""
        self._phi[:] = self.phi_hat0
        self.phi_hat_tick[:] = self.phi_hat0
        self.last = None

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """Shapes of the signals put in ``ServoOutput.extra``."""
        return {"phi_hat": (sum(N_PARAMETERS),), "alpha": (self.n,), "q_bar": (4,)}

    def _update(self, p: np.ndarray, t: float, dt: float) -> ServoOutput:
        """``twist`` = ``(v_c, w_c)``; ``e`` (7-21); ``q_tilde`` = ``q_bar`` (its
        ``||q_bar_v|| = ||q_v||``, (7-18)); ``z_hat`` = NaN (``z_i*`` is inside ``phi``);
        ``p_d = p*``; ``extra``: ``phi_hat`` used this tick, ``alpha``, ``q_bar``. ``p`` is
        (N + M, 2) float64 and finite (ServoController.update)."""
        meas = self.rec.measure_checked(p)
        self.last = meas  # restored with the state if the sample is rejected
        i = self.i
        alpha = float(meas.alpha[i])
        w_c = rotation_law_7_25(self.K_w, meas.q_bar)  # (7-25)
        e = np.concatenate((p[i] - self.p_star[i], [-math.log(alpha)]))  # (7-21), (7-22)
        phi = np.split(self._phi, self._cuts)
        v_c, Y1, Y2, Y3 = translation_law_7_35(p[i], alpha, w_c, e, self.gains.K_v,
                                               *phi)  # (7-35)
        used = self._phi.copy()
        Y = np.concatenate((Y1, Y2, Y3))
        e_k = np.repeat(e, N_PARAMETERS)  # e_k multiplies the entries of row k
        self._phi += np.concatenate(self.gains.Gamma) * Y * e_k * dt  # (7-36): Gamma Y^T e
        self.phi_hat_tick[:] = used
        return ServoOutput(np.concatenate((v_c, w_c)), e, meas.q_bar, math.nan, self.p_star,
                           {"phi_hat": used, "alpha": meas.alpha, "q_bar": meas.q_bar})


def lyapunov_7_28(q: np.ndarray) -> np.ndarray:
    """``V1 = q_v^T q_v + (1 - q0)^2``, (7-28), over a batch."""
    qv = q[..., 1:]
    return (qv * qv).sum(-1) + (1.0 - q[..., 0]) ** 2


def lyapunov_7_38(e: np.ndarray, phi_tilde: np.ndarray, A: np.ndarray, z_star: float,
                  Gamma: np.ndarray) -> np.ndarray:
    """``V2 = (z_i*/2) (e1^2/a11 + e2^2/a22 + e3^2) + phi~^T Gamma^-1 phi~ / 2``, (7-38)."""
    w = np.array([1.0 / A[0, 0], 1.0 / A[1, 1], 1.0])
    return 0.5 * z_star * (e * e * w).sum(-1) + 0.5 * (phi_tilde ** 2 / Gamma).sum(-1)
