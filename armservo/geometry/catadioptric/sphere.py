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
from armservo._values import array_of, mat3_of
from armservo.errors import (
    InsufficientFeaturesError,
    InvalidMeasurementError,
    PointsBehindCameraError,
)
from armservo.geometry.checks import as_array, as_matrix3, as_points
from armservo.geometry.linalg3 import all_finite, dot, mm, mv
from armservo.geometry.projective import COLLINEAR_TOL, point_homography, projective_basis

__all__ = ["sphere_points_status", "check_sphere_points", "sphere_homography",
           "scale_sphere_5_16", "normalize_sphere_homography", "depth_ratios_5_16",
           "sphere_depth_ratios", "pinhole_depth_ratios"]

UNIT_TOL = 1e-9
"""Largest ``| ||m_s|| - 1 |`` of a sphere point (5-1)."""


@kernel
def sphere_points_status(s: np.ndarray) -> tuple[int, int, int]:
    """Whether finite sphere points (N, 3), N >= 4, can define a homography: unit rows
    (:data:`UNIT_TOL`), no two rays within
    :data:`~armservo.geometry.projective.COLLINEAR_TOL`, and some four rays (the first
    four tried first) that pass the projective basis test.

    Returns
    -------
    status : int
        ``OK``, ``NONFINITE`` (a row that is not a unit vector) or ``DEGENERATE``.
    i, j : int
        A pair of coincident rays (-1 if none).
    """
    n = s.shape[0]
    for i in range(n):
        if abs(math.sqrt(dot(s[i], s[i])) - 1.0) > UNIT_TOL:
            return st.NONFINITE, -1, -1
    for i in range(n):
        for j in range(i + 1, n):
            d = s[i] - s[j]
            if math.sqrt(dot(d, d)) <= COLLINEAR_TOL:
                return st.DEGENERATE, i, j
    if projective_basis(s[:4])[0] == st.OK:
        return st.OK, -1, -1
    q = np.empty((4, 3))
    for a in range(n):
        for b in range(a + 1, n):
            for c in range(b + 1, n):
                for d4 in range(c + 1, n):
                    q[0], q[1], q[2], q[3] = s[a], s[b], s[c], s[d4]
                    if projective_basis(q)[0] == st.OK:
                        return st.OK, -1, -1
    return st.DEGENERATE, -1, -1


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
    status, i, j = sphere_points_status(s)
    if status == st.NONFINITE:
        raise InvalidMeasurementError(f"{name}: rows must be unit vectors (5-1)")
    if status != st.OK and i >= 0:
        d = np.linalg.norm(s[:, None] - s[None], axis=2) + 2.0 * np.eye(n)
        i, j = np.unravel_index(np.argmin(d), d.shape)  # the closest pair
        st.raise_for(st.DEGENERATE, name, f"rays {min(i, j) + 1} and {max(i, j) + 1} coincide")
    if status != st.OK:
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
    G = mat3_of(G)
    if not all_finite(G):
        return st.NONFINITE, G
    w = np.linalg.eigvalsh(array_of(mm(G.T, G)))  # ascending
    if not (w[1] > 1e-300 and w[0] > 1e-24 * w[2]):
        return st.SINGULAR, G
    H = G / math.sqrt(w[1])
    pos, neg = 0, 0
    for i in range(s_ref.shape[0]):
        side = dot(s_cur[i], mv(H, s_ref[i]))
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


@kernel
def depth_ratios_5_16(H: np.ndarray, s_ref: np.ndarray) -> tuple[int, np.ndarray]:
    """``alpha_i = L_i*/L_i = 1 / ||H m_si*||`` (5-16). Returns ``(status, alpha)``:
    ``SINGULAR`` when ``H`` maps a ray to zero (or the ratio is not finite)."""
    alpha = np.empty(s_ref.shape[0])
    for i in range(s_ref.shape[0]):
        Hs = mv(H, s_ref[i])
        L = math.sqrt(dot(Hs, Hs))
        if not (L > 0.0 and math.isfinite(L)):
            return st.SINGULAR, alpha
        alpha[i] = 1.0 / L  # (5-16)
    return st.OK, alpha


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
    status, alpha = depth_ratios_5_16(H, s_ref)
    st.raise_for(status, "sphere depth ratios", "the homography maps a ray to zero")
    if out is None:
        return alpha
    out[...] = alpha
    return out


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
