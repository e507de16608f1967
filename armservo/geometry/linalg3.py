"""3-vectors and 3x3 matrices, and small dense products: the kernels every module shares.

Numba's ``@`` calls BLAS, whose call costs more than the arithmetic at these sizes. The
fixed-size results are values (:mod:`armservo._values`): no heap allocation in a kernel.

One tolerance decides singularity everywhere: :data:`SINGULAR_TOL`.
"""

from __future__ import annotations

import math

import numpy as np

from armservo._jit import kernel
from armservo._values import mat3, vec3, vec3_of

__all__ = ["SINGULAR_TOL", "dot", "mv", "mm", "outer", "rows_mv", "rows_dot", "cross", "skew",
           "det3", "adjugate", "relative_volume", "is_singular", "inverse3", "unit",
           "all_finite", "abs_max", "sum_squares", "within", "matvec"]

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
    return vec3(M[0, 0] * x[0] + M[0, 1] * x[1] + M[0, 2] * x[2],
                M[1, 0] * x[0] + M[1, 1] * x[1] + M[1, 2] * x[2],
                M[2, 0] * x[0] + M[2, 1] * x[1] + M[2, 2] * x[2])


@kernel
def mm(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A B`` of two 3x3 matrices (row ``r`` is ``B^T a_r``)."""
    return mat3(mv(B.T, A[0]), mv(B.T, A[1]), mv(B.T, A[2]))


@kernel
def outer(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a b^T`` of two 3-vectors (numba's ``np.outer`` is slow on 3 elements)."""
    b = vec3_of(b)
    return mat3(a[0] * b, a[1] * b, a[2] * b)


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
    return vec3(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0])


@kernel
def skew(k: np.ndarray) -> np.ndarray:
    """``[k]x`` of (2-10): ``skew(a) @ b == cross(a, b)``."""
    return mat3(vec3(0.0, -k[2], k[1]), vec3(k[2], 0.0, -k[0]), vec3(-k[1], k[0], 0.0))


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
    C = M.T  # the columns of M as rows
    return mat3(cross(C[1], C[2]), cross(C[2], C[0]), cross(C[0], C[1]))


@kernel
def relative_volume(M: np.ndarray) -> float:
    """``|det M| / (|m1| |m2| |m3|)`` in [0, 1] (0 for a zero column, NaN for NaN)."""
    C = M.T
    s = math.sqrt(dot(C[0], C[0]) * dot(C[1], C[1]) * dot(C[2], C[2]))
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
    """``v / |v|`` of a 3-vector."""
    return vec3_of(v) / math.sqrt(dot(v, v))


@kernel
def all_finite(x: np.ndarray) -> bool:
    """Whether every element of an array or a value is finite (no NaN, no inf)."""
    flat = x.ravel()
    for i in range(flat.size):
        if not math.isfinite(flat[i]):
            return False
    return True


@kernel
def abs_max(x: np.ndarray) -> float:
    """``max |x_k|`` over the elements of an array or a value (NaN propagates)."""
    flat = x.ravel()
    big = 0.0
    for i in range(flat.size):
        a = abs(flat[i])
        if math.isnan(a):
            return a
        big = max(big, a)
    return big


@kernel
def sum_squares(x: np.ndarray) -> float:
    """``sum x_k^2`` over the elements of an array or a value."""
    flat = x.ravel()
    total = 0.0
    for i in range(flat.size):
        total += flat[i] * flat[i]
    return total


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
