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

from armservo._jit import kernel
from armservo.control.base import ServoController, ServoOutput
from armservo.errors import DecompositionError, GainConditionError
from armservo.geometry.camera import validate_intrinsics
from armservo.geometry.checks import as_index
from armservo.geometry.homography import check_features
from armservo.geometry.linalg3 import dot
from armservo.geometry.projective import ReferenceHomography
from armservo.geometry.vanishing.quaternion import QuaternionEstimator
from armservo.geometry.vanishing.rotation import (
    VanishingRotation,
    _normalized_estimates,
    normalized_estimates,
)
from armservo.geometry.vanishing.scale import _homography_scale

__all__ = ["CalibrationErrorGains", "CalibrationErrorController", "translation_error_6_37",
           "twist_6_33_6_36"]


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


class CalibrationErrorController(ServoController):
    """Camera-in-hand regulation under calibration error, (6-33) and (6-36).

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
    vanishing points (the order of the simulation loop).

    Raises
    ------
    CameraParameterError
        Bad ``A_hat``.
    InvalidMeasurementError, InsufficientFeaturesError, DegenerateFeaturesError
        Bad desired pixels, or a feature index out of range.
    ConfigError
        ``quaternion_sign`` not +1 or -1.
    """

    _state_names = ("estimator",)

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

    @property
    def quaternion_sign(self) -> int:
        """The sign choice of (6-23)."""
        return self.estimator.sign

    def reset(self) -> None:
        """Forget the chosen sign of ``u_hat``."""
        self.estimator.reset()

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """Extra logged signal: ``depth_ratio`` = z_i / z_i* (from (6-4), (6-6))."""
        return {"depth_ratio": ()}

    def _update(self, p: np.ndarray, t: float, dt: float) -> ServoOutput:
        """``twist = (v_c, w_c)``, ``e = e_hat`` (6-37), ``q_tilde = q_hat`` (6-22), (6-23),
        ``z_hat = nan`` (no depth estimate in this law), ``p_d`` the desired features and
        vanishing points. ``p`` is (N + M, 2) float64 and finite (ServoController.update)."""
        N, i, g = self.N, self.i, self.gains
        m = _normalized_estimates(self.A_hat_inv, p[:N])  # (6-1); p is checked
        M_f = self.features.homography(m, "current features")  # (6-4), any scale
        R_hat = self.rotation.rotation(p[N:])  # (6-9)-(6-13)
        q_hat = self.estimator.update(R_hat)  # (6-22), (6-23)
        lam = _homography_scale(M_f, R_hat)  # (6-6): lam M = R_hat + x_h n^T
        ratio = lam * dot(M_f[2], self.m_star[i])  # z_i / z_i* (6-4)
        if not ratio > 0.0:
            raise DecompositionError(f"non-positive depth ratio z_i/z_i* = {ratio:.3g}")
        e_hat = translation_error_6_37(ratio, m[i], self.m_star[i])  # (6-37)
        twist = twist_6_33_6_36(g.K_v, e_hat, g.K_w, q_hat)  # (6-36), (6-33)
        return ServoOutput(twist, e_hat, q_hat, math.nan, self.p_d,
                           extra={"depth_ratio": ratio})


def lyapunov_6_44(q: np.ndarray, e: np.ndarray, sign: int) -> np.ndarray:
    """``V = q_v^T q_v + (1 - sign q0)^2 + e^T e``, (6-44) and its counterpart for the
    negative sign (end of Section 6.6), over a batch of true ``q`` and ``e`` (6-16)."""
    qv = q[..., 1:]
    return (qv * qv).sum(-1) + (1.0 - sign * q[..., 0]) ** 2 + (e * e).sum(-1)
