"""Desired trajectory from a sequence of desired images (Remark 3 of Section 3.3.1).

The desired images are pixel coordinates sampled at a camera rate. They are
reconstructed against the reference image ``p*`` (Section 2.2), giving ``R_d(t)`` and
``alpha_di(t)``; smooth cubic splines are then fitted to ``u_di, v_di, -ln(alpha_di)``
and to the quaternion ``q_d(t)``, whose derivatives give the feedforward terms
``p_ed_dot`` (3-21) and ``w_cd`` (3-14). Nothing is read from a simulator.

The checks and the fit of a desired sequence (:func:`check_desired_images`,
:func:`fit_desired_channels`) are shared with Chapter 5's catadioptric trajectory.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from armservo._jit import kernel
from armservo._values import vec3, vec4_of
from armservo.control.spline import SmoothSignal, sample_cubic
from armservo.errors import ConfigError, InvalidMeasurementError
from armservo.geometry.camera import as_array, as_index, as_scalar
from armservo.geometry.homography import (
    EuclideanReconstructor,
    check_features,
    estimate_reference_normal,
)
from armservo.geometry.rotations import angular_velocity_3_14, quaternion_from_rotation

__all__ = ["DesiredSample", "DesiredImageTrajectory", "desired_from_images",
           "continuous_quaternions", "check_desired_images", "fit_desired_channels",
           "check_reference_points", "desired_rotation_3_14", "desired_3_7", "sample_views"]


def sample_views(images: np.ndarray, k: int = 12) -> list[np.ndarray]:
    """``k`` images spread over a desired sequence (views for the normal estimate)."""
    idx = np.linspace(0, len(images) - 1, min(len(images), k)).astype(int)
    return [images[j] for j in idx]


@dataclass
class DesiredSample:
    """Desired signals at one instant.

    Attributes
    ----------
    p_d : numpy.ndarray, shape (N, 2)
        Desired pixels.
    p_ed, p_ed_dot : numpy.ndarray, shape (3,)
        ``[u_di, v_di, -ln(alpha_di)]`` (3-7) of the controlled feature, and its rate.
    q_d : numpy.ndarray, shape (4,)
        Desired quaternion (continuous in sign along the trajectory).
    w_cd : numpy.ndarray, shape (3,)
        Desired angular velocity, expressed in F_d, (3-14).
    """

    p_d: np.ndarray
    p_ed: np.ndarray
    p_ed_dot: np.ndarray
    q_d: np.ndarray
    w_cd: np.ndarray


def continuous_quaternions(rotations) -> np.ndarray:
    """The quaternions (2-20) of a sequence of rotations, signs chosen continuous."""
    q = np.array([quaternion_from_rotation(R) for R in rotations])
    for k in range(1, len(q)):
        if q[k] @ q[k - 1] < 0.0:
            q[k] = -q[k]
    return q


def check_desired_images(times: np.ndarray, images: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
    """The sample times (K,) and the desired pixels (K, N, 2) of a desired sequence.

    Raises
    ------
    InvalidMeasurementError
        Malformed times or images (dtype, shape, NaN, inf, range), or no image.
    """
    times = as_array(times, "desired image times").ravel()
    images = as_array(images, "desired images")
    if images.ndim != 3 or images.shape[0] != times.size or images.shape[2] != 2 \
            or not times.size:
        raise InvalidMeasurementError(
            f"desired images must be (K, N, 2) with K = len(times) > 0; got {images.shape}")
    return times, images


def fit_desired_channels(times: np.ndarray, images: np.ndarray, channels: np.ndarray,
                         rotations) -> tuple[np.ndarray, SmoothSignal]:
    """The continuous quaternions of ``rotations`` and the splines fitted to the stacked
    channels ``u (N), v (N), channels (C), q (4)`` of a desired sequence.

    Parameters
    ----------
    times : numpy.ndarray, shape (K,)
    images : numpy.ndarray, shape (K, N, 2)
    channels : numpy.ndarray, shape (K, C)
        The law's own channels (``-ln alpha_di`` in Chapter 3, ``rho_d`` in Chapter 5).
    rotations : sequence of numpy.ndarray, shape (3, 3)
        The K desired rotations, each taken to its quaternion (2-20).

    Raises
    ------
    InvalidMeasurementError
        Times not increasing strictly (:class:`SmoothSignal`).
    """
    q = continuous_quaternions(rotations)
    return q, SmoothSignal(times, np.concatenate(
        [images[:, :, 0], images[:, :, 1], channels, q], axis=1))


def check_reference_points(n_reference: int, n_desired: int) -> None:
    """A tracker's reference image and its desired images must hold the same points.

    Raises
    ------
    ConfigError
        ``n_reference != n_desired``.
    """
    if n_reference != n_desired:
        raise ConfigError(f"the reference has {n_reference} points, the "
                          f"desired images {n_desired}")


@kernel
def desired_rotation_3_14(q: np.ndarray, q_rate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``q_d`` and ``w_cd`` from a fitted quaternion channel and its rate.

    The fit is normalized, its rate projected on the tangent space of the unit sphere,
    then (3-14): ``w_cd = 2 (q0d qvd_dot - qvd q0d_dot) - 2 qvd^x qvd_dot``.
    """
    q, q_rate = vec4_of(q), vec4_of(q_rate)
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    q_d = q / n
    q_dot = (q_rate - q_d * (q_d[0] * q_rate[0] + q_d[1] * q_rate[1] + q_d[2] * q_rate[2]
                             + q_d[3] * q_rate[3])) / n
    return q_d, angular_velocity_3_14(q_d, q_dot)


@kernel
def desired_3_7(times: np.ndarray, coef: np.ndarray, h: float, t: float, n: int, i: int):
    """The desired signals at ``t`` from the fitted channels ``u (n), v (n), -ln alpha_i,
    q (4)``: ``p_d`` (n, 2), ``p_ed = [u_di, v_di, -ln alpha_di]`` (3-7) and its rate, and
    ``q_d``, ``w_cd`` (3-14)."""
    y, yd = sample_cubic(times, coef, h, t)
    p_d = np.empty((n, 2))
    p_d[:, 0], p_d[:, 1] = y[:n], y[n:2 * n]
    p_ed = vec3(y[i], y[n + i], y[2 * n])
    p_ed_dot = vec3(yd[i], yd[n + i], yd[2 * n])
    q_d, w_cd = desired_rotation_3_14(y[2 * n + 1:], yd[2 * n + 1:])
    return p_d, p_ed, p_ed_dot, q_d, w_cd


class DesiredImageTrajectory:
    """Smooth desired signals fitted to a recorded desired image sequence.

    Parameters
    ----------
    times : array_like, shape (K,)
        Strictly increasing sample times, s. One sample means regulation.
    images : array_like, shape (K, N, 2)
        Desired pixels ``p_di`` at those times.
    reconstructor : EuclideanReconstructor
        Holds ``A`` (or its best guess) and the reference pixels ``p*``; its normal
        ``n*`` must already be known or be decidable from the sequence.
    feature : int
        Index ``i`` of the feature used in the translation error (3-7).
    rotation_map : callable, optional
        Maps each reconstructed rotation before its quaternion is taken (camera-to-hand
        uses ``R_bar_d -> R_d^T R*``, Section 3.4.1).

    Strictly outside ``[times[0], times[-1]]`` the first or the last sample is held with
    zero rates: zero feedforward (:meth:`sample`). At the knots, the first included, the
    feedforward is the spline's rate.

    Raises
    ------
    InvalidMeasurementError
        Malformed times or images (dtype, shape, NaN, inf, range), times not increasing,
        a feature index out of range.
    GeometryError
        A desired image that cannot be reconstructed against ``p*``.
    """

    def __init__(self, times: np.ndarray, images: np.ndarray,
                 reconstructor: EuclideanReconstructor, feature: int = 0,
                 rotation_map=None):
        times, images = check_desired_images(times, images)
        n = images.shape[1]
        feature = as_index(feature, n, "feature index")
        self.times, self.images, self.feature, self.n_points = times, images, feature, n
        recs = [reconstructor.reconstruct(check_features(im, f"desired image {k}"))
                for k, im in enumerate(images)]
        self.R_d = np.array([r.R for r in recs])
        self.alpha_d = np.array([r.alpha for r in recs])
        rot = (lambda R: R) if rotation_map is None else rotation_map
        lna = -np.log(self.alpha_d[:, feature])
        # stacked channels: u (N), v (N), -ln alpha_i (1), q (4)
        self.q_samples, self._signal = fit_desired_channels(
            times, images, lna[:, None], [rot(R) for R in self.R_d])

    @property
    def duration(self) -> float:
        """Time span covered by the desired images, s."""
        return float(self.times[-1] - self.times[0])

    def sample(self, t: float) -> DesiredSample:
        """Desired signals at time ``t``, s.

        Before the first sample time the first sample is held, after the last the last
        one: ``p_ed_dot = 0`` and ``w_cd = 0`` there (no feedforward), never an
        extrapolation of the cubic.

        Raises
        ------
        InvalidMeasurementError
            ``t`` not a finite number.
        """
        t = as_scalar(t, "time t")
        sig = self._signal
        return DesiredSample(*desired_3_7(sig.times, sig.coef, sig.h, t, self.n_points,
                                          self.feature))


def desired_from_images(A: np.ndarray, p_star: np.ndarray, times: np.ndarray,
                        images: np.ndarray, p0: np.ndarray, views=(), feature: int = 0,
                        normal: np.ndarray | None = None
                        ) -> tuple[EuclideanReconstructor, DesiredImageTrajectory]:
    """The reconstructor against ``p*`` and the fitted desired trajectory, from measurable
    signals only: the normal ``n*`` is the one shared by the first image ``p0``, the
    desired images and the other taught ``views`` (``estimate_reference_normal``), or
    ``normal`` when the target plane's is known (a unit 3-vector in the reference frame).

    Raises
    ------
    GeometryError, InvalidMeasurementError
        See :func:`~armservo.geometry.homography.estimate_reference_normal` and
        :class:`DesiredImageTrajectory`.
    """
    if normal is None:
        normal = estimate_reference_normal(A, p_star, [p0, *sample_views(images), *views])
    rec = EuclideanReconstructor(A, p_star, normal)
    return rec, DesiredImageTrajectory(times, images, EuclideanReconstructor(A, p_star, normal),
                                       feature)
