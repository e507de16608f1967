"""Regulation robust to camera-calibration error (Chapter 6): (6-33) and (6-36).

The controller knows only a best guess ``A_hat`` of the intrinsics. It measures
the pixels of the feature points and of four (or more) vanishing points, and is
given the desired image (features and vanishing points) of the goal pose F*:

- ``R_hat = A~ R A~^-1`` from the vanishing points (6-9)-(6-13);
- the quaternion estimate ``q_hat`` (6-22), (6-23), its sign chosen once;
- ``w_c = -K_w q_v_hat`` (6-33);
- ``v_c = K_v e_hat`` with ``e_hat = (z_i / z_i*) m_hat_i - m_hat_i*`` (6-36), (6-37),
  the depth ratio from the feature homography scaled against ``R_hat`` (6-4), (6-6).

The output is the camera's body twist ``(v_c, w_c)`` in F.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo.control.base import KernelController, twist_error
from armservo.errors import DecompositionError, GainConditionError, InvalidMeasurementError
from armservo.geometry.camera import normalize_2_6, validate_intrinsics
from armservo.geometry.checks import MATRIX_LIMIT, as_index
from armservo.geometry.homography import check_features
from armservo.geometry.linalg3 import abs_max, all_finite, dot, within
from armservo.geometry.projective import ReferenceHomography, homography_to_reference
from armservo.geometry.vanishing.quaternion import (
    QuaternionEstimator,
    estimate_6_23,
    raise_for_estimate,
)
from armservo.geometry.vanishing.rotation import (
    VanishingRotation,
    normalized_estimates,
    vanishing_rotation_6_13,
)
from armservo.geometry.vanishing.scale import raise_for_scale, scale_6_6

__all__ = ["CalibrationErrorGains", "CalibrationErrorController", "translation_error_6_37",
           "twist_6_33_6_36", "step_6"]


@dataclass(frozen=True)
class CalibrationErrorGains:
    """Scalar gains of (6-33) and (6-36).

    Attributes
    ----------
    K_w : float
        Rotation gain, 1/s.
    K_v : float
        Translation gain, m/s (``e_hat`` is unitless).
    """

    K_w: float = 5.0
    K_v: float = 5.0

    def __post_init__(self) -> None:
        for name in ("K_w", "K_v"):
            val = getattr(self, name)
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
                raise GainConditionError(f"{name} must be a positive scalar, got {val!r}")
            object.__setattr__(self, name, float(val))


@kernel
def translation_error_6_37(ratio: float, m_i: np.ndarray, m_i_star: np.ndarray) -> np.ndarray:
    """``e_hat = (z_i / z_i*) m_hat_i - m_hat_i*``, (6-37)."""
    return ratio * m_i - m_i_star


@kernel
def twist_6_33_6_36(K_v: float, e_hat: np.ndarray, K_w: float, q_hat: np.ndarray) -> np.ndarray:
    """``v_c = K_v e_hat`` (6-36) and ``w_c = -K_w q_v_hat`` (6-33)."""
    out = np.empty(6)
    out[:3] = K_v * e_hat
    out[3:] = -K_w * q_hat[1:]
    return out


# the stage of a failed step_6 (out[13]), for its message
_FEATURES, _VANISHING, _ROTATION, _R_HAT, _ESTIMATE, _SCALE, _RATIO, _TWIST = range(8)


@kernel
def _failed(out: np.ndarray, status: int, stage: int, value: float) -> int:
    """``status``, the ``stage`` and a ``value`` for the message kept in ``out[13:15]``."""
    out[13], out[14] = stage, value
    return status


@kernel
def step_6(p: np.ndarray, t: float, dt: float, geo: np.ndarray, m_star: np.ndarray,
           m_v_star: np.ndarray, par: np.ndarray, state: np.ndarray, p_d: np.ndarray,
           out: np.ndarray) -> int:
    """One tick of Chapter 6 from the pixels ``p``: the N feature points, then the M
    vanishing points. ``t`` and ``dt`` play no part (regulation without estimates).

    ``geo`` (5, 3, 3): ``A_hat^-1``, then ``T_ref, C_ref`` of the desired features and of
    the desired vanishing points; ``m_star`` (N, 3), ``m_v_star`` (M, 3): their estimates
    ``m_hat*`` (6-2); ``par``: ``N, i, K_w, K_v``, the sign of (6-23), the bound of the
    twist; ``state``: the signed ``u_hat`` (zeros: its sign not chosen yet); ``p_d``: the
    desired pixels, raveled. ``out``: the twist (6), ``e_hat`` (3), ``q_hat`` (4), NaN (no
    depth estimate), ``p_d`` (2(N + M)), ``z_i / z_i*``. The state changes only when the
    tick succeeds. Returns a status; on failure ``out[13]`` holds the stage and ``out[14]``
    a value for the message (and ``out[0:6]`` the twist when it is unbounded).
    """
    n = p.shape[0]
    N, i = int(par[0]), int(par[1])
    K_w, K_v, sign, limit = par[2], par[3], int(par[4]), par[5]
    m = normalize_2_6(geo[0], p)  # (6-1), (6-2): m_hat = A_hat^-1 p
    status, M_f = homography_to_reference(m_star, geo[1], geo[2], m[:N], True)  # (6-4)
    if status != st.OK:
        return _failed(out, status, _FEATURES, 0.0)
    if not all_finite(M_f):  # points too close together for double precision
        return _failed(out, st.DEGENERATE, _FEATURES, 1.0)
    status, H_v = homography_to_reference(m_v_star, geo[3], geo[4], m[N:], True)  # (6-8)
    if status != st.OK:
        return _failed(out, status, _VANISHING, 0.0)
    if not all_finite(H_v):
        return _failed(out, st.DEGENERATE, _VANISHING, 1.0)
    status, R_hat = vanishing_rotation_6_13(H_v)  # (6-9)-(6-13)
    if status != st.OK:
        return _failed(out, status, _ROTATION, 0.0)
    big = abs_max(R_hat)
    if not big <= MATRIX_LIMIT:
        return _failed(out, st.NONFINITE, _R_HAT, big)
    status, q_hat, u = estimate_6_23(R_hat, sign, state)  # (6-22), (6-23)
    if status != st.OK:
        return _failed(out, status, _ESTIMATE, 0.0)
    status, lam = scale_6_6(M_f, R_hat)  # (6-6): lam M = R_hat + x_h n^T
    if status != st.OK:
        return _failed(out, status, _SCALE, lam)
    ratio = lam * dot(M_f[2], m_star[i])  # z_i / z_i* (6-4)
    if not ratio > 0.0:
        return _failed(out, st.NEGATIVE_DEPTH, _RATIO, ratio)
    e_hat = translation_error_6_37(ratio, m[i], m_star[i])  # (6-37)
    twist = twist_6_33_6_36(K_v, e_hat, K_w, q_hat)  # (6-36), (6-33)
    out[0:6] = twist
    if not within(twist, limit):
        return _failed(out, st.UNBOUNDED, _TWIST, 0.0)
    out[6:9], out[9:13], out[13] = e_hat, q_hat, np.nan
    out[14:14 + 2 * n] = p_d
    out[14 + 2 * n] = ratio
    state[:] = u
    return st.OK


class CalibrationErrorController(KernelController):
    """Camera-in-hand regulation under calibration error, (6-33) and (6-36). Each tick is
    one compiled :func:`step_6`.

    Parameters
    ----------
    A_hat : numpy.ndarray, shape (3, 3)
        Best-guess intrinsics (the true ``A`` is never used).
    p_star : numpy.ndarray, shape (N, 2), N >= 4
        Desired pixels of the coplanar feature points.
    p_v_star : numpy.ndarray, shape (M, 2), M >= 4
        Desired pixels of the vanishing points.
    gains : CalibrationErrorGains
    quaternion_sign : int
        +1 or -1: the sign of ``u_hat`` in (6-23), chosen at the first tick.
    feature : int
        Index ``i`` of the feature point of (6-37) (0: O1, as in Figure 6-1).

    Notes
    -----
    ``update`` receives the pixels of the N feature points followed by the M
    vanishing points (the order of the simulation loop). It returns ``twist = (v_c,
    w_c)``, ``e = e_hat`` (6-37), ``q_tilde = q_hat`` (6-22), (6-23), ``z_hat = nan`` (no
    depth estimate in this law), ``p_d`` the desired features and vanishing points, and
    the extra signal ``depth_ratio`` = z_i / z_i* (from (6-4), (6-6)).

    Raises
    ------
    CameraParameterError
        Bad ``A_hat``.
    InvalidMeasurementError, InsufficientFeaturesError, DegenerateFeaturesError
        Bad desired pixels, or a feature index out of range.
    ConfigError
        ``quaternion_sign`` not +1 or -1.
    """

    _state_names = ("estimator",)  # the kernel changes estimator.u on success
    where = "calibration-error law (6-36)"
    extra_signals = (("depth_ratio", ()),)

    def __init__(self, A_hat: np.ndarray, p_star: np.ndarray, p_v_star: np.ndarray,
                 gains: CalibrationErrorGains | None = None, quaternion_sign: int = 1,
                 feature: int = 0):
        self.A_hat = validate_intrinsics(A_hat)
        self.A_hat_inv = np.linalg.inv(self.A_hat)
        self.p_star = check_features(p_star, "desired features")
        self.N = self.p_star.shape[0]
        self.rotation = VanishingRotation(p_v_star, self.A_hat)  # (6-9)-(6-13)
        self.M = self.rotation.p_v_star.shape[0]
        self.n_rows = self.N + self.M
        self.i = as_index(feature, self.N, "feature index")
        self.gains = gains if gains is not None else CalibrationErrorGains()
        self.estimator = QuaternionEstimator(quaternion_sign)
        self.m_star = normalized_estimates(self.A_hat_inv, self.p_star)  # (6-2)
        self.features = ReferenceHomography(self.m_star, True, "desired features")
        self.p_d = np.vstack((self.p_star, self.rotation.p_v_star))
        f, v = self.features, self.rotation.reference
        self.out = np.zeros(15 + 2 * self.n_rows)
        self.kernel_args = (np.stack((self.A_hat_inv, f.T_ref, f.C_ref, v.T_ref, v.C_ref)),
                            f.x_ref, v.x_ref,
                            np.array([self.N, self.i, self.gains.K_w, self.gains.K_v,
                                      self.estimator.sign, self.limit], dtype=float),
                            self.estimator.u, self.p_d.ravel(), self.out)

    kernel = staticmethod(step_6)

    @property
    def quaternion_sign(self) -> int:
        """The sign choice of (6-23)."""
        return self.estimator.sign

    def reset(self) -> None:
        """Forget the chosen sign of ``u_hat``."""
        self.estimator.reset()

    def _explain(self, p: np.ndarray, status: int) -> None:
        """The typed error of the stage that failed, with the old messages."""
        stage, value = int(self.out[13]), float(self.out[14])
        if stage in (_FEATURES, _VANISHING):
            name = ("current features", "current vanishing points")[stage]
            st.raise_for(status, name, "the points are too close together" if value else "")
        if stage == _ROTATION:
            st.raise_for(status, "vanishing-point homography")
        if stage == _R_HAT and math.isfinite(value):
            raise InvalidMeasurementError(f"R_hat: magnitude {value:.3g} out of range "
                                          f"(> {MATRIX_LIMIT:.3g})")
        if stage in (_R_HAT, _ESTIMATE):
            raise_for_estimate(status)
        if stage == _SCALE:
            raise_for_scale(status, value)
        if stage == _RATIO:
            raise DecompositionError(f"non-positive depth ratio z_i/z_i* = {value:.3g}")
        if stage == _TWIST:
            raise twist_error(self.out[0:6].copy())


def lyapunov_6_44(q: np.ndarray, e: np.ndarray, sign: int) -> np.ndarray:
    """``V = q_v^T q_v + (1 - sign q0)^2 + e^T e``, (6-44) and its counterpart for the
    negative sign (end of Section 6.6), over a batch of true ``q`` and ``e`` (6-16)."""
    qv = q[..., 1:]
    return (qv * qv).sum(-1) + (1.0 - sign * q[..., 0]) ** 2 + (e * e).sum(-1)
