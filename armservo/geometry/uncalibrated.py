"""Geometry of an uncalibrated camera with vanishing points (Section 7.2, Appendix E).

Nothing here uses the intrinsic matrix ``A``: everything comes from pixels.

* ``R_bar = A R A^-1`` (7-8) from four (or more) vanishing points: the vanishing-point
  rotation of Chapter 6 on pixels (:class:`~armservo.geometry.vanishing.VanishingRotation`
  without ``A_hat``), (7-7)-(7-12).
* The measurable quaternion ``(q_bar0, q_bar_v)`` of ``R_bar``, (7-16), (7-17), with the
  sign of the eigenvector chosen so that ``q_bar_v = gamma A q_v``, ``gamma > 0`` (7-18).
* The depth ratios ``alpha_i = z_i*/z_i``, Appendix E: ``G = g33 G_n = R_bar + x_h n^T``,
  ``1/g33`` the double eigenvalue of ``R_bar^-1 G_n`` (E-1)-(E-3).
* All three of one image in one kernel, :func:`uncalibrated_measurement` (the law's tick
  and :meth:`UncalibratedReconstructor.measure`).

Convention (Section 2.1): ``R`` is the rotation of F* relative to F, a point is
``m_bar = R m_bar* + x_f``, pixels are ``p = A m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo._values import eye3, mat3_of, quat, vec4
from armservo.errors import DecompositionError, InsufficientFeaturesError, InvalidMeasurementError
from armservo.geometry.camera.intrinsics import validate_intrinsics
from armservo.geometry.checks import as_index, as_matrix3, as_pixels, as_points
from armservo.geometry.homography.estimation import check_features
from armservo.geometry.linalg3 import adjugate, cross, det3, dot, mm
from armservo.geometry.projective import (
    ReferenceHomography,
    _homogeneous,
    homogeneous,
    homography_to_reference,
)
from armservo.geometry.vanishing.quaternion import TRACE_TOL, similar_rotation_axis
from armservo.geometry.vanishing.rotation import VanishingRotation, vanishing_rotation_6_13
from armservo.geometry.vanishing.scale import double_eigenvalue

__all__ = [
    "project_directions",
    "measurable_quaternion_7_17",
    "rotation_bar_from_vanishing_points",
    "measurable_quaternion",
    "uncalibrated_homography",
    "uncalibrated_measurement",
    "UncalibratedMeasurement",
    "UncalibratedReconstructor",
    "homography_dlt",
]


def project_directions(A: np.ndarray, R: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Pixels of vanishing points: directions ``d_j`` of F* seen from F, ``p ~ A R d``
    (simulator only: it needs ``A``).

    Raises
    ------
    InvalidMeasurementError
        Malformed input; a direction maps to the line at infinity of the image or behind
        the camera.
    CameraParameterError
        Bad ``A``.
    """
    q = as_points(directions, 3, "directions") @ (validate_intrinsics(A)
                                                  @ as_matrix3(R, "rotation")).T
    if not np.all(q[:, 2] > 0.0):
        raise InvalidMeasurementError("a vanishing direction points behind the camera")
    return q[:, :2] / q[:, 2:]


@kernel
def measurable_quaternion_7_17(R_bar: np.ndarray) -> tuple[int, np.ndarray]:
    """``q_bar0 = sqrt(1 + tr R_bar) / 2``, ``q_bar_v = u_bar sqrt(3 - tr R_bar) / 2``,
    (7-16), (7-17), with the sign of (7-18).

    The sign is fixed without ``A``: for any ``y``, ``(y x R_bar y) . u_bar`` has the sign
    of ``(x x R x) . q_v = -sin(theta) |x_perp|^2 <= 0`` (``x = A^-1 y``, ``det A > 0``,
    (2-15)); the largest of the three ``e_k x R_bar e_k`` decides.
    """
    status, q0, s, u = similar_rotation_axis(R_bar)
    q = vec4(1.0, 0.0, 0.0, 0.0)
    if status != st.OK:
        return status, q
    if s == 0.0:  # R_bar = I: no rotation
        return st.OK, q
    e = eye3()
    best = 0.0
    for k in range(3):
        dk = dot(cross(e[k], R_bar[:, k]), u)
        if abs(dk) > abs(best):
            best = dk
    if best > 0.0:
        u = -u
    k = 1.0 / math.sqrt(q0 * q0 + s * s)  # unit norm despite round-off
    return st.OK, quat(q0 * k, (s * k) * u)


def rotation_bar_from_vanishing_points(p_v_star: np.ndarray, p_v: np.ndarray) -> np.ndarray:
    """``R_bar = A R A^-1`` from vanishing-point pixels, (7-7)-(7-12).

    Raises
    ------
    InsufficientFeaturesError, DegenerateFeaturesError, InvalidMeasurementError
    DecompositionError
        The result is not similar to a rotation.
    """
    p_v_star, p_v = _pair(p_v_star, p_v)
    R_bar = VanishingRotation(p_v_star)(p_v)
    _check_trace(R_bar)
    return R_bar


def _pair(p_ref, p_cur) -> tuple[np.ndarray, np.ndarray]:
    p_ref = as_pixels(p_ref, "reference points")
    p_cur = as_pixels(p_cur, "current points")
    if p_ref.shape != p_cur.shape:
        raise InvalidMeasurementError(
            f"point sets must both be (N, 2), got {p_ref.shape} and {p_cur.shape}")
    if p_ref.shape[0] < 4:
        raise InsufficientFeaturesError(f"a homography needs 4 points, got {p_ref.shape[0]}")
    return p_ref, p_cur


def _check_trace(R_bar: np.ndarray) -> None:
    tr = float(np.trace(R_bar))
    if not -1.0 - TRACE_TOL <= tr <= 3.0 + TRACE_TOL:
        raise DecompositionError(
            f"tr(R_bar) = {tr:.6g} outside [-1, 3]: the vanishing points are not related "
            "by a rotation (7-8)")


def measurable_quaternion(R_bar: np.ndarray) -> np.ndarray:
    """The measurable quaternion ``(q_bar0, q_bar_v)`` of ``R_bar``, (7-16)-(7-18).

    Raises
    ------
    InvalidMeasurementError
        Not a finite 3x3 matrix.
    DecompositionError
        ``R_bar`` not similar to a rotation.
    """
    status, q = measurable_quaternion_7_17(as_matrix3(R_bar, "R_bar"))
    st.raise_for(status, "R_bar")
    return q


@kernel
def depth_ratios_e_3(R_bar: np.ndarray, G_n: np.ndarray, p_star: np.ndarray):
    """``G = g33 G_n`` with ``1/g33`` the double eigenvalue of ``R_bar^-1 G_n`` (E-3), and
    ``alpha_i = 1 / (G p_i*)_3`` (E-2). Returns ``(status, G, alpha)``."""
    G_n = mat3_of(G_n)
    status, mu = double_eigenvalue(mm(adjugate(R_bar), G_n))  # det R_bar = 1
    alpha = np.zeros(p_star.shape[0])
    if status != st.OK:
        return status, G_n, alpha
    G = G_n / mu
    for i in range(p_star.shape[0]):
        z = G[2, 0] * p_star[i, 0] + G[2, 1] * p_star[i, 1] + G[2, 2]
        if not z > 0.0:
            return st.NEGATIVE_DEPTH, G, alpha
        alpha[i] = 1.0 / z
    return st.OK, G, alpha


@kernel
def uncalibrated_measurement(p: np.ndarray, x_ref_v: np.ndarray, T_v: np.ndarray,
                             C_v: np.ndarray, x_ref_f: np.ndarray, T_f: np.ndarray,
                             C_f: np.ndarray, p_star_f: np.ndarray):
    """``R_bar``, ``q_bar``, ``G`` and ``alpha`` of one image: N feature pixels then M
    vanishing-point pixels ``p`` (N = rows of ``x_ref_f``), against the reference rows
    ``(u*, v*, 1)`` of the vanishing points ``x_ref_v`` and of the features ``x_ref_f``
    (their parts ``T, C`` precomputed by
    :func:`~armservo.geometry.projective.reference_basis`) and the reference feature
    pixels ``p_star_f``.

    Returns ``(status, R_bar, q_bar, G, alpha)``; the status of the first step that
    fails (a homography that overflows fails in the step after it).
    """
    n = x_ref_f.shape[0]
    x = _homogeneous(p)  # rows (u, v, 1): no A
    I3, q = eye3(), vec4(0.0, 0.0, 0.0, 0.0)
    status, H = homography_to_reference(x_ref_v, T_v, C_v, x[n:], True)  # (7-7)
    if status != st.OK:
        return status, I3, q, I3, np.zeros(n)
    status, R_bar = vanishing_rotation_6_13(H)  # (7-9)-(7-12): R_bar = A R A^-1 (7-8)
    if status != st.OK:
        return status, I3, q, I3, np.zeros(n)
    status, q_bar = measurable_quaternion_7_17(R_bar)  # (7-16)-(7-18)
    if status != st.OK:
        return status, R_bar, q, I3, np.zeros(n)
    status, G_n = homography_to_reference(x_ref_f, T_f, C_f, x[:n], True)  # (E-1)
    if status != st.OK:
        return status, R_bar, q_bar, I3, np.zeros(n)
    status, G, alpha = depth_ratios_e_3(R_bar, G_n, p_star_f)  # (E-2), (E-3)
    return status, R_bar, q_bar, G, alpha


def uncalibrated_homography(p_star: np.ndarray, p: np.ndarray, R_bar: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray]:
    """The pixel homography ``G`` with its scale, and the depth ratios, Appendix E.

    Raises
    ------
    DecompositionError
        ``det R_bar != 1``, or a depth ratio that is not positive.
    DegenerateFeaturesError, InsufficientFeaturesError, InvalidMeasurementError
    """
    p_star, p = _pair(p_star, p)
    R_bar = as_matrix3(R_bar, "R_bar")
    if not abs(det3(R_bar) - 1.0) <= 1e-6:
        raise DecompositionError(f"R_bar must have det(R_bar) = 1 (7-10), got "
                                 f"{det3(R_bar):.6g}")
    G_n = ReferenceHomography(homogeneous(check_features(p_star, "reference features")))(
        homogeneous(p))
    status, G, alpha = depth_ratios_e_3(R_bar, G_n, p_star)
    st.raise_for(status, "depth ratios", "non-positive depth ratio: the features and the "
                 "vanishing points disagree" if status == st.NEGATIVE_DEPTH else "")
    return G, alpha


def homography_dlt(p_ref: np.ndarray, p_cur: np.ndarray) -> np.ndarray:
    """Projective homography ``G`` with ``p_cur ~ G p_ref``, up to scale.

    Raises
    ------
    InvalidMeasurementError, InsufficientFeaturesError, DegenerateFeaturesError
    """
    p_ref, p_cur = _pair(p_ref, p_cur)
    return ReferenceHomography(homogeneous(p_ref))(homogeneous(p_cur))


@dataclass(frozen=True)
class UncalibratedMeasurement:
    """What one image gives without calibration.

    Attributes
    ----------
    R_bar : numpy.ndarray, shape (3, 3)
        ``A R A^-1`` (7-8).
    q_bar : numpy.ndarray, shape (4,)
        Measurable quaternion (7-16), (7-17).
    G : numpy.ndarray, shape (3, 3)
        Pixel homography of the features with its scale (E-3).
    alpha : numpy.ndarray, shape (N,)
        Depth ratios ``z_i*/z_i`` (E-2).
    """

    R_bar: np.ndarray
    q_bar: np.ndarray
    G: np.ndarray
    alpha: np.ndarray


class UncalibratedReconstructor:
    """Measurements of Section 7.2 from an image of N features and M vanishing points.

    Parameters
    ----------
    p_star : numpy.ndarray, shape (N + M, 2)
        Reference (desired) image: feature pixels then vanishing-point pixels.
    n_features : int
        N (>= 4); the remaining M (>= 4) rows are vanishing points.

    Raises
    ------
    InvalidMeasurementError, InsufficientFeaturesError, DegenerateFeaturesError
        Bad reference pixels, or ``n_features`` not an integer in ``[4, N + M - 4]``.
    """

    def __init__(self, p_star: np.ndarray, n_features: int):
        p_star = as_pixels(p_star, "p_star")
        if p_star.shape[0] < 8:
            raise InsufficientFeaturesError(f"p_star needs N >= 4 features and M >= 4 "
                                            f"vanishing points, got {p_star.shape[0]} rows")
        self.n = as_index(n_features, p_star.shape[0] - 3, "n_features")
        if self.n < 4:
            raise InsufficientFeaturesError(f"n_features must be at least 4, got {self.n}")
        self.p_star_f = check_features(p_star[: self.n], "reference features")
        self.p_star = p_star
        self.rotation = VanishingRotation(p_star[self.n:])
        self.features = ReferenceHomography(homogeneous(self.p_star_f), True,
                                            "reference features")

    def measure(self, p: np.ndarray) -> UncalibratedMeasurement:
        """``R_bar``, ``q_bar`` and ``alpha_i`` of the current image (features then
        vanishing points, as the loop delivers them).

        Raises
        ------
        InvalidMeasurementError, DegenerateFeaturesError, DecompositionError
        """
        return self.measure_checked(as_pixels(p, "pixels (features then vanishing points)",
                                              rows=self.p_star.shape[0]))

    @property
    def kernel_data(self) -> tuple[np.ndarray, ...]:
        """``(x_ref_v, T_v, C_v, x_ref_f, T_f, C_f, p_star_f)`` for
        :func:`uncalibrated_measurement` (the reference parts of both homographies)."""
        v, f = self.rotation.reference, self.features
        return v.x_ref, v.T_ref, v.C_ref, f.x_ref, f.T_ref, f.C_ref, self.p_star_f

    def measure_checked(self, p: np.ndarray) -> UncalibratedMeasurement:
        """:meth:`measure` of pixels already converted (a contiguous (N + M, 2) float array
        of finite numbers): the per-tick path of the law (:func:`uncalibrated_measurement`).
        """
        status, R_bar, q_bar, G, alpha = uncalibrated_measurement(p, *self.kernel_data)
        if status != st.OK:
            self.explain(p)
            st.raise_for(status, "uncalibrated measurement")
        return UncalibratedMeasurement(R_bar, q_bar, G, alpha)

    def explain(self, p: np.ndarray) -> None:
        """Raise the typed error, with its detail, of the step of
        :func:`uncalibrated_measurement` that rejects ``p`` (checked pixels as
        :meth:`measure_checked`); nothing when every step accepts it."""
        R_bar = self.rotation.rotation(p[self.n:])  # (7-7)-(7-12)
        _check_trace(R_bar)
        status, q_bar = measurable_quaternion_7_17(R_bar)  # (7-16), (7-17)
        st.raise_for(status, "R_bar")
        G_n = self.features.homography(_homogeneous(p[: self.n]), "current features")  # (E-2)
        status, G, alpha = depth_ratios_e_3(R_bar, G_n, self.p_star_f)
        st.raise_for(status, "depth ratios", "non-positive depth ratio: the features and the "
                     "vanishing points disagree" if status == st.NEGATIVE_DEPTH else "")
