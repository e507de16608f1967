"""Every law against a direct transcription of its printed equation, on random inputs.

One table of (compiled law, plain numpy transcription, random inputs); the test runs
them all (the pattern of mink's generic task tests). Relative agreement: 1e-12.
"""

from __future__ import annotations

import zlib

import numpy as np
import pytest
from transcriptions import R_2_15, A_matrix, rotation, skew, unit_q

from armservo.control.base import angular_velocity_3_19, depth_update, minimal_error_quaternion
from armservo.control.calibration_error import translation_error_6_37, twist_6_33_6_36
from armservo.control.camera_to_hand import linear_velocity_3_38, patch_point_update_3_40
from armservo.control.catadioptric import linear_velocity_5_37
from armservo.control.daisy_chain import linear_velocity_4_54
from armservo.control.quaternion_tracking import (
    interaction_3_18,
    linear_velocity_3_21,
    translation_error_3_6,
)
from armservo.control.uncalibrated import rotation_law_7_25, translation_law_7_35
from armservo.control.uncalibrated_regressor import (
    N_PARAMETERS,
    regressor_row1,
    regressor_row2,
    regressor_row3,
)

N_DRAWS = 200


def m_point(rng):
    return np.array([*rng.uniform(-0.5, 0.5, 2), 1.0])


def L_v_3_18(A, m):  # (3-18)
    return (A - np.array([[0, 0, A[0, 2]], [0, 0, A[1, 2]], [0, 0, 0]])) @ \
        np.array([[1.0, 0, -m[0]], [0, 1.0, -m[1]], [0, 0, 1.0]])


# --- the laws ---------------------------------------------------------------------------
def case_3_19(rng):
    K_w, qt, w = rng.uniform(0.5, 5, 3), unit_q(rng), rng.normal(size=3)
    return angular_velocity_3_19(K_w, qt, w), -K_w * qt[1:] + R_2_15(qt) @ w


def case_3_5_sign(rng):
    q, qd = unit_q(rng), unit_q(rng)
    qt = np.r_[q[0] * qd[0] + q[1:] @ qd[1:],
               qd[0] * q[1:] - q[0] * qd[1:] + np.cross(q[1:], qd[1:])]  # (3-5)
    return minimal_error_quaternion(q, qd), qt * np.sign(qt[0])


def case_3_21(rng):
    A, m = A_matrix(rng), m_point(rng)
    alpha, e, ped, w = rng.uniform(0.3, 3), rng.normal(size=3), rng.normal(size=3), \
        rng.normal(size=3)
    K_v, z = rng.uniform(1, 20, 3), rng.uniform(0.2, 5)
    L = L_v_3_18(A, m)
    W = L @ np.cross(m, w) - ped
    v = np.linalg.solve(L, K_v * e + z * W) / alpha  # (3-21)
    got, gW = linear_velocity_3_21(interaction_3_18(A, m), m, alpha, e, ped, w, K_v, z)
    return np.r_[got, gW], np.r_[v, W]


def case_3_6(rng):
    p, alpha, ped = rng.uniform(0, 600, 2), rng.uniform(0.3, 3), rng.normal(size=3)
    return translation_error_3_6(p, alpha, ped), np.r_[p, -np.log(alpha)] - ped


def case_3_22(rng):
    z, g, e, W, dt = rng.uniform(1, 5), rng.uniform(0, 1), rng.normal(size=3), \
        rng.normal(size=3), 1e-3
    return np.array([depth_update(z, g, e, W, dt)]), np.array([z + g * e @ W * dt])


def case_3_38(rng):
    A, m, R = A_matrix(rng), m_point(rng), rotation(rng)
    alpha, e, ped, w, s = rng.uniform(0.3, 3), rng.normal(size=3), rng.normal(size=3), \
        rng.normal(size=3), rng.normal(size=3)
    K_v, z = rng.uniform(1, 20, 3), rng.uniform(0.2, 5)
    L = L_v_3_18(A, m)
    v = -R.T @ np.linalg.solve(L, K_v * e - z * ped) / alpha - skew(w) @ s  # (3-38)
    return linear_velocity_3_38(R, L, alpha, e, ped, K_v, z, w, s), v


def case_3_40(rng):
    A, m, R = A_matrix(rng), m_point(rng), rotation(rng)
    s, alpha, G, w, e = rng.normal(size=3), rng.uniform(0.3, 3), rng.uniform(0, 1, 3), \
        rng.normal(size=3), rng.normal(size=3)
    L = L_v_3_18(A, m)
    s_dot = -alpha * np.diag(G) @ skew(w) @ R.T @ L.T @ e  # (3-40)
    return patch_point_update_3_40(s, alpha, G, w, R, L, e, 1e-3), s + s_dot * 1e-3


def case_4_54(rng):
    R, mp = rotation(rng), m_point(rng)
    zr, e, med, w, s = rng.uniform(0.3, 3), rng.normal(size=3), rng.normal(size=3), \
        rng.normal(size=3), rng.normal(size=3)
    K_v, z = rng.uniform(1, 20, 3), rng.uniform(0.2, 5)
    L = np.array([[1.0, 0, -mp[0]], [0, 1.0, -mp[1]], [0, 0, 1.0]])  # (4-51)
    v = -zr * R.T @ np.linalg.solve(L, K_v * e - z * med) - np.cross(w, s)  # (4-54)
    return linear_velocity_4_54(zr, R, mp, e, med, K_v, z, w, s), v


def case_5_37(rng):
    beta, me, md = rng.uniform(0.3, 3), m_point(rng), m_point(rng)
    me[2], md[2] = rng.normal(), rng.uniform(0.3, 3)  # ln z / L; z_d / z*
    e, rho_dot, w = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    K_v, z = rng.uniform(1, 20, 3), rng.uniform(0.2, 5)
    m1, m2, d1, d2 = me[0], me[1], md[0], md[1]
    L_v = np.array([[1.0, 0, -m1], [0, 1.0, -m2], [0, 0, 1.0]])  # (5-33)
    L_vd = np.array([[1.0, 0, -d1], [0, 1.0, -d2], [0, 0, 1.0]])
    L_vw = np.array([[m1 * m2, -1 - m1 ** 2, m2], [1 + m2 ** 2, -m1 * m2, -m1], [-m2, m1, 0]])
    W = L_vw @ w - (1.0 / md[2]) * L_vd @ rho_dot
    v = np.linalg.solve(L_v, K_v * e + z * W) / beta  # (5-37) with 1/beta_i
    got, gW = linear_velocity_5_37(beta, me, md, e, rho_dot, w, K_v, z)
    return np.r_[got, gW], np.r_[v, W]


def case_6_33_6_36(rng):
    ratio, m, ms = rng.uniform(0.3, 3), m_point(rng), m_point(rng)
    K_v, K_w, q = rng.uniform(0.5, 5), rng.uniform(0.5, 5), unit_q(rng)
    e = translation_error_6_37(ratio, m, ms)
    return np.r_[e, twist_6_33_6_36(K_v, e, K_w, q)], \
        np.r_[ratio * m - ms, K_v * (ratio * m - ms), -K_w * q[1:]]  # (6-37), (6-36), (6-33)


def case_7_25_7_35(rng):
    p, alpha, q = rng.uniform(0, 300, 2), rng.uniform(0.3, 3), unit_q(rng)
    K_w, K_v, e = rng.uniform(1, 100, 3), rng.uniform(0.001, 5, 3), rng.normal(size=3)
    phi = [rng.normal(size=n) for n in N_PARAMETERS]
    w = -K_w * q[1:]  # (7-25)
    u, v = p
    vc3 = (K_v[2] * e[2] + np.array(regressor_row3(u, v, *w)) @ phi[2]) / alpha  # (7-35)
    vc2 = (K_v[1] * e[1] + np.array(regressor_row2(u, v, alpha, *w, vc3)) @ phi[1]) / alpha
    vc1 = (K_v[0] * e[0] + np.array(regressor_row1(u, v, alpha, *w, vc2, vc3)) @ phi[0]) / alpha
    got_w = rotation_law_7_25(K_w, q)
    got_v = translation_law_7_35(p, alpha, got_w, e, K_v, *phi)[0]
    return np.r_[got_v, got_w], np.r_[vc1, vc2, vc3, w]


CASES = [case_3_5_sign, case_3_6, case_3_19, case_3_21, case_3_22, case_3_38, case_3_40,
         case_4_54, case_5_37, case_6_33_6_36, case_7_25_7_35]


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.__name__.removeprefix("case_"))
def test_law_equals_its_printed_equation(case):
    rng = np.random.default_rng(zlib.crc32(case.__name__.encode()))
    worst = 0.0
    for _ in range(N_DRAWS):
        got, want = case(rng)
        worst = max(worst, float(np.abs(got - want).max() / max(1.0, np.abs(want).max())))
    assert worst <= 1e-12, worst
