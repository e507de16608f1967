"""Desired trajectory from a sequence of desired images (Remark 3 of Section 3.3.1).

The desired images are pixel coordinates sampled at a camera rate. They are
reconstructed against the reference image ``p*`` (Section 2.2), giving ``R_d(t)`` and
``alpha_di(t)``; smooth cubic splines are then fitted to ``u_di, v_di, -ln(alpha_di)``
and to the quaternion ``q_d(t)``, whose derivatives give the feedforward terms
``p_ed_dot`` (3-21) and ``w_cd`` (3-14). Nothing is read from a simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from armservo.control.spline import SmoothSignal
from armservo.errors import InvalidMeasurementError
from armservo.geometry.homography import EuclideanReconstructor, check_features
from armservo.geometry.rotations import quaternion_from_rotation

__all__ = ["DesiredSample", "DesiredImageTrajectory"]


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
    """

    def __init__(self, times: np.ndarray, images: np.ndarray,
                 reconstructor: EuclideanReconstructor, feature: int = 0,
                 rotation_map=None):
        times = np.asarray(times, dtype=float).ravel()
        images = np.asarray(images, dtype=float)
        if images.ndim != 3 or images.shape[0] != times.size or images.shape[2] != 2:
            raise InvalidMeasurementError(
                f"desired images must be (K, N, 2) with K = len(times); got {images.shape}"
            )
        if times.size > 1 and not np.all(np.diff(times) > 0):
            raise InvalidMeasurementError("desired image times must increase strictly")
        n = images.shape[1]
        if not 0 <= feature < n:
            raise InvalidMeasurementError(f"feature index {feature} out of range 0..{n - 1}")
        self.times = times
        self.images = images
        self.feature = feature
        self.n_points = n
        K = times.size
        q = np.empty((K, 4))
        lna = np.empty(K)
        self.R_d = np.empty((K, 3, 3))
        self.alpha_d = np.empty((K, n))
        for k in range(K):
            rec = reconstructor.reconstruct(check_features(images[k], f"desired image {k}"))
            self.R_d[k] = rec.R
            self.alpha_d[k] = rec.alpha
            qk = quaternion_from_rotation(rec.R if rotation_map is None else rotation_map(rec.R))
            if k > 0 and qk @ q[k - 1] < 0.0:  # keep q_d continuous in sign
                qk = -qk
            q[k] = qk
            lna[k] = -math.log(rec.alpha[feature])
        self.q_samples = q
        # stacked channels: u (N), v (N), -ln alpha_i (1), q (4)
        self._signal = SmoothSignal(times, np.concatenate(
            [images[:, :, 0], images[:, :, 1], lna[:, None], q], axis=1))

    @property
    def duration(self) -> float:
        """Time span covered by the desired images, s."""
        return float(self.times[-1] - self.times[0])

    def sample(self, t: float) -> DesiredSample:
        """Desired signals at time ``t`` (clamped to the recorded span for the spline ends).

        Parameters
        ----------
        t : float
            Time, s.
        """
        y, yd = self._signal(t)
        n, i = self.n_points, self.feature
        p_d = np.column_stack((y[:n], y[n:2 * n]))
        yl, ydl = y.tolist(), yd.tolist()
        p_ed = np.array((yl[i], yl[n + i], yl[2 * n]))
        p_ed_dot = np.array((ydl[i], ydl[n + i], ydl[2 * n]))
        # normalize the fitted quaternion and project its rate on the tangent space
        q0, q1, q2, q3 = yl[2 * n + 1:]
        r0, r1, r2, r3 = ydl[2 * n + 1:]
        inv = 1.0 / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
        q0, q1, q2, q3 = q0 * inv, q1 * inv, q2 * inv, q3 * inv
        c = q0 * r0 + q1 * r1 + q2 * r2 + q3 * r3
        d0, d1, d2, d3 = (r0 - q0 * c) * inv, (r1 - q1 * c) * inv, (r2 - q2 * c) * inv, \
            (r3 - q3 * c) * inv
        # (3-14): w_cd = 2 (q0d qvd_dot - qvd q0d_dot) - 2 qvd^x qvd_dot
        w_cd = np.array((
            2.0 * (q0 * d1 - q1 * d0) - 2.0 * (q2 * d3 - q3 * d2),
            2.0 * (q0 * d2 - q2 * d0) - 2.0 * (q3 * d1 - q1 * d3),
            2.0 * (q0 * d3 - q3 * d0) - 2.0 * (q1 * d2 - q2 * d1),
        ))
        return DesiredSample(p_d, p_ed, p_ed_dot, np.array((q0, q1, q2, q3)), w_cd)
