"""3-vectors and 3x3 matrices, and small dense products: the kernels every module shares.

Numba's ``@`` calls BLAS, whose call costs more than the arithmetic at these sizes.

One tolerance decides singularity everywhere: :data:`SINGULAR_TOL`.
"""

from __future__ import annotations

import math

import numpy as np

from armservo._jit import kernel

__all__ = ["SINGULAR_TOL", "dot", "mv", "mm", "outer", "rows_mv", "rows_dot", "cross", "skew",
           "det3", "adjugate", "relative_volume", "is_singular", "inverse3", "unit",
           "all_finite", "within", "matvec"]

SINGULAR_TOL = 1e-12
"""A 3x3 matrix ``M`` counts as singular when ``|det M| <= SINGULAR_TOL |m1| |m2| |m3|``
(``m_k`` its columns): the volume of its columns relative to that of a cube of the same
edge lengths. Scale-free, so pixels and normalized coordinates are judged alike."""


@kernel
def dot(a: np.ndarray, b: np.ndarray) -> float:
    """``a . b`` of two 3-vectors (numba's ``@`` calls BLAS, slow on 3 elements)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@kernel
def mv(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``M x`` for a 3x3 ``M`` and a 3-vector ``x``."""
    return np.array((M[0, 0] * x[0] + M[0, 1] * x[1] + M[0, 2] * x[2],
                     M[1, 0] * x[0] + M[1, 1] * x[1] + M[1, 2] * x[2],
                     M[2, 0] * x[0] + M[2, 1] * x[1] + M[2, 2] * x[2]))


@kernel
def mm(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A B`` of two 3x3 matrices."""
    C = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            C[r, c] = A[r, 0] * B[0, c] + A[r, 1] * B[1, c] + A[r, 2] * B[2, c]
    return C


@kernel
def outer(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a b^T`` of two 3-vectors (numba's ``np.outer`` is slow on 3 elements)."""
    C = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            C[r, c] = a[r] * b[c]
    return C


@kernel
def rows_mv(M: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``M x_i`` for every row ``x_i`` of ``X`` (N, 3): ``X @ M.T`` without BLAS."""
    out = np.empty((X.shape[0], 3))
    for i in range(X.shape[0]):
        for r in range(3):
            out[i, r] = M[r, 0] * X[i, 0] + M[r, 1] * X[i, 1] + M[r, 2] * X[i, 2]
    return out


@kernel
def rows_dot(X: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``x_i . v`` for every row of ``X`` (N, 3): ``X @ v`` without BLAS."""
    out = np.empty(X.shape[0])
    for i in range(X.shape[0]):
        out[i] = X[i, 0] * v[0] + X[i, 1] * v[1] + X[i, 2] * v[2]
    return out


@kernel
def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` of two 3-vectors."""
    return np.array((a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]))


@kernel
def skew(k: np.ndarray) -> np.ndarray:
    """``[k]x`` of (2-10): ``skew(a) @ b == cross(a, b)``."""
    return np.array(((0.0, -k[2], k[1]), (k[2], 0.0, -k[0]), (-k[1], k[0], 0.0)))


@kernel
def det3(M: np.ndarray) -> float:
    """Determinant of a 3x3 matrix, ``m1 . (m2 x m3)`` on its rows."""
    return M[0, 0] * (M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]) \
        - M[0, 1] * (M[1, 0] * M[2, 2] - M[1, 2] * M[2, 0]) \
        + M[0, 2] * (M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0])


@kernel
def adjugate(M: np.ndarray) -> np.ndarray:
    """``adj(M)`` with ``adj(M) M = det(M) I``: its rows are the cross products of the
    columns of ``M``."""
    out = np.empty((3, 3))
    out[0] = cross(M[:, 1], M[:, 2])
    out[1] = cross(M[:, 2], M[:, 0])
    out[2] = cross(M[:, 0], M[:, 1])
    return out


@kernel
def relative_volume(M: np.ndarray) -> float:
    """``|det M| / (|m1| |m2| |m3|)`` in [0, 1] (0 for a zero column, NaN for NaN)."""
    s = math.sqrt(dot(M[:, 0], M[:, 0]) * dot(M[:, 1], M[:, 1]) * dot(M[:, 2], M[:, 2]))
    if s == 0.0:
        return 0.0
    return abs(det3(M)) / s


@kernel
def is_singular(M: np.ndarray) -> bool:
    """Whether ``M`` is singular by :data:`SINGULAR_TOL` (also True for NaN)."""
    return not relative_volume(M) > SINGULAR_TOL


@kernel
def inverse3(M: np.ndarray) -> np.ndarray:
    """``M^-1 = adj(M) / det(M)``; check :func:`is_singular` first."""
    return adjugate(M) / det3(M)


@kernel
def unit(v: np.ndarray) -> np.ndarray:
    """``v / |v|``."""
    return v / math.sqrt(dot(v, v))


@kernel
def all_finite(x: np.ndarray) -> bool:
    """Whether every element of an array is finite (no NaN, no inf)."""
    for v in x.ravel():
        if not math.isfinite(v):
            return False
    return True


@kernel
def within(a: np.ndarray, bound: float) -> bool:
    """Whether every entry of the vector ``a`` is in ``[-bound, bound]`` (False for NaN)."""
    for i in range(a.shape[0]):
        if not -bound <= a[i] <= bound:
            return False
    return True


@kernel
def matvec(A: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``y = A x`` of a small matrix, in place; returns ``y``."""
    for r in range(A.shape[0]):
        s = 0.0
        for c in range(A.shape[1]):
            s += A[r, c] * x[c]
        y[r] = s
    return y
