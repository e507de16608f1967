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

from armservo.control.quaternion_tracking import ServoOutput
from armservo.errors import DecompositionError, GainConditionError, InvalidMeasurementError
from armservo.geometry.camera import validate_intrinsics
from armservo.geometry.homography import check_features
from armservo.geometry.vanishing import (
    QuaternionEstimator,
    _basis4_list,
    _homography_scale_list,
    _matmul,
    _normalized_list,
    _rotation_from_homography_list,
    normalized_estimates,
    point_homography,
)

__all__ = ["CalibrationErrorGains", "CalibrationErrorController"]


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


class CalibrationErrorController:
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
    vanishing points (the order of :func:`armservo.sim.loop.tick`).
    """

    def __init__(self, A_hat: np.ndarray, p_star: np.ndarray, p_v_star: np.ndarray,
                 gains: CalibrationErrorGains | None = None, quaternion_sign: int = 1,
                 feature: int = 0):
        self.A_hat = validate_intrinsics(A_hat)
        self.A_hat_inv = np.linalg.inv(self.A_hat)
        self.p_star = check_features(p_star, "desired features")
        self.p_v_star = check_features(p_v_star, "desired vanishing points")
        self.N = self.p_star.shape[0]
        self.M = self.p_v_star.shape[0]
        if not 0 <= int(feature) < self.N:
            raise InvalidMeasurementError(f"feature index {feature} outside 0..{self.N - 1}")
        self.i = int(feature)
        self.gains = gains if gains is not None else CalibrationErrorGains()
        self.estimator = QuaternionEstimator(quaternion_sign)
        self.m_star = normalized_estimates(self.A_hat_inv, self.p_star)  # (6-2)
        self.m_v_star = normalized_estimates(self.A_hat_inv, self.p_v_star)  # (6-2)
        Ah = self.A_hat
        self._Ai = tuple(float(x) for x in (Ah[0, 2], Ah[1, 2], Ah[0, 1], Ah[0, 0], Ah[1, 1]))
        # four points: exact homography B(m) B(m*)^-1 on lists (the hot path)
        self._C = (np.linalg.inv(np.array(_basis4_list(self.m_star.tolist()))).tolist()
                   if self.N == 4 else None)
        self._Cv = (np.linalg.inv(np.array(_basis4_list(self.m_v_star.tolist()))).tolist()
                    if self.M == 4 else None)
        self._mi_star = self.m_star[self.i].tolist()
        self.p_d = np.vstack((self.p_star, self.p_v_star))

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

    def update(self, p: np.ndarray, t: float, dt: float) -> ServoOutput:
        """One control tick from the current pixels.

        Parameters
        ----------
        p : numpy.ndarray, shape (N + M, 2)
            Feature pixels followed by vanishing-point pixels.
        t, dt : float
            Unused (a static regulation law); kept for the loop's interface.

        Returns
        -------
        ServoOutput
            ``twist = (v_c, w_c)``, ``e = e_hat`` (6-37), ``q_tilde = q_hat`` (6-22),
            (6-23), ``z_hat = nan`` (no depth estimate in this law), ``p_d`` the
            desired features and vanishing points.

        Raises
        ------
        GeometryError
            Bad or degenerate pixels, or an inconsistent decomposition.
        """
        p = np.asarray(p, dtype=float)
        if p.ndim != 2 or p.shape != (self.N + self.M, 2):
            raise InvalidMeasurementError(
                f"expected {self.N} feature + {self.M} vanishing pixels (N+M, 2), got {p.shape}")
        flat = p.ravel().tolist()
        if not math.isfinite(sum(flat)):
            raise InvalidMeasurementError("pixels contain NaN or inf")
        g = self.gains
        N, M = self.N, self.M
        # (6-1) and the homographies of (6-4): exact from four points, DLT from more
        if self._C is not None:
            m = _normalized_list(self._Ai, flat, 0, N)  # (6-1)
            Mf = _matmul(_basis4_list(m), self._C)
        else:
            mf = normalized_estimates(self.A_hat_inv, check_features(p[:N], "current features"))
            Mf = point_homography(self.m_star, mf).tolist()
            m = mf.tolist()
        if self._Cv is not None:
            Hv = _matmul(_basis4_list(_normalized_list(self._Ai, flat, N, M)), self._Cv)
        else:
            mv = normalized_estimates(self.A_hat_inv,
                                      check_features(p[N:], "current vanishing points"))
            Hv = point_homography(self.m_v_star, mv).tolist()
        R_hat = _rotation_from_homography_list(Hv)  # (6-9)-(6-13)
        q0, q1, q2, q3 = self.estimator.update_list(R_hat)  # (6-22), (6-23)
        lam = _homography_scale_list(Mf, R_hat)  # (6-6): lam Mf = R_hat + x_h n^T
        mi_s = self._mi_star
        h = Mf[2]
        ratio = lam * (h[0] * mi_s[0] + h[1] * mi_s[1] + h[2] * mi_s[2])  # z_i/z_i* (6-4)
        if not ratio > 0.0:
            raise DecompositionError(f"non-positive depth ratio z_i/z_i* = {ratio:.3g}")
        mi = m[self.i]
        e1, e2, e3 = ratio * mi[0] - mi_s[0], ratio * mi[1] - mi_s[1], ratio - mi_s[2]  # (6-37)
        kv, kw = g.K_v, g.K_w
        twist = np.array((kv * e1, kv * e2, kv * e3,  # (6-36)
                          -kw * q1, -kw * q2, -kw * q3))  # (6-33)
        return ServoOutput(twist, np.array((e1, e2, e3)), np.array((q0, q1, q2, q3)),
                           math.nan, self.p_d, extra={"depth_ratio": ratio})
