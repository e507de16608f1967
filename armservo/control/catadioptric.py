"""Adaptive visual servo tracking with a central catadioptric camera (Section 5.5).

Camera-in-hand. Inputs: the current pixels, the reference pixels ``p*``, the
recorded desired image sequence and the calibration ``(A, xi)``. Output: the
camera's body twist ``(v_c, w_c)`` in F.

Signals, all from pixels: the sphere points ``m_si`` (5-6), (5-17); ``R`` and
``alpha_i = L_i*/L_i`` from the homography on the sphere (5-16); the feature ``i``
of the translation error (5-24) in perspective coordinates ``m_e = (x_i/z_i,
y_i/z_i, ln z_i)`` (5-25), which needs ``z_i > 0``; ``beta_i = z_i*/z_i =
alpha_i (z_i*/L_i*)/(z_i/L_i)``.

Note on (5-37): the text prints ``v_c = beta_i L_v^-1 [...]``. With the open loop
(5-32), ``z_i* e_dot = -beta_i L_v v_c + ...``, the closed loop (5-39) needs
``v_c = (1/beta_i) L_v^-1 [...]`` (as ``1/alpha_i`` in (3-21)); that is what is
implemented (checked numerically in tests/test_ch5.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from armservo.control.quaternion_tracking import ServoOutput, TrackingGains
from armservo.control.spline import SmoothSignal
from armservo.errors import InvalidMeasurementError, PointsBehindCameraError
from armservo.geometry.catadioptric import (
    CatadioptricCamera,
    SphereReconstructor,
    estimate_sphere_normal,
)
from armservo.geometry.rotations import (
    error_quaternion,
    quaternion_from_rotation,
    rotation_from_quaternion,
)

__all__ = [
    "CatadioptricDesiredSample",
    "CatadioptricDesiredTrajectory",
    "CatadioptricTracker",
    "matrix_Lv",
    "matrix_Lvw",
    "select_feature",
    "build_catadioptric_tracker",
]

_MIN_Z = 1e-6  # smallest z_i/L_i accepted for the feature of (5-24)


def matrix_Lv(m1: float, m2: float) -> np.ndarray:
    """``L_v`` (and ``L_vd``) of (5-33) for ``m_e1 = x/z``, ``m_e2 = y/z``."""
    return np.array([[1.0, 0.0, -m1], [0.0, 1.0, -m2], [0.0, 0.0, 1.0]])  # (5-33)


def matrix_Lvw(m1: float, m2: float) -> np.ndarray:
    """``L_vw`` of (5-34) for ``m_e1 = x/z``, ``m_e2 = y/z``."""
    return np.array([[m1 * m2, -1.0 - m1 * m1, m2],  # (5-34)
                     [1.0 + m2 * m2, -m1 * m2, -m1],
                     [-m2, m1, 0.0]])


@dataclass
class CatadioptricDesiredSample:
    """Desired signals at one instant.

    Attributes
    ----------
    p_d : numpy.ndarray, shape (N, 2)
        Desired pixels.
    rho_d, rho_d_dot : numpy.ndarray, shape (3,)
        ``rho_d = m_dsi / beta_di = m_bar_di / z_i*`` (5-29) and its rate, the
        feedforward ``d/dt(m_dsi / beta_di)`` of (5-37).
    q_d : numpy.ndarray, shape (4,)
        Desired quaternion (5-20), continuous in sign.
    w_cd : numpy.ndarray, shape (3,)
        Desired angular velocity in F_d, from ``q_d`` and its rate, (3-14).
    """

    p_d: np.ndarray
    rho_d: np.ndarray
    rho_d_dot: np.ndarray
    q_d: np.ndarray
    w_cd: np.ndarray


class CatadioptricDesiredTrajectory:
    """Smooth desired signals fitted to a recorded catadioptric image sequence.

    Each desired image is reconstructed against ``p*`` on the sphere (5-16), giving
    ``R_d`` and ``alpha_di``; cubic splines are fitted to the desired pixels, to
    ``rho_d = m_dsi / beta_di = m_sdi / (alpha_di (z_i*/L_i*))`` and to ``q_d``.
    Their derivatives give the feedforward of (5-35) and (5-37).

    Parameters
    ----------
    times : array_like, shape (K,)
        Strictly increasing sample times, s. One sample means regulation.
    images : array_like, shape (K, N, 2)
        Desired pixels ``p_di``.
    reconstructor : SphereReconstructor
        Holds the camera and ``p*``; its normal ``n*`` must be known or decidable.
    feature : int
        Index ``i`` of the feature of (5-24); it needs ``z_di > 0`` in every image.

    Raises
    ------
    PointsBehindCameraError
        If the feature has ``z_di <= 0`` in a desired image (or ``z_i* <= 0``).
    """

    def __init__(self, times: np.ndarray, images: np.ndarray,
                 reconstructor: SphereReconstructor, feature: int = 0):
        times = np.asarray(times, dtype=float).ravel()
        images = np.asarray(images, dtype=float)
        if images.ndim != 3 or images.shape[0] != times.size or images.shape[2] != 2:
            raise InvalidMeasurementError(
                f"desired images must be (K, N, 2) with K = len(times); got {images.shape}")
        if times.size > 1 and not np.all(np.diff(times) > 0):
            raise InvalidMeasurementError("desired image times must increase strictly")
        n = images.shape[1]
        if not 0 <= feature < n:
            raise InvalidMeasurementError(f"feature index {feature} out of range 0..{n - 1}")
        i = feature
        zs_star = float(reconstructor.s_ref[i, 2])  # z_i*/L_i*
        if zs_star <= _MIN_Z:
            raise PointsBehindCameraError(f"feature {i + 1} has z_i* <= 0 in the reference view")
        self.times, self.images, self.feature, self.n_points = times, images, i, n
        K = times.size
        q = np.empty((K, 4))
        rho = np.empty((K, 3))
        for k in range(K):
            rec = reconstructor.reconstruct(images[k])
            s_di = rec.s[i]
            if s_di[2] <= _MIN_Z:
                raise PointsBehindCameraError(
                    f"feature {i + 1} has z_di <= 0 in desired image {k}: (5-24) is undefined")
            rho[k] = s_di / (rec.alpha[i] * zs_star)  # m_bar_di / z_i*
            qk = quaternion_from_rotation(rec.R)
            if k > 0 and qk @ q[k - 1] < 0.0:
                qk = -qk
            q[k] = qk
        self.q_samples, self.rho_samples = q, rho
        self._signal = SmoothSignal(
            times, np.concatenate([images[:, :, 0], images[:, :, 1], rho, q], axis=1))

    def sample(self, t: float) -> CatadioptricDesiredSample:
        """Desired signals at time ``t``, s (the spline ends extrapolate)."""
        y, yd = self._signal(t)
        n = self.n_points
        p_d = np.column_stack((y[:n], y[n:2 * n]))
        rho, rho_dot = y[2 * n:2 * n + 3].copy(), yd[2 * n:2 * n + 3].copy()
        qr, qdr = y[2 * n + 3:], yd[2 * n + 3:]
        norm = math.sqrt(float(qr @ qr))
        q_d = qr / norm
        q_dot = (qdr - q_d * float(q_d @ qdr)) / norm
        q0, q1, q2, q3 = q_d.tolist()
        d0, d1, d2, d3 = q_dot.tolist()
        # (3-14): w_cd = 2 (q0d qvd_dot - qvd q0d_dot) - 2 qvd^x qvd_dot
        w_cd = np.array((2.0 * (q0 * d1 - q1 * d0) - 2.0 * (q2 * d3 - q3 * d2),
                         2.0 * (q0 * d2 - q2 * d0) - 2.0 * (q3 * d1 - q1 * d3),
                         2.0 * (q0 * d3 - q3 * d0) - 2.0 * (q1 * d2 - q2 * d1)))
        return CatadioptricDesiredSample(p_d, rho, rho_dot, q_d, w_cd)


class CatadioptricTracker:
    """Adaptive tracking controller (5-35), (5-37) with the update law (5-38).

    Parameters
    ----------
    reconstructor : SphereReconstructor
        Built from the catadioptric calibration and ``p*``.
    desired : CatadioptricDesiredTrajectory
    gains : TrackingGains
        ``K_w`` of (5-35), ``K_v`` of (5-37), ``gamma`` of (5-38).
    z_star_hat0 : float
        Initial estimate of the unknown depth ``z_i*``, m.
    """

    def __init__(self, reconstructor: SphereReconstructor,
                 desired: CatadioptricDesiredTrajectory, gains: TrackingGains,
                 z_star_hat0: float):
        self.rec = reconstructor
        self.desired = desired
        self.gains = gains
        self.i = desired.feature
        self.camera = reconstructor.camera
        self.A = self.camera.A
        self.z_hat = float(z_star_hat0)
        self.z_hat0 = float(z_star_hat0)
        self._zs_star = float(reconstructor.s_ref[self.i, 2])  # z_i*/L_i*
        self._q = np.empty(4)
        self._qt = np.empty(4)

    def reset(self) -> None:
        """Restore the initial depth estimate and forget the decomposition history."""
        self.z_hat = self.z_hat0
        self.rec.previous_R = None

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """Extra signals logged every tick."""
        n = self.desired.n_points
        return {"beta": (), "m_e": (3,), "off_axis_deg": (n,)}

    def update(self, p: np.ndarray, t: float, dt: float) -> ServoOutput:
        """One control tick from the current pixels.

        Parameters
        ----------
        p : numpy.ndarray, shape (N, 2)
            Current pixels.
        t : float
            Time at which the desired trajectory is sampled, s.
        dt : float
            Step of the adaptive law's integration, s.

        Returns
        -------
        ServoOutput

        Raises
        ------
        PointsBehindCameraError
            If the feature of (5-24) reaches ``z_i <= 0``.
        GeometryError
            Bad pixels or no physical homography decomposition.
        """
        g = self.gains
        rec = self.rec.reconstruct(p)
        d = self.desired.sample(t)
        q = quaternion_from_rotation(rec.R, out=self._q)
        qt = error_quaternion(q, d.q_d, out=self._qt)  # (5-22)
        if qt[0] < 0.0:  # same rotation; the minimal error has q~0 >= 0
            np.negative(qt, out=qt)
        R_tilde = rotation_from_quaternion(qt)  # (5-21): R~ = R Rd^T
        kw0, kw1, kw2 = g.K_w.tolist()
        wd = (R_tilde @ d.w_cd).tolist()
        w = (-kw0 * qt[1] + wd[0], -kw1 * qt[2] + wd[1], -kw2 * qt[3] + wd[2])  # (5-35)
        i = self.i
        sx, sy, sz = rec.s[i].tolist()
        if sz <= _MIN_Z:
            raise PointsBehindCameraError(
                f"feature {i + 1} reached z_i <= 0 (z/L = {sz:.3g}): (5-24) is undefined")
        m1, m2 = sx / sz, sy / sz  # (5-25)
        beta = float(rec.alpha[i]) * self._zs_star / sz  # beta_i = z_i*/z_i
        r0, r1, r2 = d.rho_d.tolist()  # m_bar_di / z_i*
        rd0, rd1, rd2 = d.rho_d_dot.tolist()
        md1, md2 = r0 / r2, r1 / r2  # (5-26)
        beta_d = 1.0 / r2  # beta_di = z_i*/z_di
        e = (m1 - md1, m2 - md2, -math.log(beta) - math.log(r2))  # (5-24): ln(z_i/z_di)
        w0, w1, w2 = w
        # (5-34) L_vw w_c, and (5-33) L_vd d/dt(m_dsi / beta_di)
        Lw = (m1 * m2 * w0 - (1.0 + m1 * m1) * w1 + m2 * w2,
              (1.0 + m2 * m2) * w0 - m1 * m2 * w1 - m1 * w2,
              -m2 * w0 + m1 * w1)
        Ld = (rd0 - md1 * rd2, rd1 - md2 * rd2, rd2)
        W = (Lw[0] - beta_d * Ld[0], Lw[1] - beta_d * Ld[1], Lw[2] - beta_d * Ld[2])
        kv0, kv1, kv2 = g.K_v.tolist()
        zh = self.z_hat
        b0, b1, b2 = kv0 * e[0] + zh * W[0], kv1 * e[1] + zh * W[1], kv2 * e[2] + zh * W[2]
        # (5-37) with 1/beta_i (see the module docstring); L_v^-1 = [[1,0,m1],[0,1,m2],[0,0,1]]
        ib = 1.0 / beta
        v = (ib * (b0 + m1 * b2), ib * (b1 + m2 * b2), ib * b2)
        self.z_hat += g.gamma * (e[0] * W[0] + e[1] * W[1] + e[2] * W[2]) * dt  # (5-38)
        off = np.degrees(np.arccos(np.clip(rec.s[:, 2], -1.0, 1.0)))
        return ServoOutput(np.array((*v, *w)), np.array(e), qt.copy(), self.z_hat, d.p_d,
                           extra={"beta": beta, "m_e": np.array((m1, m2, math.log(sz))),
                                  "off_axis_deg": off})


def select_feature(camera: CatadioptricCamera, views: list[np.ndarray]) -> int:
    """The feature for (5-24): the one farthest inside ``z > 0`` over the given views.

    Picks ``argmax_i min_views z_i/L_i`` from the lifted pixels (measurable only).

    Raises
    ------
    PointsBehindCameraError
        If no feature has ``z > 0`` in every view.
    """
    zs = np.min([camera.lift(np.asarray(p, dtype=float))[:, 2] for p in views], axis=0)
    i = int(np.argmax(zs))
    if zs[i] <= _MIN_Z:
        raise PointsBehindCameraError("no feature stays at z > 0 in every view: (5-24) needs one")
    return i


def build_catadioptric_tracker(camera: CatadioptricCamera, p_star: np.ndarray,
                               times: np.ndarray, images: np.ndarray, p_initial: np.ndarray,
                               gains: TrackingGains, z_star_hat0: float,
                               feature: int | None = None) -> CatadioptricTracker:
    """The Section 5.5 tracker from measurable signals only.

    The normal ``n*`` is the one shared by the first current image and the desired
    images (:func:`estimate_sphere_normal`); the feature of (5-24) is chosen by
    :func:`select_feature` over ``p*``, ``p(0)`` and the desired images if not given.
    """
    images = np.asarray(images, dtype=float)
    idx = np.linspace(0, len(images) - 1, min(len(images), 12)).astype(int)
    views = [images[k] for k in idx]
    normal = estimate_sphere_normal(camera, p_star, [p_initial, *views])
    if feature is None:
        feature = select_feature(camera, [p_star, p_initial, *images])
    desired = CatadioptricDesiredTrajectory(times, images,
                                            SphereReconstructor(camera, p_star, normal), feature)
    return CatadioptricTracker(SphereReconstructor(camera, p_star, normal), desired, gains,
                               z_star_hat0)
