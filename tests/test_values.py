"""The kernels' small values (armservo._values): numpy's results, typed errors, and no
heap allocation."""

import json
import os
import subprocess
import sys

import numba
import numpy as np
import pytest

from armservo._values import array_of, eye3, mat3, mat3_of, quat, vec3, vec3_of, vec4, vec4_of

RNG = np.random.default_rng(7)
a, b = RNG.normal(size=3), RNG.normal(size=3)
M, N = RNG.normal(size=(3, 3)), RNG.normal(size=(3, 3))
q = RNG.normal(size=4)


@numba.njit
def _arithmetic(a, b, M, N, q, s):
    x, y, X, Y, Q = vec3_of(a), vec3_of(b), mat3_of(M), mat3_of(N), vec4_of(q)
    return (x + y, x - y, x * y, x / y, s * x, x * s, x / s, -x, +x,
            a + y, x - b, M * Y, X - N, X + Y * s, -X,
            Q[1:], Q[:3], Q * 2.0, quat(s, x), vec4(1.0, 2.0, 3.0, s),
            X.T, X[1], X[2, 0], X[:, 1], X.ravel(), x.copy(), eye3(),
            mat3(x, b, vec3(1.0, 2.0, s)), x[2], len(Q), X.shape, array_of(X))


def _expected(a, b, M, N, q, s):
    return (a + b, a - b, a * b, a / b, s * a, a * s, a / s, -a, a,
            a + b, a - b, M * N, M - N, M + N * s, -M,
            q[1:], q[:3], q * 2.0, np.r_[s, a], np.array([1.0, 2.0, 3.0, s]),
            M.T, M[1], M[2, 0], M[:, 1], M.ravel(), a, np.eye(3),
            np.array([a, b, [1.0, 2.0, s]]), a[2], 4, (3, 3), M)


def test_values_compute_what_numpy_computes():
    got, want = _arithmetic(a, b, M, N, q, 0.7), _expected(a, b, M, N, q, 0.7)
    assert len(got) == len(want) == 32
    for k, (g, w) in enumerate(zip(got, want, strict=True)):
        if isinstance(w, tuple | int | float):
            assert g == w, k
            continue
        assert isinstance(g, np.ndarray) and g.dtype == np.float64, k  # boxed to ndarray
        assert g.shape == w.shape, k
        np.testing.assert_array_equal(g, w, err_msg=str(k))


def test_division_by_zero_is_ieee_as_for_arrays():
    @numba.njit
    def f(a):
        return vec3_of(a) / 0.0

    r = f(np.array([1.0, -1.0, 0.0]))
    assert r[0] == np.inf and r[1] == -np.inf and np.isnan(r[2])


@numba.njit
def _store(out1, out2, out3, x, X):
    out1[1:4] = x
    out2[2] = x
    out3[1] = X
    out3[0, :, 2] = x


def test_values_store_into_arrays():
    out1, out2, out3 = np.zeros(5), np.zeros((3, 3)), np.zeros((2, 3, 3))
    x, X = vec3(1.0, 2.0, 3.0), mat3(vec3(1.0, 2.0, 3.0), vec3(4.0, 5.0, 6.0),
                                    vec3(7.0, 8.0, 9.0))
    _store(out1, out2, out3, x, X)
    np.testing.assert_array_equal(out1, [0, 1, 2, 3, 0])
    np.testing.assert_array_equal(out2[2], [1, 2, 3])
    np.testing.assert_array_equal(out3[1], np.arange(1.0, 10.0).reshape(3, 3))
    np.testing.assert_array_equal(out3[0, :, 2], [1, 2, 3])


def test_mismatched_sizes_and_a_partial_column_are_errors():
    @numba.njit
    def short(out, a):
        out[0:2] = vec3_of(a)

    @numba.njit
    def partial_column(M):
        return mat3_of(M)[1:, 0]

    @numba.njit
    def mixed(a, b):
        return vec3_of(a) + b

    with pytest.raises(ValueError, match="3 elements"):
        mixed(a, np.ones(4))  # numpy does not broadcast (3,) with (4,) either
    out = np.zeros(4)
    with pytest.raises(ValueError, match="another size"):
        short(out, a)
    assert not out.any()  # nothing written
    with pytest.raises(IndexError, match=r"M\[:, k\]"):
        partial_column(M)


_COUNT = r"""
import json, numpy as np, numba
from numba.core.runtime import rtsys
from armservo.control.base import angular_velocity_3_19, minimal_error_quaternion
from armservo.control.quaternion_tracking import (interaction_3_18, linear_velocity_3_21,
                                                   translation_error_3_6)
from armservo.geometry.homography.decomposition import known_normal_2_4
from armservo.geometry.linalg3 import cross, inverse3, mm, mv, outer, skew
from armservo.geometry.projective import hartley_transform, projective_basis
from armservo.geometry.rotations import (error_quaternion_3_5, quaternion_2_20,
                                         rotation_2_15, theta_u)

@numba.njit
def chapter_3(R, A, m, m_ref, basis, H, K, w_d, q_d, p_ed, n):
    s = 0.0
    for _ in range(n):
        q = quaternion_2_20(R)
        qt = minimal_error_quaternion(q, q_d)
        w = angular_velocity_3_19(K, qt, w_d)
        L = interaction_3_18(A, m[0])
        e = translation_error_3_6(m[0], 1.1, p_ed)
        v, W = linear_velocity_3_21(L, m[0], 1.1, e, p_ed, w, K, 0.5)
        st, H1, R1, t1 = known_normal_2_4(H, basis[2], basis[0], basis[1], m_ref)
        T = hartley_transform(m)
        st2, B = projective_basis(m)
        X = mm(inverse3(rotation_2_15(qt)), outer(v, W) + skew(w)) + T + B + R1 + H1
        s += X[0, 0] + theta_u(error_quaternion_3_5(q, q_d))[1] + mv(X, cross(v, t1))[2]
    return s

rng = np.random.default_rng(3)
th = 0.4
R = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1.0]])
A = np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]])
m = np.c_[rng.normal(size=(4, 2)) * 0.1, np.ones(4)]
basis, K = np.eye(3), np.array([1.0, 2.0, 3.0])
args = (R, A, m, m.copy(), basis, R.copy(), K, K * 0.1, np.array([1.0, 0, 0, 0]),
        np.array([1.0, 2.0, 0.1]))
chapter_3(*args, 1)
a0 = rtsys.get_allocation_stats().alloc
chapter_3(*args, 1000)
allocations = rtsys.get_allocation_stats().alloc - a0
s0 = rtsys.get_allocation_stats()
for _ in range(1000):  # values boxed to ndarrays, then dropped
    Rq = rotation_2_15(np.array([0.5, 0.5, 0.5, 0.5]))
del Rq
s1 = rtsys.get_allocation_stats()
print(json.dumps({"allocations": allocations,
                  "live": (s1.alloc - s1.free) - (s0.alloc - s0.free)}))
"""


def test_the_chapter_3_kernels_allocate_nothing():
    """Quaternions, rotations, the interaction matrix, (3-19), (3-21), the known-normal
    reconstruction and the 4-point basis, 1,000 times in a loop: no heap allocation (the
    10 array arguments' wrappers of the one call from Python are the only ones); and a
    value returned to Python is freed with its ndarray."""
    env = dict(os.environ, NUMBA_NRT_STATS="1")
    r = subprocess.run([sys.executable, "-c", _COUNT], env=env, capture_output=True,
                       text=True, check=True, timeout=600)
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["allocations"] == 10, out
    assert out["live"] == 0, out  # a boxed value is freed with its ndarray
