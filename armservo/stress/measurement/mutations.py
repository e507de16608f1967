"""Mutations of a valid argument, by kind: pixels, points, matrices, intrinsics, scalars,
times and resolutions (wrong types and shapes, NaN, inf, huge or tiny values, degenerate
point sets, singular or non-triangular ``A``, times far outside the desired sequence)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["mutations_of", "mutate"]

_ARRAY_MUTATIONS = ("same", "list", "tuple", "float32", "int", "strided", "noise", "string",
                    "str_array", "ragged", "complex", "complex_zero", "object", "bool", "none",
                    "scalar", "flat", "3d", "transposed", "extra_col", "homogeneous", "empty",
                    "drop_row", "add_row", "nan", "inf", "-inf", "huge", "big", "large",
                    "huge_all", "large_all", "tiny_all", "zeros", "duplicate", "collinear",
                    "behind", "negate", "dict")
_MATRIX_MUTATIONS = ("singular", "scaled", "scaled_down", "identity", "rank1")
_INTRINSICS_MUTATIONS = ("lower", "neg_focal", "zero_focal", "a33", "tiny_focal",
                         "huge_focal", "skew_huge")
_SCALAR_MUTATIONS = ("same", "nan", "inf", "-inf", "neg", "zero", "string", "num_string",
                     "none", "bool", "array1", "array0", "complex", "float32", "int",
                     "huge", "tiny", "list")
_TIME_EXTRA = ("far_future", "far_past", "huge_future", "end", "start")
_RESOLUTION_MUTATIONS = ("same", "list", "float", "fraction", "zero", "negative", "nan",
                         "inf", "string", "short", "long", "none", "bool", "huge")


def _mutate_array(x: np.ndarray, kind: str, how: str, rng: np.random.Generator):
    """A mutation of the valid array ``x`` (the argument of kind ``kind``)."""
    if how == "same":
        return x.copy()
    if how == "list":
        return x.tolist()
    if how == "tuple":
        return tuple(map(tuple, x)) if x.ndim == 2 else tuple(x)
    if how == "float32":
        return x.astype(np.float32)
    if how == "int":
        return np.round(x).astype(np.int64)
    if how == "strided":
        return np.repeat(x, 2, axis=0)[::2]
    if how == "noise":
        return x + rng.normal(scale=1e-6 * (1.0 + np.abs(x).max()), size=x.shape)
    if how == "string":
        return "not a measurement"
    if how == "str_array":
        return x.astype(str)
    if how == "ragged":
        rows = x.tolist() if x.ndim == 2 else [x.tolist()]
        return [rows[0], rows[-1][:-1]] + rows[1:-1]
    if how == "complex":
        return x + 1j
    if how == "complex_zero":
        return x.astype(complex)
    if how == "object":
        return x.astype(object)
    if how == "bool":
        return x > x.mean()
    if how == "none":
        return None
    if how == "scalar":
        return float(x.ravel()[0])
    if how == "flat":
        return x.ravel()
    if how == "3d":
        return x[None]
    if how == "transposed":
        return x.T.copy()
    if how in ("extra_col", "homogeneous"):
        col = np.full((x.shape[0], 1) if x.ndim == 2 else (1,), 1.0 if how == "homogeneous"
                      else 2.0)
        return np.hstack((x, col)) if x.ndim == 2 else np.concatenate((x, col))
    if how == "empty":
        return x[:0].copy()
    if how == "drop_row":
        return x[:-1].copy()
    if how == "add_row":
        return np.concatenate((x, x[-1:] * 1.01 + 0.1))
    if how == "dict":
        return {"p": x}
    y = x.astype(float).copy()
    flat = y.reshape(-1)
    k = int(rng.integers(flat.size)) if flat.size else 0
    if how in ("nan", "inf", "-inf", "huge", "big", "large"):
        flat[k] = {"nan": np.nan, "inf": np.inf, "-inf": -np.inf, "huge": 1e300,
                   "big": 3e14, "large": 1e11}[how]  # large: inside the accepted range
        return y
    if how == "huge_all":
        return y * 1e200
    if how == "large_all":
        return y * 1e5
    if how == "tiny_all":
        return y * 1e-300
    if how == "zeros":
        return np.zeros_like(y)
    if how == "negate":
        return -y
    if y.ndim != 2 or y.shape[0] < 3:
        return y
    i = int(rng.integers(1, y.shape[0]))
    if how == "duplicate":
        y[i] = y[0]
    elif how == "collinear":  # three points on the line of the first two
        y[2] = y[0] + 0.5 * (y[1] - y[0])
        y[i] = y[0] + 2.0 * (y[1] - y[0])
    elif how == "behind":
        if kind == "pixels":  # mirrored through the principal point: a point behind
            y[i] = 2.0 * np.array([320.0, 240.0]) - y[i]
        else:
            y[i, 2] = -y[i, 2]
    return y


def _mutate_matrix(x: np.ndarray, how: str, rng: np.random.Generator):
    if how == "singular":
        y = x.copy()
        y[2] = y[0] + y[1]
        return y
    if how == "scaled":
        return x * 1e6
    if how == "scaled_down":
        return x * 1e-6
    if how == "identity":
        return np.eye(3)
    if how == "rank1":
        return np.outer(x[0], x[1])
    return _mutate_array(x, "matrix", how, rng)


def _mutate_intrinsics(A: np.ndarray, how: str, rng: np.random.Generator):
    if how not in _INTRINSICS_MUTATIONS:
        return _mutate_matrix(A, how, rng)
    B = A.copy()
    if how == "lower":
        B[1, 0] = 1.0
    elif how == "neg_focal":
        B[1, 1] = -B[1, 1]
    elif how == "zero_focal":
        B[0, 0] = 0.0
    elif how == "a33":
        B[2, 2] = 2.0
    elif how == "tiny_focal":
        B[0, 0] = 1e-300
    elif how == "huge_focal":
        B[0, 0] = B[1, 1] = 1e11
    elif how == "skew_huge":
        B[0, 1] = 1e11
    return B


def _mutate_scalar(x: float, kind: str, how: str):
    table = {"same": x, "nan": math.nan, "inf": math.inf, "-inf": -math.inf, "neg": -abs(x),
             "zero": 0.0, "string": "soon", "num_string": str(x), "none": None, "bool": True,
             "array1": np.array([x]), "array0": np.array(x), "complex": complex(x, 1.0),
             "float32": np.float32(x), "int": int(round(x)) or 1, "huge": 1e300,
             "tiny": 1e-300, "list": [x], "far_future": 1e3, "far_past": -1e3,
             "huge_future": 1e12, "end": 3.0, "start": 0.0}
    return table[how]


def _mutate_resolution(r: tuple, how: str):
    table = {"same": r, "list": list(r), "float": (float(r[0]), float(r[1])),
             "fraction": (r[0] + 0.5, r[1]), "zero": (0, r[1]), "negative": (r[0], -r[1]),
             "nan": (math.nan, r[1]), "inf": (math.inf, r[1]), "string": ("640", "480"),
             "short": (r[0],), "long": (r[0], r[1], 3), "none": None, "bool": (True, True),
             "huge": (1e300, r[1])}
    return table[how]


def mutations_of(kind: str) -> tuple[str, ...]:
    if kind in ("pixels", "points", "points3d", "normal", "vector"):
        return _ARRAY_MUTATIONS
    if kind == "matrix":
        return _ARRAY_MUTATIONS + _MATRIX_MUTATIONS
    if kind == "intrinsics":
        return _ARRAY_MUTATIONS + _MATRIX_MUTATIONS + _INTRINSICS_MUTATIONS
    if kind in ("time",):
        return _SCALAR_MUTATIONS + _TIME_EXTRA
    if kind in ("dt", "scalar"):
        return _SCALAR_MUTATIONS
    if kind == "resolution":
        return _RESOLUTION_MUTATIONS
    raise AssertionError(kind)


def mutate(x, kind: str, how: str, rng: np.random.Generator):
    if kind == "intrinsics":
        return _mutate_intrinsics(np.asarray(x, float), how, rng)
    if kind == "matrix":
        return _mutate_matrix(np.asarray(x, float), how, rng)
    if kind in ("pixels", "points", "points3d", "normal", "vector"):
        return _mutate_array(np.asarray(x, float), kind, how, rng)
    if kind == "resolution":
        return _mutate_resolution(x, how)
    return _mutate_scalar(float(x), kind, how)
