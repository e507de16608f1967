"""The homography on the unit sphere (5-16): ``m_s = alpha H m_s*`` with
``H = R + (x_f/d*) n*^T`` and ``alpha_i = L_i* / L_i``.

The four-point basis or the DLT of :mod:`armservo.geometry.projective` on the rays, scaled
to a unit middle singular value. Since ``||m_s|| = 1``, ``alpha_i = 1 / ||H m_si*||``; the
pinhole depth ratio is ``beta_i = z_i*/z_i = alpha_i (z_i*/L_i*) / (z_i/L_i)``.
"""

from __future__ import annotations

import math

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo.errors import (
    DecompositionError,
    InsufficientFeaturesError,
    InvalidMeasurementError,
    PointsBehindCameraError,
)
from armservo.geometry.checks import as_array, as_matrix3, as_points
from armservo.geometry.linalg3 import all_finite, dot
from armservo.geometry.projective import COLLINEAR_TOL, point_homography, projective_basis

__all__ = ["check_sphere_points", "sphere_homography", "scale_sphere_5_16",
           "normalize_sphere_homography", "sphere_depth_ratios", "pinhole_depth_ratios"]


def check_sphere_points(s: np.ndarray, name: str = "sphere points") -> np.ndarray:
    """Validate unit-sphere feature points for a homography and return them (N, 3).

    Two rays closer than :data:`~armservo.geometry.projective.COLLINEAR_TOL` coincide;
    some four rays (the first four tried first) must pass the projective basis test,
    i.e. no three features collinear in space.

    Raises
    ------
    InvalidMeasurementError
        Wrong shape, NaN/inf, or rows that are not unit vectors.
    InsufficientFeaturesError
        Fewer than 4 points.
    DegenerateFeaturesError
        Coincident rays, or no 4 rays in general position.
    """
    s = as_points(s, 3, name)
    n = s.shape[0]
    if n < 4:
        raise InsufficientFeaturesError(f"{name}: a homography needs at least 4 points, got {n}")
    if np.abs(np.linalg.norm(s, axis=1) - 1.0).max() > 1e-9:
        raise InvalidMeasurementError(f"{name}: rows must be unit vectors (5-1)")
    d = np.linalg.norm(s[:, None] - s[None], axis=2) + 2.0 * np.eye(n)
    if d.min() <= COLLINEAR_TOL:
        i, j = np.unravel_index(np.argmin(d), d.shape)
        st.raise_for(st.DEGENERATE, name, f"rays {min(i, j) + 1} and {max(i, j) + 1} coincide")
    from itertools import combinations

    if projective_basis(s[:4])[0] != st.OK and not any(
            projective_basis(s[list(c)])[0] == st.OK for c in combinations(range(n), 4)):
        st.raise_for(st.DEGENERATE, name,
                     "no 4 rays in general position (three features collinear in space)")
    return s


def sphere_homography(s_ref: np.ndarray, s_cur: np.ndarray, check: bool = True) -> np.ndarray:
    """Homography ``G`` with ``s_cur ~ G s_ref`` from sphere points, (5-16), ``||G||_F = 1``.

    Four rays: the projective basis; more: the DLT on rays (no normalization needed).

    ``check = False`` skips the degeneracy tests of :func:`check_sphere_points` (the
    conversion is always done).

    Raises
    ------
    GeometryError
        Bad or degenerate input.
    """
    if check:
        s_ref = check_sphere_points(s_ref, "reference sphere points")
        s_cur = check_sphere_points(s_cur, "current sphere points")
    else:
        s_ref = as_points(s_ref, 3, "reference sphere points")
        s_cur = as_points(s_cur, 3, "current sphere points")
        if s_ref.shape[0] < 4:
            raise InsufficientFeaturesError(
                f"a homography needs at least 4 points, got {s_ref.shape[0]}")
    if s_ref.shape != s_cur.shape:
        raise InvalidMeasurementError(
            f"point sets differ in size: {s_ref.shape[0]} vs {s_cur.shape[0]}")
    status, G = point_homography(s_ref, s_cur, False)
    st.raise_for(status, "sphere homography")
    return G / np.linalg.norm(G)


@kernel
def scale_sphere_5_16(G: np.ndarray, s_ref: np.ndarray, s_cur: np.ndarray):
    """``H`` from ``G`` up to scale: unit middle singular value, and the sign that makes
    every depth ratio ``alpha_i`` positive, ``m_si . (H m_si*) > 0``. Returns
    ``(status, H)``."""
    if not all_finite(G):
        return st.NONFINITE, G
    w = np.linalg.eigvalsh(G.T @ G)  # ascending
    if not (w[1] > 1e-300 and w[0] > 1e-24 * w[2]):
        return st.SINGULAR, G
    H = G / math.sqrt(w[1])
    pos, neg = 0, 0
    for i in range(s_ref.shape[0]):
        side = dot(s_cur[i], H @ s_ref[i])
        pos += side > 0.0
        neg += side < 0.0
    if neg == s_ref.shape[0]:
        return st.OK, -H
    if pos != s_ref.shape[0]:
        return st.NEGATIVE_DEPTH, H
    return st.OK, H


def normalize_sphere_homography(G: np.ndarray, s_ref: np.ndarray,
                                s_cur: np.ndarray) -> np.ndarray:
    """Euclidean homography ``H = R + (x_f/d*) n*^T`` from ``G`` up to scale, (5-15), (5-16).

    Raises
    ------
    InvalidMeasurementError
        Malformed ``G`` (shape, dtype, NaN, inf, out of range) or sphere points (two sets
        of different sizes).
    DecompositionError
        Singular ``G``, or depth ratios of both signs.
    """
    G = as_matrix3(G, "sphere homography")
    s_ref = as_points(s_ref, 3, "reference sphere points")
    s_cur = as_points(s_cur, 3, "current sphere points", rows=s_ref.shape[0])
    return _normalize_sphere_homography(G, s_ref, s_cur)


def _normalize_sphere_homography(G: np.ndarray, s_ref: np.ndarray,
                                 s_cur: np.ndarray) -> np.ndarray:
    """:func:`normalize_sphere_homography` of checked arrays."""
    status, H = scale_sphere_5_16(G, s_ref, s_cur)
    st.raise_for(status, "sphere homography", "the homography gives depth ratios of both "
                 "signs" if status == st.NEGATIVE_DEPTH else "")
    return H


def sphere_depth_ratios(H: np.ndarray, s_ref: np.ndarray,
                        out: np.ndarray | None = None) -> np.ndarray:
    """Depth ratios ``alpha_i = L_i*/L_i = 1 / ||H m_si*||`` on the sphere, (5-16).

    Raises
    ------
    InvalidMeasurementError
        Malformed ``H`` or ``s_ref``.
    DecompositionError
        A ray that ``H`` maps to zero (an infinite ratio).
    """
    H = as_matrix3(H, "sphere homography")
    return _sphere_depth_ratios(H, as_points(s_ref, 3, "reference sphere points"), out)


def _sphere_depth_ratios(H: np.ndarray, s_ref: np.ndarray,
                         out: np.ndarray | None = None) -> np.ndarray:
    """:func:`sphere_depth_ratios` of checked arrays."""
    Hs = s_ref @ H.T
    L = np.sqrt((Hs * Hs).sum(axis=1))
    if not np.all((L > 0.0) & np.isfinite(L)):
        raise DecompositionError("sphere depth ratios: the homography maps a ray to zero")
    return np.divide(1.0, L, out=out)


def pinhole_depth_ratios(alpha: np.ndarray, s_ref: np.ndarray, s_cur: np.ndarray) -> np.ndarray:
    """``beta_i = z_i*/z_i = alpha_i (z_i*/L_i*) / (z_i/L_i)`` (Section 5.5.1).

    Raises
    ------
    PointsBehindCameraError
        If some ``z_i/L_i`` or ``z_i*/L_i*`` is not positive.
    InvalidMeasurementError
        Malformed arrays, or arrays of different lengths.
    """
    s_ref = as_points(s_ref, 3, "reference sphere points")
    s_cur = as_points(s_cur, 3, "current sphere points", rows=s_ref.shape[0])
    alpha = as_array(alpha, "alpha", ndim=1)
    if alpha.shape[0] != s_ref.shape[0]:
        raise InvalidMeasurementError(f"alpha: expected {s_ref.shape[0]} ratios, got "
                                      f"{alpha.shape[0]}")
    if not (np.all(s_cur[:, 2] > 0.0) and np.all(s_ref[:, 2] > 0.0)):
        raise PointsBehindCameraError("beta_i = z_i*/z_i needs z_i > 0 and z_i* > 0")
    return alpha * s_ref[:, 2] / s_cur[:, 2]
