"""The linear parameterization (7-34) of Chapter 7's open-loop terms, derived in-house.

Appendix G is damaged: ``scripts/derive_ch7_regressor.py`` derives the parameterization
with sympy and ``--check`` verifies the functions below symbolically. One regressor entry
per monomial of the measurable signals: ``n1 = 15``, ``n2 = 13``, ``n3 = 5`` (the text's
20/15/5 split some of the coefficients into sums). ``Y3`` and ``phi3`` are the text's up
to order and signs. The rows are plain arithmetic: the laws compile them
(:mod:`armservo.control.uncalibrated`), the derivation script evaluates them on symbols.
"""

from __future__ import annotations

import numpy as np

from armservo.errors import CameraParameterError
from armservo.geometry.camera import as_scalar, validate_intrinsics

__all__ = ["PIXEL_DEGREES", "N_PARAMETERS", "regressor_row1", "regressor_row2",
           "regressor_row3", "true_parameters", "true_parameters_symbols", "open_loop_terms"]

# pixel degree (in u, v) of each regressor entry: the printed Gamma scales as 100^-degree
PIXEL_DEGREES = (
    (1, 0, 0, 2, 1, 1, 0, 2, 2, 1, 1, 0, 1, 1, 0),
    (1, 0, 2, 1, 0, 2, 2, 1, 1, 0, 1, 1, 0),
    (1, 0, 1, 1, 0),
)
N_PARAMETERS = tuple(len(d) for d in PIXEL_DEGREES)  # (15, 13, 5)


def regressor_row1(u, v, alpha, w1, w2, w3, vc2, vc3) -> tuple:
    """``Y1(alpha_i, u_i, v_i, w_c, v_c2, v_c3)`` of (7-34), 15 entries."""
    return (alpha * u * vc3, alpha * vc3, alpha * vc2,
            u * v * w1, u * w1, v * w1, w1,
            u * u * w2, u * v * w2, u * w2, v * w2, w2,
            u * w3, v * w3, w3)


def regressor_row2(u, v, alpha, w1, w2, w3, vc3) -> tuple:
    """``Y2(alpha_i, u_i, v_i, w_c, v_c3)`` of (7-34), 13 entries."""
    return (alpha * v * vc3, alpha * vc3,
            v * v * w1, v * w1, w1,
            u * v * w2, v * v * w2, u * w2, v * w2, w2,
            u * w3, v * w3, w3)


def regressor_row3(u, v, w1, w2, w3) -> tuple:
    """``Y3(u_i, v_i, w_c)`` of (7-34), 5 entries (the text's Y3, reordered)."""
    return (v * w1, w1, u * w2, v * w2, w2)


def true_parameters_symbols(a11, a12, a13, a22, a23, z_star) -> tuple[tuple, tuple, tuple]:
    """``phi1, phi2, phi3`` of (7-34) from the elements of ``A`` and ``z_i*``.

    Plain arithmetic, so it also evaluates on sympy symbols (the derivation script's
    check). For ground truth and initialization only: the controller never calls it.
    """
    z, p, q = z_star, a11 * a22, a11 * a11 * a22
    c = a12 * a23 - a13 * a22
    phi1 = (1 / a11, -a13 / a11, -a12 / a11,
            z / p, -a23 * z / p, -a13 * z / p, z * (a12 * a22 + a13 * a23) / p,
            -z / (a11 * a11), a12 * z / q, -z * (a12 * a23 - 2 * a13 * a22) / q,
            -a12 * a13 * z / q, -z * (a11 * a11 * a22 - a12 * a13 * a23 + a13 * a13 * a22) / q,
            -a12 * z / (a11 * a11), z * (a11 * a11 + a12 * a12) / q,
            -z * (a11 * a11 * a23 + a12 * a12 * a23 - a12 * a13 * a22) / q)
    r = a11 * a22 * a22
    phi2 = (1 / a22, -a23 / a22,
            z / (a22 * a22), -2 * a23 * z / (a22 * a22), z * (a22 * a22 + a23 * a23) / (a22 * a22),
            -z / p, a12 * z / r, a23 * z / p, -z * (2 * a12 * a23 - a13 * a22) / r,
            a23 * z * c / r,
            -z / a11, a12 * z / p, -z * c / p)
    phi3 = (-z / a22, a23 * z / a22, z / a11, -a12 * z / p, z * c / p)
    return phi1, phi2, phi3


def true_parameters(A: np.ndarray, z_star: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Numerical ``phi1, phi2, phi3`` of (7-34) (ground truth: checks, initialization).

    Parameters
    ----------
    A : numpy.ndarray, shape (3, 3)
    z_star : float
        Depth ``z_i*`` of the controlled feature in the reference frame, m.

    Raises
    ------
    CameraParameterError
        Bad ``A`` or ``z_star``.
    """
    A = validate_intrinsics(A)
    z_star = as_scalar(z_star, "z_star", error=CameraParameterError)
    return tuple(np.array(x, float) for x in true_parameters_symbols(
        A[0, 0], A[0, 1], A[0, 2], A[1, 1], A[1, 2], z_star))


def open_loop_terms(A: np.ndarray, z_star: float, u: float, v: float, alpha: float,
                    w_c: np.ndarray, v_c: np.ndarray) -> np.ndarray:
    """The open-loop terms ``Y_k phi_k`` computed directly from (7-23) (for tests).

    Returns ``[z*/a11 e1_dot + alpha v_c1, z*/a22 e2_dot + alpha v_c2, z* e3_dot +
    alpha v_c3]`` with ``z* e_dot = -alpha A_e v_c + z* A_e (A^-1 p)^x w_c`` (7-23).
    """
    A = np.asarray(A, float)
    Ae = A.copy()
    Ae[0, 2] -= u
    Ae[1, 2] -= v  # A_e of (7-23)
    m = np.linalg.solve(A, np.array([u, v, 1.0]))
    zed = -alpha * Ae @ v_c + z_star * Ae @ np.cross(m, w_c)  # (7-23)
    return np.array([zed[0] / A[0, 0], zed[1] / A[1, 1], zed[2]]) + alpha * np.asarray(v_c)
