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

from armservo import status as st
from armservo._jit import kernel
from armservo._values import mat3, vec3, vec3_of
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
from armservo.control.desired import (
    check_desired_images,
    check_reference_points,
    desired_rotation_3_14,
    fit_desired_channels,
    sample_views,
)
from armservo.control.spline import sample_cubic
from armservo.errors import ConfigError, InvalidMeasurementError, PointsBehindCameraError
from armservo.geometry.camera import as_array, as_index, as_scalar
from armservo.geometry.catadioptric import (
    CatadioptricCamera,
    SphereReconstructor,
    estimate_sphere_normal,
    lift_5_6,
)
from armservo.geometry.catadioptric.reconstruction import reconstruct_5_16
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
    "desired_5_29",
    "feature_5_25",
    "step_5",
    "select_feature",
    "build_catadioptric_tracker",
]

_MIN_Z = 1e-6  # smallest z_i/L_i accepted for the feature of (5-24)


@kernel
def interaction_5_33(m1: float, m2: float) -> np.ndarray:
    """``L_v`` (and ``L_vd``) of (5-33) for ``m_e1 = x/z``, ``m_e2 = y/z``."""
    return mat3(vec3(1.0, 0.0, -m1), vec3(0.0, 1.0, -m2), vec3(0.0, 0.0, 1.0))


@kernel
def interaction_5_34(m1: float, m2: float) -> np.ndarray:
    """``L_vw`` of (5-34) for ``m_e1 = x/z``, ``m_e2 = y/z``."""
    return mat3(vec3(m1 * m2, -1.0 - m1 * m1, m2),
                vec3(1.0 + m2 * m2, -m1 * m2, -m1),
                vec3(-m2, m1, 0.0))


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
    L_inv = mat3(vec3(1.0, 0.0, m_e[0]), vec3(0.0, 1.0, m_e[1]), vec3(0.0, 0.0, 1.0))  # (5-33)^-1
    return mv(L_inv, K_v * e + z_hat * W) / beta, W


@kernel
def feature_5_25(s_i: np.ndarray, alpha_i: float, zs_star: float, rho_d: np.ndarray):
    """The feature of (5-24) from its sphere point ``m_si`` (``z_i/L_i > 0``): ``m_e``
    (5-25), ``beta_i = z_i*/z_i = alpha_i (z_i*/L_i*)/(z_i/L_i)``, ``m_d`` (5-26) of
    ``rho_d = m_bar_di / z_i*`` (``rho_d3 = z_di/z_i*``) and ``e = m_e - m_d`` (5-24)
    with ``e_3 = ln(z_i/z_di)``. Returns ``(m_e, beta, m_d, e)``."""
    m_e = vec3(s_i[0] / s_i[2], s_i[1] / s_i[2], math.log(s_i[2]))  # (5-25)
    beta = alpha_i * zs_star / s_i[2]  # beta_i = z_i*/z_i
    m_d = vec3(rho_d[0] / rho_d[2], rho_d[1] / rho_d[2], rho_d[2])  # (5-26)
    e = vec3(m_e[0] - m_d[0], m_e[1] - m_d[1],
             -math.log(beta) - math.log(rho_d[2]))  # (5-24): ln(z_i/z_di)
    return m_e, beta, m_d, e


@kernel
def desired_5_29(times: np.ndarray, coef: np.ndarray, h: float, t: float, n: int):
    """The desired signals at ``t`` from the fitted channels ``u (n), v (n), rho_d (3),
    q (4)``: ``p_d`` (n, 2), ``rho_d = m_bar_di / z_i*`` (5-29) and its rate, ``q_d``
    and ``w_cd`` (3-14)."""
    y, yd = sample_cubic(times, coef, h, t)
    p_d = np.empty((n, 2))
    p_d[:, 0], p_d[:, 1] = y[:n], y[n:2 * n]
    q_d, w_cd = desired_rotation_3_14(y[2 * n + 3:], yd[2 * n + 3:])
    return p_d, vec3_of(y[2 * n:]), vec3_of(yd[2 * n:]), q_d, w_cd


@kernel
def step_5(p: np.ndarray, t: float, dt: float, geo: np.ndarray, s_ref: np.ndarray,
           times: np.ndarray, coef: np.ndarray, par: np.ndarray, state: np.ndarray,
           out: np.ndarray) -> int:
    """One tick of Section 5.5 from the pixels ``p``: the lifting (5-6), the
    reconstruction on the sphere (5-16), the desired signals (5-29), the error
    quaternion (5-22), (5-35), the feature (5-24)-(5-26), (5-37) and (5-38).

    ``geo`` (4, 3, 3): ``A^-1``, the reference homography data ``T_ref, C_ref``, the
    previous ``R``; ``par``: ``h, gamma, i, K_w (3), K_v (3), xi, z_i*/L_i*``, the bound of
    the twist and the estimate; ``state``: ``z_hat``, whether a previous ``R`` exists,
    whether ``n*`` is known, ``n*`` (3). ``out``: the twist ``(v_c, w_c)`` (6), ``e`` (3),
    ``q~`` (4), the ``z_hat`` used (1), ``p_d`` (2N), ``beta_i`` (1), ``m_e`` (3), the
    angles off axis (N, deg). The state changes only when the tick succeeds. Returns a
    status: ``BEHIND`` when the feature has ``z_i/L_i <= _MIN_Z``; ``UNBOUNDED`` when the
    twist (``out[13] = 0``, the twist in ``out[0:6]``) or ``z_hat`` (1) would be NaN, inf
    or beyond the bound.
    """
    n = p.shape[0]
    status, s = lift_5_6(geo[0], par[9], p)  # (5-17), (5-6)
    if status != st.OK:
        return status
    status, R, _, n_rec, alpha, _ = reconstruct_5_16(
        s, s_ref, geo[1], geo[2], state[3:6], state[2] > 0.0, geo[3], state[1] > 0.0,
        True)  # (5-16)
    if status != st.OK:
        return status
    h, gamma, i = par[0], par[1], int(par[2])
    K_w, K_v, zs_star, limit = par[3:6], par[6:9], par[10], par[11]
    p_d, rho_d, rho_d_dot, q_d, w_cd = desired_5_29(times, coef, h, t, n)  # (5-29)
    qt = minimal_error_quaternion(quaternion_2_20(R), q_d)  # (5-22)
    w_c = angular_velocity_3_19(K_w, qt, w_cd)  # (5-35), R~ = R R_d^T (5-21)
    if not s[i, 2] > _MIN_Z:
        return st.BEHIND
    m_e, beta, m_d, e = feature_5_25(s[i], alpha[i], zs_star, rho_d)  # (5-24)-(5-26)
    z_hat = state[0]
    v_c, W = linear_velocity_5_37(beta, m_e, m_d, e, rho_d_dot, w_c, K_v, z_hat)  # (5-37)
    z_next = depth_update(z_hat, gamma, e, W, dt)  # (5-38)
    if not bound_output(out, v_c, w_c, z_next, limit):
        return st.UNBOUNDED
    out[6:9], out[9:13], out[13] = e, qt, z_hat
    out[14:14 + 2 * n] = p_d.ravel()
    j = 14 + 2 * n
    out[j] = beta
    out[j + 1:j + 4] = m_e
    for k in range(n):  # the angle of each ray off the optical axis
        out[j + 4 + k] = math.degrees(math.acos(min(max(s[k, 2], -1.0), 1.0)))
    state[0], state[1] = z_next, 1.0
    # accepted: learn the normal (a unit vector, NaN when unobservable)
    if state[2] == 0.0 and not math.isnan(n_rec[0] + n_rec[1] + n_rec[2]):
        state[2], state[3:6] = 1.0, n_rec
    geo[3] = R
    return st.OK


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
        t = as_scalar(t, "time t")
        sig = self._signal
        return CatadioptricDesiredSample(*desired_5_29(sig.times, sig.coef, sig.h, t,
                                                       self.n_points))


class CatadioptricTracker(DepthEstimate, KernelController):
    """Adaptive tracking controller (5-35), (5-37) with the update law (5-38). Each tick is
    one compiled :func:`step_5`.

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

    _state_names = ("state", "geo", "rec")  # the kernel changes state and geo[3] on success
    _estimate_names = ("state",)
    where = "tracker (5-37)"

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
        self.n_rows = n = desired.n_points
        self.z_hat0 = as_scalar(z_star_hat0, "z_star_hat0", error=ConfigError)
        self._zs_star = float(reconstructor.s_ref[self.i, 2])  # z_i*/L_i*
        self.extra_signals = (("beta", ()), ("m_e", (3,)), ("off_axis_deg", (n,)))
        s_ref, T_ref, C_ref = reconstructor.kernel_data
        self.geo = np.stack((self.camera.A_inv, T_ref, C_ref, np.eye(3)))
        self.state = np.zeros(6)
        self._initial_state()
        self.out = np.zeros(18 + 3 * n)
        sig = desired._signal
        self.kernel_args = (self.geo, s_ref, sig.times, sig.coef,
                            np.concatenate(([sig.h, gains.gamma, self.i], gains.K_w, gains.K_v,
                                            [self.camera.xi, self._zs_star, self.limit])),
                            self.state, self.out)

    kernel = staticmethod(step_5)

    def _initial_state(self) -> None:
        normal = self.rec.normal
        self.state[:] = (self.z_hat0, 0.0, float(normal is not None),
                         *(np.zeros(3) if normal is None else normal))

    def reset(self) -> None:
        """Restore the initial depth estimate and forget the decomposition history."""
        self.rec.reset()
        self._initial_state()

    def _explain(self, p: np.ndarray, status: int) -> None:
        """An unbounded twist or estimate by its name, the feature behind by its depth; the
        other failures by the reconstruction, given the kernel's priors (``rec`` is
        restored)."""
        if status == st.UNBOUNDED:
            if int(self.out[13]) == 0:
                raise twist_error(self.out[0:6].copy())
            raise estimate_error("z_hat", self.limit)
        if status == st.BEHIND:
            z = float(self.camera.lift(p)[self.i, 2])
            raise PointsBehindCameraError(
                f"feature {self.i + 1} reached z_i <= 0 (z/L = {z:.3g}): (5-24) is undefined")
        self.rec.previous_R = self.geo[3].copy() if self.state[1] > 0.0 else None
        self.rec.normal = self.state[3:6].copy() if self.state[2] > 0.0 else None
        self.rec.reconstruct(p)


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
                               feature: int | None = None, views=(),
                               normal: np.ndarray | None = None) -> CatadioptricTracker:
    """The Section 5.5 tracker from measurable signals only.

    The normal ``n*`` is ``normal`` when the plane's is known, else the one shared by the
    first current image, the other ``views`` and the desired images
    (:func:`estimate_sphere_normal`); the feature of (5-24) is chosen by
    :func:`select_feature` over ``p*``, ``p(0)`` and the desired images if not given.
    """
    images = as_array(images, "desired images", ndim=3)
    if normal is None:
        normal = estimate_sphere_normal(camera, p_star,
                                        [p_initial, *views, *sample_views(images)])
    if feature is None:
        feature = select_feature(camera, [p_star, p_initial, *images])
    desired = CatadioptricDesiredTrajectory(times, images,
                                            SphereReconstructor(camera, p_star, normal), feature)
    return CatadioptricTracker(SphereReconstructor(camera, p_star, normal), desired, gains,
                               z_star_hat0)
