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
implemented (checked numerically in tests/scenarios/test_ch5_catadioptric.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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
from armservo.control.desired import (
    check_desired_images,
    check_reference_points,
    desired_rotation_3_14,
    fit_desired_channels,
    sample_views,
)
from armservo.errors import ConfigError, InvalidMeasurementError, PointsBehindCameraError
from armservo.geometry.camera import as_array, as_index, as_scalar
from armservo.geometry.catadioptric import (
    CatadioptricCamera,
    SphereReconstructor,
    estimate_sphere_normal,
)
from armservo.geometry.linalg3 import mv
from armservo.geometry.rotations import quaternion_2_20

__all__ = [
    "CatadioptricDesiredSample",
    "CatadioptricDesiredTrajectory",
    "CatadioptricTracker",
    "matrix_Lv",
    "matrix_Lvw",
    "interaction_5_33",
    "interaction_5_34",
    "linear_velocity_5_37",
    "select_feature",
    "build_catadioptric_tracker",
]

_MIN_Z = 1e-6  # smallest z_i/L_i accepted for the feature of (5-24)


@kernel
def interaction_5_33(m1: float, m2: float) -> np.ndarray:
    """``L_v`` (and ``L_vd``) of (5-33) for ``m_e1 = x/z``, ``m_e2 = y/z``."""
    return np.array(((1.0, 0.0, -m1), (0.0, 1.0, -m2), (0.0, 0.0, 1.0)))


@kernel
def interaction_5_34(m1: float, m2: float) -> np.ndarray:
    """``L_vw`` of (5-34) for ``m_e1 = x/z``, ``m_e2 = y/z``."""
    return np.array(((m1 * m2, -1.0 - m1 * m1, m2),
                     (1.0 + m2 * m2, -m1 * m2, -m1),
                     (-m2, m1, 0.0)))


def matrix_Lv(m1: float, m2: float) -> np.ndarray:
    """``L_v`` of (5-33)."""
    return interaction_5_33(float(m1), float(m2))


def matrix_Lvw(m1: float, m2: float) -> np.ndarray:
    """``L_vw`` of (5-34)."""
    return interaction_5_34(float(m1), float(m2))


@kernel
def linear_velocity_5_37(beta: float, m_e: np.ndarray, m_d: np.ndarray, e: np.ndarray,
                         rho_dot: np.ndarray, w_c: np.ndarray, K_v: np.ndarray,
                         z_hat: float) -> tuple[np.ndarray, np.ndarray]:
    """``v_c = (1/beta_i) L_v^-1 (K_v e + z_hat W)``, ``W = L_vw w_c - beta_di L_vd rho_d_dot``,
    (5-37) with ``1/beta_i`` (see the module docstring); ``beta_di = z_i*/z_di = 1/rho_d3``.
    Returns ``(v_c, W)``; ``W`` is also the regressor of (5-38)."""
    beta_d = 1.0 / m_d[2]
    W = mv(interaction_5_34(m_e[0], m_e[1]), w_c) \
        - beta_d * mv(interaction_5_33(m_d[0], m_d[1]), rho_dot)
    L_inv = np.array(((1.0, 0.0, m_e[0]), (0.0, 1.0, m_e[1]), (0.0, 0.0, 1.0)))  # (5-33)^-1
    return mv(L_inv, K_v * e + z_hat * W) / beta, W


@dataclass
class CatadioptricDesiredSample:
    """Desired signals at one instant: those of
    :class:`~armservo.control.desired.DesiredSample` (``q_d`` the quaternion (5-20)),
    with ``rho_d`` in place of ``p_ed``.

    Attributes
    ----------
    rho_d, rho_d_dot : numpy.ndarray, shape (3,)
        ``rho_d = m_dsi / beta_di = m_bar_di / z_i*`` (5-29) and its rate, the
        feedforward ``d/dt(m_dsi / beta_di)`` of (5-37).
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
    InvalidMeasurementError
        Malformed times or images (dtype, shape, NaN, inf, range), times not increasing,
        a feature index out of range.
    """

    def __init__(self, times: np.ndarray, images: np.ndarray,
                 reconstructor: SphereReconstructor, feature: int = 0):
        times, images = check_desired_images(times, images)
        if times.size > 1 and not np.all(np.diff(times) > 0):
            raise InvalidMeasurementError("desired image times must increase strictly")
        n = images.shape[1]
        i = as_index(feature, n, "feature index")
        zs_star = float(reconstructor.s_ref[i, 2])  # z_i*/L_i*
        if zs_star <= _MIN_Z:
            raise PointsBehindCameraError(f"feature {i + 1} has z_i* <= 0 in the reference view")
        self.times, self.images, self.feature, self.n_points = times, images, i, n
        recs = [reconstructor.reconstruct(im) for im in images]
        rho = np.empty((times.size, 3))
        for k, rec in enumerate(recs):
            s_di = rec.s[i]
            if s_di[2] <= _MIN_Z:
                raise PointsBehindCameraError(
                    f"feature {i + 1} has z_di <= 0 in desired image {k}: (5-24) is undefined")
            rho[k] = s_di / (rec.alpha[i] * zs_star)  # m_bar_di / z_i*
        # stacked channels: u (N), v (N), rho_d (3), q (4)
        self.q_samples, self._signal = fit_desired_channels(times, images, rho,
                                                            [rec.R for rec in recs])
        self.rho_samples = rho

    def sample(self, t: float) -> CatadioptricDesiredSample:
        """Desired signals at time ``t``, s: outside the recorded span the first or the last
        sample is held, with zero rates (zero feedforward).

        Raises
        ------
        InvalidMeasurementError
            ``t`` not a finite number.
        """
        y, yd = self._signal(t)
        n = self.n_points
        p_d = np.column_stack((y[:n], y[n:2 * n]))
        q_d, w_cd = desired_rotation_3_14(y[2 * n + 3:], yd[2 * n + 3:])
        return CatadioptricDesiredSample(p_d, y[2 * n:2 * n + 3], yd[2 * n:2 * n + 3], q_d,
                                         w_cd)


class CatadioptricTracker(ServoController):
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

    Raises
    ------
    ConfigError
        ``z_star_hat0`` not finite, or the reference and the desired images with
        different numbers of points.
    """

    _state_names = ("z_hat", "rec")

    def __init__(self, reconstructor: SphereReconstructor,
                 desired: CatadioptricDesiredTrajectory, gains: TrackingGains,
                 z_star_hat0: float):
        check_reference_points(reconstructor.s_ref.shape[0], desired.n_points)
        self.rec = reconstructor
        self.desired = desired
        self.gains = gains
        self.i = desired.feature
        self.camera = reconstructor.camera
        self.A = self.camera.A
        self.n_rows = desired.n_points
        self.z_hat0 = as_scalar(z_star_hat0, "z_star_hat0", error=ConfigError)
        self.z_hat = self.z_hat0
        self._zs_star = float(reconstructor.s_ref[self.i, 2])  # z_i*/L_i*

    def reset(self) -> None:
        """Restore the initial depth estimate and forget the decomposition history."""
        self.z_hat = self.z_hat0
        self.rec.reset()

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """Extra signals logged every tick."""
        n = self.desired.n_points
        return {"beta": (), "m_e": (3,), "off_axis_deg": (n,)}

    def _update(self, p: np.ndarray, t: float, dt: float) -> ServoOutput:
        # p is (N, 2) float64 and finite (ServoController.update)
        g, i = self.gains, self.i
        rec = self.rec.reconstruct(p)
        d = self.desired.sample(t)
        qt = minimal_error_quaternion(quaternion_2_20(rec.R), d.q_d)  # (5-22)
        w_c = angular_velocity_3_19(g.K_w, qt, d.w_cd)  # (5-35), R~ = R R_d^T (5-21)
        s_i = rec.s[i]
        if s_i[2] <= _MIN_Z:
            raise PointsBehindCameraError(
                f"feature {i + 1} reached z_i <= 0 (z/L = {s_i[2]:.3g}): (5-24) is undefined")
        m_e = np.array((s_i[0] / s_i[2], s_i[1] / s_i[2], math.log(s_i[2])))  # (5-25)
        beta = float(rec.alpha[i]) * self._zs_star / s_i[2]  # beta_i = z_i*/z_i
        rho = d.rho_d  # m_bar_di / z_i*
        m_d = np.array((rho[0] / rho[2], rho[1] / rho[2], rho[2]))  # (5-26); rho_3 = z_di/z_i*
        e = np.array((m_e[0] - m_d[0], m_e[1] - m_d[1],
                      -math.log(beta) - math.log(rho[2])))  # (5-24): ln(z_i/z_di)
        z_used = self.z_hat
        v_c, W = linear_velocity_5_37(beta, m_e, m_d, e, d.rho_d_dot, w_c, g.K_v,
                                      z_used)  # (5-37)
        self.z_hat = depth_update(z_used, g.gamma, e, W, dt)  # (5-38)
        off = np.degrees(np.arccos(np.clip(rec.s[:, 2], -1.0, 1.0)))
        return ServoOutput(np.concatenate((v_c, w_c)), e, qt, z_used, d.p_d,
                           extra={"beta": beta, "m_e": m_e, "off_axis_deg": off})


def select_feature(camera: CatadioptricCamera, views: list[np.ndarray]) -> int:
    """The feature for (5-24): the one farthest inside ``z > 0`` over the given views.

    Picks ``argmax_i min_views z_i/L_i`` from the lifted pixels (measurable only).

    Raises
    ------
    PointsBehindCameraError
        If no feature has ``z > 0`` in every view.
    InvalidMeasurementError
        No views, malformed pixels, or views with different numbers of points.
    """
    lifted = [camera.lift(p)[:, 2] for p in views]
    if not lifted or len({z.shape for z in lifted}) != 1 or not lifted[0].size:
        raise InvalidMeasurementError("select_feature needs views of the same points")
    zs = np.min(lifted, axis=0)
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
    images = as_array(images, "desired images", ndim=3)
    normal = estimate_sphere_normal(camera, p_star, [p_initial, *sample_views(images)])
    if feature is None:
        feature = select_feature(camera, [p_star, p_initial, *images])
    desired = CatadioptricDesiredTrajectory(times, images,
                                            SphereReconstructor(camera, p_star, normal), feature)
    return CatadioptricTracker(SphereReconstructor(camera, p_star, normal), desired, gains,
                               z_star_hat0)
