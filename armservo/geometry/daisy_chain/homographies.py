"""The chained homographies of Chapter 4, (4-35)-(4-38), on normalized coordinates: their
scale, the known normal ``n_r*`` of pi* in I_R (4-18), the decomposition on a known
normal, and the depths of the known patch."""

from __future__ import annotations

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo.errors import (
    DecompositionError,
    DegenerateFeaturesError,
    InsufficientFeaturesError,
    InvalidMeasurementError,
)
from armservo.geometry.camera.intrinsics import validate_intrinsics
from armservo.geometry.checks import as_matrix3, as_points, as_vector
from armservo.geometry.homography.decomposition import known_normal_2_4, plane_basis
from armservo.geometry.homography.estimation import check_features, scale_euclidean_2_4
from armservo.geometry.linalg3 import inverse3, is_singular
from armservo.geometry.projective import _normalized_coordinates, point_homography

__all__ = ["normalized_homography", "reference_normal", "decompose_with_normal",
           "depths_from_known_patch", "scaled_homography", "raise_homography",
           "raise_known_normal"]

FIT_TOL = 0.5  # how far H u1, H u2 may be from orthonormal with the known normal


def raise_homography(status: int) -> None:
    """The typed error of a :func:`scaled_homography` status (nothing for ``OK``)."""
    st.raise_for(status, "homography", "the homography maps some reference points behind "
                 "the camera" if status == st.NEGATIVE_DEPTH else "")


@kernel
def scaled_homography(m_ref: np.ndarray, m_cur: np.ndarray) -> tuple[int, np.ndarray]:
    """``H`` with ``m_cur ~ H m_ref`` (:func:`~armservo.geometry.projective.point_homography`)
    scaled to a middle singular value of 1 and signed for positive depths
    (:func:`~armservo.geometry.homography.scale_euclidean_2_4`): the normalized
    homographies of (4-35)-(4-38)."""
    status, H = point_homography(m_ref, m_cur, True)
    if status != st.OK:
        return status, H
    return scale_euclidean_2_4(H, m_ref)


def _inverse3(H: np.ndarray) -> np.ndarray:
    if is_singular(H):
        st.raise_for(st.SINGULAR, "homography")
    return inverse3(H)


def normalized_homography(m_ref: np.ndarray, m_cur: np.ndarray) -> np.ndarray:
    """Euclidean homography ``H`` with ``m_cur ~ H m_ref`` from normalized coordinates.

    Exact from four points, the DLT from more (:mod:`armservo.geometry.projective`); the
    scale makes the middle singular value 1 and the sign gives positive depth ratios.
    Estimating on normalized coordinates is ``A_cur^-1 G A_ref`` of (4-35)-(4-38) with
    the intrinsics of each image, e.g. ``H_r = A2^-1 G_r A1``.

    Raises
    ------
    InvalidMeasurementError
        Malformed coordinates, or two sets of different sizes.
    InsufficientFeaturesError, DegenerateFeaturesError, DecompositionError
    """
    m_ref = as_points(m_ref, 3, "reference coordinates")
    m_cur = as_points(m_cur, 3, "current coordinates", rows=m_ref.shape[0])
    if m_ref.shape[0] < 4:
        raise InsufficientFeaturesError(
            f"a homography needs at least 4 points, got {m_ref.shape[0]}")
    return _normalized_homography(m_ref, m_cur)


def _normalized_homography(m_ref: np.ndarray, m_cur: np.ndarray) -> np.ndarray:
    """:func:`normalized_homography` of checked coordinates."""
    status, H = scaled_homography(m_ref, m_cur)
    raise_homography(status)
    return H


def reference_normal(R_r_star: np.ndarray, m_r_star: np.ndarray,
                     patch_normal: np.ndarray | None = None) -> np.ndarray:
    """Unit normal ``n_r*`` of pi* in I_R, (4-18), from the known ``R_r*``.

    The feature points lie in the z = 0 plane of F*, so ``n_r* = +-R_r* e3``; the sign
    is the one that puts the plane in front of I_R (``n_r*^T m_ri* > 0``, i.e.
    ``d_r* > 0``).

    Parameters
    ----------
    R_r_star : numpy.ndarray, shape (3, 3)
        Rotation from F* to I_R, known a priori.
    m_r_star : numpy.ndarray, shape (N, 3)
        Normalized coordinates of pi* in I_R.
    patch_normal : numpy.ndarray, shape (3,), optional
        Normal of the patch plane in F* (default e3).

    Raises
    ------
    InvalidMeasurementError
        Malformed arrays, or a zero normal.
    DegenerateFeaturesError
        I_R sees pi* edge-on.
    """
    nF = np.array([0.0, 0.0, 1.0]) if patch_normal is None else \
        as_vector(patch_normal, 3, "patch normal", unit=True)
    n = as_matrix3(R_r_star, "R_r*") @ nF
    side = as_points(m_r_star, 3, "m_r*") @ n
    if np.all(side < 0.0):
        n = -n
    elif not np.all(side > 0.0):
        raise DegenerateFeaturesError("the reference camera I_R sees pi* edge-on")
    return n


def decompose_with_normal(H: np.ndarray, n: np.ndarray,
                          m_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The decomposition ``H = R + t n^T`` of a Euclidean homography whose unit normal
    ``n`` (in the reference frame) is known (:func:`~armservo.geometry.homography.
    known_normal_2_4`: ``R u = H u`` for every ``u`` orthogonal to ``n``).

    Parameters
    ----------
    H : numpy.ndarray, shape (3, 3)
        Homography (any scale).
    n : numpy.ndarray, shape (3,)
        Unit normal of the plane in the reference frame.
    m_ref : numpy.ndarray, shape (N, 3)
        Reference points (for the sign of positive depths).

    Raises
    ------
    InvalidMeasurementError
        Malformed ``H``, ``m_ref`` or normal (a zero normal).
    DecompositionError
        If ``H`` is far from a Euclidean homography with that normal.
    """
    return _decompose_with_normal(as_matrix3(H, "homography"), plane_basis(n),
                                  as_points(m_ref, 3, "reference points"))


def _decompose_with_normal(H: np.ndarray, basis: tuple, m_ref: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`decompose_with_normal` of checked arrays and the normal's
    :func:`~armservo.geometry.homography.plane_basis`."""
    a1, a2, nn = basis
    status, _, R, t = known_normal_2_4(np.ascontiguousarray(H), nn, a1, a2, m_ref, FIT_TOL)
    raise_known_normal(status)
    return R, t


def raise_known_normal(status: int) -> None:
    """The typed error of a :func:`~armservo.geometry.homography.known_normal_2_4` status
    (nothing for ``OK``)."""
    st.raise_for(status, "homography", "the homography does not fit the known plane normal"
                 if status == st.INCONSISTENT else "")


def depths_from_known_patch(A: np.ndarray, p: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Depths ``z_i`` of a planar patch of known metric shape from one calibrated image.

    The points ``s_i`` lie in the z = 0 plane of their frame, so the image is
    ``m_i ~ [r1 r2 x] (s_ix, s_iy, 1)``: the homography from the plane coordinates to
    ``m_i`` gives ``[r1 r2 x]`` up to a scale fixed by ``||r1|| = ||r2|| = 1``. Used once,
    to initialise the depth estimate of Chapter 4 from the reference image ``p_ri*``
    and the feature geometry ``s_i`` that (4-54) already needs.

    Parameters
    ----------
    A : numpy.ndarray, shape (3, 3)
    p : numpy.ndarray, shape (N, 2)
        Pixels of the patch.
    s : numpy.ndarray, shape (N, 3)
        The points in their frame (z = 0).

    Returns
    -------
    numpy.ndarray, shape (N,)

    Raises
    ------
    CameraParameterError, InvalidMeasurementError, DegenerateFeaturesError,
    DecompositionError
    """
    A = validate_intrinsics(A)
    s = as_points(s, 3, "patch points")
    if not s.shape[0] or np.abs(s[:, 2]).max() > 1e-12:
        raise InvalidMeasurementError("patch points must be (N, 3) with z = 0")
    p = check_features(p, "patch pixels")
    if p.shape[0] != s.shape[0]:
        raise InvalidMeasurementError(f"{p.shape[0]} pixels for {s.shape[0]} points")
    m = _normalized_coordinates(np.linalg.inv(A), p)
    P = np.column_stack((s[:, 0], s[:, 1], np.ones(len(s))))
    status, M = point_homography(P, m, True)
    st.raise_for(status, "patch pixels")
    k = 2.0 / (np.linalg.norm(M[:, 0]) + np.linalg.norm(M[:, 1]))
    z = k * (P @ M[2])
    if z.max() < 0.0:
        z = -z
    if not z.min() > 0.0:
        raise DecompositionError("the patch is not in front of the camera")
    return z
