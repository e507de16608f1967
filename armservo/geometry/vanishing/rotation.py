"""The rotation that vanishing points give (Chapters 6 and 7).

A direction ``d`` seen by a camera of rotation ``R`` projects to ``p_v ~ A R d``; for four
(or more) vanishing points ``d* = inf``, so their homography is the rotation itself,
``H = R`` (6-8), seen through the intrinsics: ``R_hat = A~ R A~^-1``, ``A~ = A_hat^-1 A``
(6-9) with a best guess ``A_hat``; ``R_bar = A R A^-1`` (7-8) on pixels. The scale is
fixed by ``det = 1``, (6-10)-(6-13) and (7-9)-(7-12).
"""

from __future__ import annotations

import math

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo._values import mat3_of
from armservo.errors import InvalidMeasurementError, PointsBehindCameraError
from armservo.geometry.camera.intrinsics import validate_intrinsics
from armservo.geometry.checks import as_matrix3, as_pixels, as_points, as_scalar
from armservo.geometry.homography.estimation import check_features
from armservo.geometry.linalg3 import abs_max, all_finite, det3
from armservo.geometry.projective import ReferenceHomography, homogeneous
from armservo.geometry.projective import _normalized_coordinates as _normalized_estimates

__all__ = ["vanishing_pixels", "normalized_estimates", "vanishing_rotation_6_13",
           "rotation_from_homography", "VanishingRotation", "estimated_rotation",
           "calibration_error_matrix"]


def vanishing_pixels(A: np.ndarray, R: np.ndarray, directions: np.ndarray,
                     min_z: float = 1e-9) -> np.ndarray:
    """Pixels of points at infinity: ``p_v = A (R d) / (R d)_z`` (simulator only).

    Raises
    ------
    InvalidMeasurementError
        Wrong shape, NaN or inf, or a zero direction.
    PointsBehindCameraError
        A direction points away from the image plane.
    """
    A = validate_intrinsics(A)
    d = as_points(directions, 3, "directions")
    min_z = as_scalar(min_z, "min_z")
    norms = np.linalg.norm(d, axis=1)
    if np.any(norms <= 0.0):
        raise InvalidMeasurementError("a vanishing direction has zero length")
    dc = d @ as_matrix3(R, "rotation").T
    if not np.all(dc[:, 2] > min_z * norms):
        bad = np.flatnonzero(~(dc[:, 2] > min_z * norms))
        raise PointsBehindCameraError(
            f"vanishing direction(s) {(bad + 1).tolist()} do not point in front of the camera")
    return ((dc / dc[:, 2:3]) @ A.T)[:, :2]


def normalized_estimates(A_hat_inv: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Estimated normalized coordinates ``m_hat = A_hat^-1 p``, (6-1), (6-2), shape (N, 3).

    Raises
    ------
    InvalidMeasurementError
        Malformed ``A_hat_inv`` or pixels (:func:`~armservo.geometry.checks.as_pixels`), or
        a pixel that ``A_hat_inv`` maps to infinity.
    """
    m = homogeneous(p) @ as_matrix3(A_hat_inv, "A_hat^-1").T
    if not np.all(m[:, 2] != 0.0):
        raise InvalidMeasurementError("A_hat^-1 maps a pixel to infinity")
    return m / m[:, 2:3]


@kernel
def vanishing_rotation_6_13(H: np.ndarray) -> tuple[int, np.ndarray]:
    """``H_n = H / H33`` (6-10), ``R_hat = H_n / det(H_n)^(1/3)`` (6-13): ``det R_hat = 1``
    (6-11); the same scaling is (7-9)-(7-12). When ``H33`` vanishes the largest entry
    normalizes instead (the cube root fixes any scale)."""
    H = mat3_of(H)
    if not all_finite(H):
        return st.NONFINITE, H
    big = abs_max(H)
    if big == 0.0:
        return st.SINGULAR, H
    h33 = H[2, 2]
    Hn = H / h33 if abs(h33) > 1e-9 * big else H / big  # (6-10)
    d = det3(Hn)
    if not abs(d) > 1e-12 * abs_max(Hn) ** 3:
        return st.SINGULAR, Hn
    return st.OK, Hn / math.copysign(abs(d) ** (1.0 / 3.0), d)  # (6-13)


def rotation_from_homography(H: np.ndarray) -> np.ndarray:
    """``R_hat`` of a vanishing-point homography (any scale and sign), (6-10)-(6-13).

    Raises
    ------
    InvalidMeasurementError
        Wrong shape or dtype, NaN, inf or out of range
        (:data:`~armservo.geometry.checks.MATRIX_LIMIT`).
    DecompositionError
        A zero or singular homography.
    """
    return _rotation_from_homography(as_matrix3(H, "vanishing-point homography"))


def _rotation_from_homography(H: np.ndarray) -> np.ndarray:
    """:func:`rotation_from_homography` of a checked homography."""
    status, R = vanishing_rotation_6_13(H)
    st.raise_for(status, "vanishing-point homography")
    return R


class VanishingRotation:
    """``R_hat`` (or ``R_bar``) of the current vanishing points against the desired ones.

    Parameters
    ----------
    p_v_star : numpy.ndarray, shape (M, 2), M >= 4
        Desired (reference) vanishing-point pixels.
    A_hat : numpy.ndarray, optional
        Best-guess intrinsics: ``R_hat = A~ R A~^-1`` (6-9). None: on pixels,
        ``R_bar = A R A^-1`` (7-8).

    Raises
    ------
    GeometryError
        Bad or degenerate reference vanishing points.
    """

    def __init__(self, p_v_star: np.ndarray, A_hat: np.ndarray | None = None):
        self.p_v_star = check_features(p_v_star, "desired vanishing points")
        self.A_hat_inv = np.eye(3) if A_hat is None else np.linalg.inv(validate_intrinsics(A_hat))
        self.reference = ReferenceHomography(self.estimates(self.p_v_star), True,
                                             "desired vanishing points")

    def estimates(self, p: np.ndarray) -> np.ndarray:
        """``m_hat = A_hat^-1 p`` (6-1) (pixels themselves when uncalibrated)."""
        return normalized_estimates(self.A_hat_inv, p)

    def __call__(self, p_v: np.ndarray) -> np.ndarray:
        """``R_hat`` of the current vanishing-point pixels, (6-4), (6-9)-(6-13).

        Raises
        ------
        InvalidMeasurementError
            Malformed pixels, or a number other than the reference's.
        DegenerateFeaturesError, DecompositionError
        """
        return self.rotation(as_pixels(p_v, "current vanishing points",
                                       rows=self.p_v_star.shape[0]))

    def rotation(self, p_v: np.ndarray) -> np.ndarray:
        """:meth:`__call__` of pixels already converted (a contiguous (M, 2) float array of
        finite numbers, M that of the reference): the per-tick path of the laws."""
        m = _normalized_estimates(self.A_hat_inv, p_v)
        H = self.reference.homography(m, "current vanishing points")
        return _rotation_from_homography(H)


def estimated_rotation(p_v_ref: np.ndarray, p_v_cur: np.ndarray, A_hat: np.ndarray,
                       check: bool = True) -> np.ndarray:
    """``R_hat = A~ R A~^-1`` from vanishing-point pixels and the best-guess ``A_hat``.

    Raises
    ------
    InvalidMeasurementError, InsufficientFeaturesError, DegenerateFeaturesError,
    DecompositionError
    """
    p_v_cur = check_features(p_v_cur, "current vanishing points") if check \
        else as_pixels(p_v_cur, "current vanishing points")
    return VanishingRotation(p_v_ref, A_hat)(p_v_cur)


def calibration_error_matrix(A_hat: np.ndarray, A: np.ndarray) -> np.ndarray:
    """``A~ = A_hat^-1 A`` of (6-3) (for checks: it needs the true ``A``)."""
    return np.linalg.solve(validate_intrinsics(A_hat), validate_intrinsics(A))
