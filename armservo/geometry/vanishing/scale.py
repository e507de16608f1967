"""The scale of the feature homography that the vanishing-point rotation fixes, (6-6) and
Appendix E: ``W = R^-1 M`` has a double eigenvalue ``mu`` (the plane directions) and
``lambda = 1/mu``; ``W - mu I`` of rank one is the consistency test of the two
homographies (:data:`RANK_ONE_TOL`)."""

from __future__ import annotations

import math

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo._values import eye3
from armservo.errors import DecompositionError
from armservo.geometry.checks import as_matrix3
from armservo.geometry.linalg3 import adjugate, all_finite, det3, mm, sum_squares
from armservo.geometry.projective import ReferenceHomography

__all__ = ["RANK_ONE_TOL", "double_eigenvalue", "scale_6_6", "raise_for_scale", "point_homography",
           "homography_scale"]


RANK_ONE_TOL = 2e-2
"""``W - mu I`` must be of rank one to this relative tolerance (``|adj(W - mu I)| <=
RANK_ONE_TOL |W|^2``), else the feature and vanishing-point homographies disagree. Loose
on purpose: measured pixels make ``W`` only nearly similar to ``(I + a n^T) mu`` (at
1e-6, 1e-4 px of pixel noise already stopped Chapter 6 and 1e-5 px Chapter 7); a matrix
with three distinct eigenvalues such as diag(1, 2, 3) is 0.08 away."""


@kernel
def double_eigenvalue(W: np.ndarray) -> tuple[int, float]:
    """The double eigenvalue ``mu`` of ``W``, similar to ``(I + a n^T) mu``, (6-6), (E-3).

    With ``c1 = tr W = 2 mu + nu`` and ``D = c1^2 - 3 c2 = (mu - nu)^2`` (evaluated
    without cancellation), ``mu = (c1 +- sqrt(D)) / 3``: the root that leaves ``W - mu I``
    of rank one (:data:`RANK_ONE_TOL`).

    Returns
    -------
    status : int
        ``OK``, ``NONFINITE``, ``SINGULAR`` (``mu = 0``) or ``INCONSISTENT``.
    mu : float
    """
    if not all_finite(W):
        return st.NONFINITE, 0.0
    c1 = W[0, 0] + W[1, 1] + W[2, 2]
    D = 0.5 * ((W[0, 0] - W[1, 1]) ** 2 + (W[0, 0] - W[2, 2]) ** 2 + (W[1, 1] - W[2, 2]) ** 2) \
        + 3.0 * (W[0, 1] * W[1, 0] + W[0, 2] * W[2, 0] + W[1, 2] * W[2, 1])
    size2 = sum_squares(W)
    if D < -RANK_ONE_TOL * size2:  # complex roots beyond measurement noise
        return st.INCONSISTENT, 0.0
    r = math.sqrt(max(D, 0.0))
    best, mu = np.inf, 0.0
    for sgn in (1.0, -1.0):
        cand = (c1 + sgn * r) / 3.0
        res = math.sqrt(sum_squares(adjugate(W - cand * eye3())))  # 0 for rank one
        if res < best:
            best, mu = res, cand
    if not abs(mu) > 1e-12 * math.sqrt(size2):
        return st.SINGULAR, mu
    if best > RANK_ONE_TOL * size2:
        return st.INCONSISTENT, mu
    return st.OK, mu


@kernel
def scale_6_6(M: np.ndarray, R_hat: np.ndarray) -> tuple[int, float]:
    """``lambda`` with ``lambda M = R_hat + x_hat n_hat^T``, (6-6): ``1/lambda`` is the
    double eigenvalue of ``R_hat^-1 M`` (:func:`double_eigenvalue`), ``R_hat^-1 =
    adj(R_hat)`` since ``det R_hat = 1`` (6-11).

    Returns
    -------
    status : int
        ``OK``, ``NOT_ROTATION`` (``det R_hat`` not 1 to 1e-6; then the value is the
        determinant) or a status of :func:`double_eigenvalue`.
    lam : float
    """
    d = det3(R_hat)
    if not abs(d - 1.0) < 1e-6:
        return st.NOT_ROTATION, d
    status, mu = double_eigenvalue(mm(adjugate(R_hat), M))
    if status != st.OK:
        return status, mu
    return st.OK, 1.0 / mu


def raise_for_scale(status: int, value: float) -> None:
    """The typed error of a :func:`scale_6_6` status (nothing for ``OK``).

    Raises
    ------
    DecompositionError
        ``det R_hat != 1`` (``value`` the determinant), or ``R_hat^-1 M`` with no double
        eigenvalue or singular.
    """
    if status == st.NOT_ROTATION:
        raise DecompositionError(f"R_hat must have det 1 (6-11), got {value:.9g}")
    st.raise_for(status, "feature homography")


def point_homography(m_ref: np.ndarray, m_cur: np.ndarray) -> np.ndarray:
    """Homography ``M`` (any scale) with ``m_cur ~ M m_ref``, (6-4).

    Raises
    ------
    InvalidMeasurementError, InsufficientFeaturesError, DegenerateFeaturesError
    """
    return ReferenceHomography(m_ref, True)(m_cur)


def homography_scale(M: np.ndarray, R_hat: np.ndarray) -> float:
    """The scale ``lambda`` with ``lambda M = R_hat + x_hat n_hat^T``, (6-6).

    ``R_hat^-1 (lambda M) = I + a n_hat^T`` has the eigenvalue 1 twice, so ``1/lambda``
    is the double eigenvalue of ``R_hat^-1 M`` (:func:`double_eigenvalue`).

    Raises
    ------
    InvalidMeasurementError
        ``M`` or ``R_hat`` not a finite 3x3 matrix.
    DecompositionError
        ``det R_hat != 1``, or ``R_hat^-1 M`` has no double eigenvalue or is singular.
    """
    M = as_matrix3(M, "feature homography")
    R_hat = as_matrix3(R_hat, "R_hat")
    return _homography_scale(M, R_hat)


def _homography_scale(M: np.ndarray, R_hat: np.ndarray) -> float:
    """:func:`homography_scale` of checked matrices."""
    status, lam = scale_6_6(M, R_hat)
    raise_for_scale(status, lam)
    return lam
