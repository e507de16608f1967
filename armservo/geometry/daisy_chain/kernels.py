"""The compiled daisy chain of Section 4.4: the decompositions of (4-38) and (4-35)
(:func:`daisy_chain_4_38`), the depth ratios, rotations and ``m_i'`` (4-36), (4-39),
(4-40) (:func:`daisy_chain_4_39`, :func:`m_prime_4_39`), the desired depth ratios (4-37)
(:func:`desired_depth_ratios_4_37`), and the typed errors of their statuses
(:func:`raise_chain`, :func:`raise_desired`).
"""

from __future__ import annotations

import math

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo._values import eye3, mat3_of, vec3, vec3_of
from armservo.errors import DecompositionError, InvalidMeasurementError
from armservo.geometry.daisy_chain.homographies import (
    FIT_TOL,
    raise_homography,
    raise_known_normal,
    scaled_homography,
)
from armservo.geometry.homography.decomposition import (
    decompose_2_4,
    known_normal_2_4,
    plane_basis_rows,
    so3_projection,
)
from armservo.geometry.homography.reconstruction import depth_ratios_2_4
from armservo.geometry.linalg3 import (
    all_finite,
    dot,
    inverse3,
    is_singular,
    mm,
    mv,
    rows_dot,
    rows_mv,
)
from armservo.geometry.projective import homography_to_reference

__all__ = ["m_prime_4_39", "daisy_chain_4_38", "daisy_chain_4_39",
           "desired_depth_ratios_4_37", "raise_chain", "raise_desired", "pick_candidate"]

_TIE = 1e-9  # two branches whose scores differ by less are a tie

# where a compiled daisy-chain step failed (its message in raise_chain)
HOMOGRAPHY, INVERSE, KNOWN_NORMAL, RATIO_INFINITE, RATIO_SIGN, BEHIND_I, BEHIND_I_R, \
    PICK_G_R, PICK_G = range(1, 10)


def raise_chain(status: int, stage: int) -> None:
    """The typed error of a failed stage of :func:`daisy_chain_4_38`,
    :func:`daisy_chain_4_39` or :func:`m_prime_4_39` (nothing for ``OK``)."""
    if status == st.OK:
        return
    if stage == HOMOGRAPHY:
        raise_homography(status)
    if stage == INVERSE:
        st.raise_for(st.SINGULAR, "homography")
    if stage == KNOWN_NORMAL:
        raise_known_normal(status)
    if stage == RATIO_INFINITE:
        raise DecompositionError("depth ratios: the homography maps a point to infinity")
    if stage == BEHIND_I:
        raise DecompositionError("pi is not in front of camera I (n^T m_i <= 0)")
    if stage == BEHIND_I_R:
        raise DecompositionError("pi is not in front of the reference camera I_R")
    if stage in (PICK_G_R, PICK_G):
        raise DecompositionError(f"{'G_r (4-38)' if stage == PICK_G_R else 'G (4-35)'}: no "
                                 "solution puts the plane in front of the camera")
    st.raise_for(status, "reconstruction")


@kernel
def m_prime_4_39(R_r: np.ndarray, x_hr: np.ndarray, alpha: np.ndarray, n_star: np.ndarray,
                 n: np.ndarray, m_star: np.ndarray, m: np.ndarray
                 ) -> tuple[int, np.ndarray, np.ndarray]:
    """``m_i' = (R_r + x_hr c_i n^T) m_i / z_ratio_i`` (4-39) and ``z_i'/z_i`` (4-40),
    ``c_i = alpha_i n*^T m_i* / n^T m_i``. Returns ``(stage, m_prime, z_ratio)``: stage
    0, or ``BEHIND_I`` / ``BEHIND_I_R`` when pi is not in front of I or of I_R."""
    N = m.shape[0]
    nm = rows_dot(m, n)  # n^T m_i
    if not nm.min() > 0.0:
        return BEHIND_I, np.zeros((N, 3)), nm
    c = alpha * rows_dot(m_star, n_star) / nm
    # (R_r + x_hr c_i n^T) m_i = R_r m_i + x_hr c_i (n^T m_i)
    w = rows_mv(R_r, m)
    for j in range(N):
        w[j] = w[j] + (c[j] * nm[j]) * x_hr
    z_ratio = w[:, 2].copy()  # (4-40)
    if not z_ratio.min() > 0.0:
        return BEHIND_I_R, np.zeros((N, 3)), z_ratio
    return 0, w / z_ratio.reshape((N, 1)), z_ratio  # (4-39)


@kernel
def pick_candidate(R: np.ndarray, score: np.ndarray, visible: np.ndarray, count: int,
                   previous: np.ndarray, has_previous: bool) -> int:
    """The best-scoring of the first ``count`` candidates that are visible; a tie
    (:data:`_TIE`) is broken by continuity with ``previous`` (the larger
    ``sum(R * previous)``). -1 when none is visible."""
    best, second = -1, -1
    for k in range(count):
        if not visible[k]:
            continue
        if best < 0 or score[k] > score[best]:
            best, second = k, best
        elif second < 0 or score[k] > score[second]:
            second = k
    if second < 0 or score[best] - score[second] > _TIE or not has_previous:
        return best
    if np.sum(R[second] * previous) > np.sum(R[best] * previous):
        return second
    return best


@kernel
def daisy_chain_4_38(m: np.ndarray, m_s: np.ndarray, m_r_star: np.ndarray,
                     basis_r: np.ndarray, known_normal: bool, previous: np.ndarray,
                     has_previous: bool):
    """The homographies (4-38) ``G_r`` and (4-35) ``G`` and their physical decompositions
    (the two branches of :class:`DaisyChainReconstructor`).

    Parameters
    ----------
    m, m_s : numpy.ndarray, shape (N, 3)
        pi and pi* in camera I.
    m_r_star : numpy.ndarray, shape (N, 3)
        pi* in I_R.
    basis_r : numpy.ndarray, shape (3, 3)
        Rows ``a1, a2, n_r*`` (:func:`~armservo.geometry.homography.plane_basis_rows`).
    known_normal : bool
        The closed form on the known normals, else every candidate of
        :func:`~armservo.geometry.homography.decompose_2_4` scored by the physics.
    previous : numpy.ndarray, shape (2, 3, 3)
        The previous ``R_r`` and ``R_bar`` (ties of the candidates), if ``has_previous``.

    Returns
    -------
    status, stage : int
        ``OK`` and 0, or the failure and where (:func:`raise_chain`).
    H_r, H, R_r : (3, 3), x_hr, n_star : (3,), R_bar : (3, 3), x_h : (3,)
    """
    I3, z3 = eye3(), vec3(0.0, 0.0, 0.0)
    n_r = basis_r[2]
    # (4-38): m_ri* = alpha_ri (R_r + x_hr n*^T) m_i*
    status, H_r = scaled_homography(m_s, m_r_star)
    if status != st.OK:
        return status, HOMOGRAPHY, I3, I3, I3, z3, z3, I3, z3
    status, H = scaled_homography(m_s, m)  # (4-35)
    if status != st.OK:
        return status, HOMOGRAPHY, I3, I3, I3, z3, z3, I3, z3
    if known_normal:
        if is_singular(H_r):
            return st.SINGULAR, INVERSE, I3, I3, I3, z3, z3, I3, z3
        # n_r* is known, so H_r^-1 = R_r^T + y n_r*^T has one decomposition
        status, _, Rt, _ = known_normal_2_4(inverse3(H_r), n_r, basis_r[0], basis_r[1],
                                            m_r_star, FIT_TOL)
        if status != st.OK:
            return status, KNOWN_NORMAL, I3, I3, I3, z3, z3, I3, z3
        R_r = Rt.T.copy()
        n_star = mv(Rt, n_r)  # n* = R_r^T n_r* (4-18)
        x_hr = mv(H_r, n_star) - mv(R_r, n_star)  # H_r n* = R_r n* + x_hr
        # ... and G shares n*: one decomposition again
        B = plane_basis_rows(n_star / math.sqrt(dot(n_star, n_star)))
        status, _, R_bar, x_h = known_normal_2_4(H, B[2], B[0], B[1], m_s, FIT_TOL)
        if status != st.OK:
            return status, KNOWN_NORMAL, I3, I3, I3, z3, z3, I3, z3
        return st.OK, 0, H_r, H, R_r, x_hr, n_star, R_bar, x_h
    count, Rs, ts, ns, vis = decompose_2_4(H_r, m_s)
    if count == 0:  # pure rotation of I relative to I_R: the normal is unobservable
        R_r, x_hr = mat3_of(so3_projection(H_r)), z3
        n_star = mv(R_r.T, n_r)
    else:
        score = np.array([dot(mv(Rs[k], ns[k]), n_r) for k in range(4)])  # R_r n* = n_r*
        k = pick_candidate(Rs, score, vis, count, previous[0], has_previous)
        if k < 0:
            return st.NOT_VISIBLE, PICK_G_R, I3, I3, I3, z3, z3, I3, z3
        R_r, x_hr, n_star = mat3_of(Rs[k]), vec3_of(ts[k]), vec3_of(ns[k])
    # (4-35): m_i = alpha_i (R_bar + x_h n*^T) m_i*, n* shared with G_r
    count, Rs, ts, ns, vis = decompose_2_4(H, m_s)
    if count == 0:
        R_bar, x_h = mat3_of(so3_projection(H)), z3
    else:
        score = np.array([dot(ns[k], n_star) for k in range(4)])
        k = pick_candidate(Rs, score, vis, count, previous[1], has_previous)
        if k < 0:
            return st.NOT_VISIBLE, PICK_G, I3, I3, I3, z3, z3, I3, z3
        R_bar, x_h = mat3_of(Rs[k]), vec3_of(ts[k])
    return st.OK, 0, H_r, H, R_r, x_hr, n_star, R_bar, x_h


@kernel
def daisy_chain_4_39(H_r: np.ndarray, H: np.ndarray, m: np.ndarray, m_s: np.ndarray,
                     m_r_star: np.ndarray, R_r: np.ndarray, x_hr: np.ndarray,
                     n_star: np.ndarray, R_bar: np.ndarray, R_r_star: np.ndarray):
    """From the decomposed ``G_r`` (4-38) and ``G`` (4-35): the depth ratios, (4-36),
    the rotations (4-13), (4-1) and pi in I_R, (4-39), (4-40).

    Returns
    -------
    status, stage : int
        ``OK`` and 0, or the failure and where (:func:`raise_chain`).
    alpha, alpha_r : (N,), H_n, R_n : (3, 3), n, x_nh : (3,), R_star, R, R_prime : (3, 3),
    m_prime : (N, 3), z_ratio : (N,)
    """
    I3, z3, zN, zm = eye3(), vec3(0.0, 0.0, 0.0), np.zeros(m.shape[0]), np.zeros(m.shape)
    alpha_r = depth_ratios_2_4(H_r, m_s, m_r_star)
    alpha = depth_ratios_2_4(H, m_s, m)
    if not (all_finite(alpha_r) and all_finite(alpha)):
        return st.SINGULAR, RATIO_INFINITE, zN, zN, I3, I3, z3, z3, I3, I3, I3, zm, zN
    if not min(alpha.min(), alpha_r.min()) > 0.0:
        return st.NEGATIVE_DEPTH, RATIO_SIGN, zN, zN, I3, I3, z3, z3, I3, I3, I3, zm, zN
    # (4-36): m_i* = (1/alpha_i)(R_n + x_nh n^T) m_i with G_n ~ G^-1. Its physical
    # branch is the one consistent with G: R_n = R* R^T = R_bar^T and n = R_bar n*
    # (the normal of pi rotates with the patch), so x_nh = (H_n - R_n) n.
    if is_singular(H):
        return st.SINGULAR, INVERSE, zN, zN, I3, I3, z3, z3, I3, I3, I3, zm, zN
    H_n = inverse3(H)  # inv(H): also has a middle singular value of 1
    R_n = mat3_of(R_bar).T
    n = mv(R_bar, n_star)
    x_nh = mv(H_n - R_n, n)
    R_star = mm(R_r.T, R_r_star)  # (4-13): R_r = R_r* R*^T
    R = mm(R_bar, R_star)  # (4-13): R_bar = R R*^T
    R_prime = mm(mm(R_r_star, R_star.T), R)  # (4-1)
    stage, m_prime, z_ratio = m_prime_4_39(R_r, x_hr, alpha, n_star, n, m_s, m)
    if stage:
        return st.NEGATIVE_DEPTH, stage, zN, zN, I3, I3, z3, z3, I3, I3, I3, zm, zN
    return (st.OK, 0, alpha, alpha_r, H_n, R_n, n, x_nh, R_star, R, R_prime, m_prime,
            z_ratio)


@kernel
def desired_depth_ratios_4_37(m_r_star: np.ndarray, T_ref: np.ndarray, C_ref: np.ndarray,
                              m_rd: np.ndarray, i: int, alpha_rd_i: float
                              ) -> tuple[int, int, np.ndarray]:
    """``alpha_rdj = z_rj*/z_rdj`` of a desired image, (4-37): the homography of ``m_rd``
    against ``p_ri*`` (its reference part precomputed), up to scale, scaled so that
    feature ``i`` has the depth ratio ``alpha_rd_i``.

    Returns
    -------
    status : int
    which : int
        On failure: 0 the homography's status, 1 points too close together for double
        precision, 2 a point mapped to infinity, 3 a bad ``alpha_rd_i``.
    alpha_rd : (N,)
    """
    za = np.zeros(m_rd.shape[0])
    if not (alpha_rd_i > 0.0 and math.isfinite(alpha_rd_i)):
        return st.NONFINITE, 3, za
    status, H = homography_to_reference(m_r_star, T_ref, C_ref, m_rd, True)  # ~ G_rd
    if status != st.OK:
        return status, 0, za
    if not all_finite(H):
        return st.DEGENERATE, 1, za
    a = depth_ratios_2_4(H, m_r_star, m_rd)
    if not all_finite(a):
        return st.SINGULAR, 2, za
    return st.OK, 0, a * (alpha_rd_i / a[i])


def raise_desired(status: int, which: int) -> None:
    """The typed error of a :func:`desired_depth_ratios_4_37` status (nothing for ``OK``)."""
    if status == st.OK:
        return
    if which == 1:
        st.raise_for(status, "desired image", "the points are too close together")
    if which == 2:
        raise DecompositionError("depth ratios: the homography maps a point to infinity")
    if which == 3:
        raise InvalidMeasurementError("alpha_rd_i: expected a positive finite number")
    st.raise_for(status, "desired image")
