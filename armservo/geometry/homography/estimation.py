"""The homography of a planar patch from its pixels: feature checks, ``G`` (2-8) and the
Euclidean ``H = A^-1 G A`` scaled as ``R + (x_f / d*) n*^T`` (2-4).

The homography of the correspondences comes from :mod:`armservo.geometry.projective`.
"""

from __future__ import annotations

import math

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo._values import array_of, mat3_of
from armservo.errors import InsufficientFeaturesError, InvalidMeasurementError
from armservo.geometry.camera.intrinsics import validate_intrinsics
from armservo.geometry.checks import as_matrix3, as_pixels, as_points
from armservo.geometry.linalg3 import all_finite, is_singular, mm, rows_dot, rows_mv
from armservo.geometry.projective import (
    COLLINEAR_TOL,
    hartley_transform,
    point_homography,
    projective_basis,
)

__all__ = ["check_features", "features_status", "projective_homography",
           "scale_euclidean_2_4", "euclidean_homography"]


@kernel
def _general_four(x: np.ndarray) -> bool:
    return projective_basis(x)[0] == st.OK


@kernel
def features_status(p: np.ndarray) -> tuple[int, int, int]:
    """Whether pixels (N, 2) can define a homography.

    Hartley-normalized, no two points may lie within :data:`COLLINEAR_TOL` of each other
    and some four (the first four tried first) must pass the projective basis test.

    Returns
    -------
    status : int
        ``OK``, ``NONFINITE`` or ``DEGENERATE``.
    i, j : int
        A pair of coincident points (-1 if none).
    """
    n = p.shape[0]
    if not all_finite(p):
        return st.NONFINITE, -1, -1
    x = np.ones((n, 3))
    x[:, :2] = p
    x = rows_mv(hartley_transform(x), x)
    for i in range(n):
        for j in range(i + 1, n):
            if math.hypot(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1]) <= COLLINEAR_TOL:
                return st.DEGENERATE, i, j
    if _general_four(x[:4]):
        return st.OK, -1, -1
    q = np.empty((4, 3))
    for a in range(n):
        for b in range(a + 1, n):
            for c in range(b + 1, n):
                for d in range(c + 1, n):
                    q[0], q[1], q[2], q[3] = x[a], x[b], x[c], x[d]
                    if _general_four(q):
                        return st.OK, -1, -1
    return st.DEGENERATE, -1, -1


def check_features(p, name: str = "features") -> np.ndarray:
    """Validate feature points for a homography and return them as (N, 2) floats.

    Pixels are ``(N, 2)``, or homogeneous ``(N, 3)`` rows ``(u, v, 1)``
    (:func:`~armservo.geometry.checks.as_pixels`).

    Raises
    ------
    InvalidMeasurementError
        Non-numeric, boolean or complex input, wrong shape, a third column that is not 1,
        NaN, inf or out-of-range values.
    InsufficientFeaturesError
        Fewer than 4 points.
    DegenerateFeaturesError
        Coincident points, or no 4 points of which no 3 are collinear.
    """
    p = as_pixels(p, name)
    if p.shape[0] < 4:
        raise InsufficientFeaturesError(
            f"{name}: a homography needs at least 4 points, got {p.shape[0]}")
    status, i, j = features_status(p)
    if status == st.DEGENERATE and i >= 0:
        st.raise_for(status, name, f"points {i + 1} and {j + 1} coincide")
    if status == st.DEGENERATE:
        st.raise_for(status, name, "no 4 points in general position (three or more are "
                                   "collinear)")
    st.raise_for(status, name)
    return p


def projective_homography(p_ref: np.ndarray, p_cur: np.ndarray, check: bool = True) -> np.ndarray:
    """Projective homography ``G`` with ``p_cur ~ G p_ref``, (2-8), ``||G||_F = 1``.

    Exact from four points, the Hartley-normalized DLT from more. ``check = False`` skips
    the degeneracy tests of :func:`check_features` (the conversion is always done).

    Raises
    ------
    InvalidMeasurementError, InsufficientFeaturesError, DegenerateFeaturesError
        See :func:`check_features`; point sets of different sizes.
    """
    if check:
        p_ref = check_features(p_ref, "reference features")
        p_cur = check_features(p_cur, "current features")
    else:
        p_ref, p_cur = as_pixels(p_ref, "reference features"), as_pixels(p_cur, "current features")
        if p_ref.shape[0] < 4:
            raise InsufficientFeaturesError(
                f"a homography needs at least 4 points, got {p_ref.shape[0]}")
    if p_ref.shape != p_cur.shape:
        raise InvalidMeasurementError(
            f"point sets differ in size: {p_ref.shape[0]} vs {p_cur.shape[0]}")
    a, b = np.ones((len(p_ref), 3)), np.ones((len(p_cur), 3))
    a[:, :2], b[:, :2] = p_ref, p_cur
    status, G = point_homography(a, b, True)
    st.raise_for(status, "homography")
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        G = G / np.linalg.norm(G)
    if not (np.all(np.isfinite(G)) and G.any()):  # points too close together for doubles
        st.raise_for(st.DEGENERATE, "homography", "the points are too close together")
    return G


@kernel
def scale_euclidean_2_4(H_raw: np.ndarray, m_ref: np.ndarray) -> tuple[int, np.ndarray]:
    """``H = R + t n^T`` from a homography up to scale: middle singular value 1 (which
    ``R + t n^T`` has), sign giving positive depths ``(H m_i*)_z`` of every point."""
    H_raw = mat3_of(H_raw)
    if not all_finite(H_raw):
        return st.NONFINITE, H_raw
    w = np.linalg.eigvalsh(array_of(mm(H_raw.T, H_raw)))  # ascending
    if not w[1] > 1e-300 or is_singular(H_raw):
        return st.SINGULAR, H_raw
    H = H_raw / math.sqrt(w[1])
    z = rows_dot(m_ref, H[2])
    if z.max() < 0.0:
        H = -H
    elif not z.min() > 0.0:
        return st.NEGATIVE_DEPTH, H
    return st.OK, H


def euclidean_homography(G: np.ndarray, A: np.ndarray, A_inv: np.ndarray | None = None,
                         m_ref: np.ndarray | None = None) -> np.ndarray:
    """Euclidean homography ``H = A^-1 G A`` with its scale and sign fixed, (2-4), (2-8).

    Parameters
    ----------
    G : numpy.ndarray, shape (3, 3)
        Projective homography, any scale.
    A : numpy.ndarray, shape (3, 3)
    A_inv : numpy.ndarray, optional
    m_ref : numpy.ndarray, shape (N, 3), optional
        Normalized reference coordinates for the sign (default the optical axis).

    Raises
    ------
    InvalidMeasurementError
        ``G``, ``A_inv`` or ``m_ref`` malformed (shape, dtype, NaN, inf, range).
    CameraParameterError
        Bad ``A``.
    DecompositionError
        A singular ``H`` or depths of both signs.
    """
    G = as_matrix3(G, "homography G")
    A = validate_intrinsics(A)
    A_inv = np.linalg.inv(A) if A_inv is None else as_matrix3(A_inv, "A_inv")
    H = A_inv @ G @ A
    m = np.array([[0.0, 0.0, 1.0]]) if m_ref is None else as_points(m_ref, 3, "m_ref")
    if not m.shape[0]:
        raise InvalidMeasurementError("m_ref: no reference points")
    status, H = scale_euclidean_2_4(np.ascontiguousarray(H), m)
    if status == st.NONFINITE:
        st.raise_for(st.SINGULAR, "homography", "homography contains NaN or inf")
    st.raise_for(status, "homography",
                 "the homography maps some reference points behind the camera"
                 if status == st.NEGATIVE_DEPTH else "")
    return H
