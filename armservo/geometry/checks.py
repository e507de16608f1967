"""The one conversion every measurement goes through: array-likes to checked floats.

Every public entry point of :mod:`armservo.geometry` and :mod:`armservo.control` converts
its array-likes once with :func:`as_array` (or its shape policies :func:`as_points`,
:func:`as_pixels`, :func:`as_matrix3`, :func:`as_vector`, :func:`as_scalar`) and
raises a typed error, never a bare ``ValueError`` or a silent NaN:

- real numbers only: ``int``, ``unsigned`` and ``float`` dtypes (and lists of them).
  Booleans (a mask passed by mistake), complex numbers (a discarded imaginary part),
  strings, objects and ragged lists are refused;
- the expected shape; pixels are ``(N, 2)``, or homogeneous ``(N, 3)`` rows whose last
  column is 1 (as :func:`~armservo.geometry.homography.check_features` has always
  taken them), anything else is refused;
- finite values of a bounded magnitude: :data:`COORDINATE_LIMIT` for coordinates
  (pixels, normalized coordinates, points, normals), :data:`MATRIX_LIMIT` for matrices
  known up to scale (homographies, whose determinant must stay finite).

Malformed input raises :class:`~armservo.errors.InvalidMeasurementError` (intrinsics:
:class:`~armservo.errors.CameraParameterError`); well-formed input that the geometry
cannot use raises the more specific errors (insufficient or degenerate features,
points behind the camera, no valid decomposition).
"""

from __future__ import annotations

import math

import numpy as np

from armservo.errors import InvalidMeasurementError

__all__ = ["COORDINATE_LIMIT", "MATRIX_LIMIT", "HOMOGENEOUS_TOL", "as_array", "as_points",
           "as_pixels", "as_matrix3", "as_vector", "as_scalar", "as_index"]

COORDINATE_LIMIT = 1e12
"""Largest magnitude accepted for a coordinate: pixels (a vanishing point 1e-9 rad off the
image plane is still inside), normalized coordinates, points in metres, normals. Beyond
it the products of the 3x3 algebra lose every significant digit."""

MATRIX_LIMIT = 1e100
"""Largest magnitude accepted for an entry of a matrix known up to scale (a homography):
products of three entries (a determinant) stay finite."""

HOMOGENEOUS_TOL = 1e-9
"""An ``(N, 3)`` row is a homogeneous pixel ``(u, v, 1)`` when ``|w - 1| <= HOMOGENEOUS_TOL``."""


# --- the boundary conversion ------------------------------------------------------------
_F64 = np.dtype(np.float64)


def _max_abs(a: np.ndarray):
    """``max |a|`` of a non-empty array (NaN if it holds a NaN)."""
    return np.maximum.reduce(np.abs(a), axis=None)


def _unmasked(x: np.ma.MaskedArray, name: str, error: type[Exception]) -> np.ndarray:
    """The data of a masked array with nothing masked; a masked entry is refused (a
    missing feature is not a measurement): the error names the points (rows, from 1)."""
    mask = np.ma.getmaskarray(x)
    if not mask.any():
        return np.ma.getdata(x)
    if mask.ndim >= 2:
        rows = np.flatnonzero(mask.reshape(mask.shape[0], -1).any(axis=1)) + 1
        where = f"points {rows.tolist()} (rows, from 1) are masked"
    elif mask.ndim == 1:
        where = f"entries {(np.flatnonzero(mask) + 1).tolist()} (from 1) are masked"
    else:
        where = "the value is masked"
    raise error(f"{name}: {where}: a missing feature is not a measurement (pass only the "
                f"points seen, or unmask them)")


def as_array(x, name: str, *, ndim: int | None = None, limit: float = COORDINATE_LIMIT,
             error: type[Exception] = InvalidMeasurementError) -> np.ndarray:
    """An array-like as a C-contiguous float64 array of finite, bounded real numbers.

    Parameters
    ----------
    x : array_like
        Numbers of an ``int``, ``unsigned`` or ``float`` dtype, or nested lists of them.
    name : str
        Named in the error message.
    ndim : int, optional
        Required number of dimensions.
    limit : float
        Largest magnitude accepted (:data:`COORDINATE_LIMIT`, :data:`MATRIX_LIMIT`).
    error : type
        The error raised (an :class:`~armservo.errors.ArmservoError`).

    Returns
    -------
    numpy.ndarray
        ``x`` itself when it already is such an array.

    Raises
    ------
    InvalidMeasurementError
        (or ``error``) Strings, objects, booleans, complex numbers, ragged lists, the wrong
        number of dimensions, NaN, inf or a magnitude above ``limit``; a masked array with
        masked entries (the message names the points).
    """
    if type(x) is np.ndarray and x.dtype is _F64:
        a = x
    else:
        if isinstance(x, np.ma.MaskedArray):  # np.asarray would drop the mask
            x = _unmasked(x, name, error)
        try:
            a = np.asarray(x)
        except (TypeError, ValueError, OverflowError) as exc:  # ragged nested lists
            raise error(f"{name}: expected an array of numbers, got {type(x).__name__}: "
                        f"{exc}") from exc
        if a.dtype.kind not in "fiu":
            raise error(f"{name}: expected real numbers, got {type(x).__name__} of dtype "
                        f"{a.dtype}")
        a = a.astype(np.float64)
    if ndim is not None and a.ndim != ndim:
        raise error(f"{name}: expected {ndim} dimension(s), got shape {a.shape}")
    if a.size:
        big = float(_max_abs(a))
        if not big <= limit:
            if not math.isfinite(big):
                raise error(f"{name}: NaN or inf in the measurements")
            raise error(f"{name}: magnitude {big:.3g} out of range (> {limit:.3g})")
    return a if a.flags.c_contiguous else np.ascontiguousarray(a)


def as_points(x, n_cols: int, name: str, *, rows: int | None = None,
              homogeneous: bool = False, limit: float = COORDINATE_LIMIT,
              error: type[Exception] = InvalidMeasurementError) -> np.ndarray:
    """An array-like as a contiguous ``(N, n_cols)`` float array of finite numbers
    (:func:`as_array`), or a typed error.

    Parameters
    ----------
    x : array_like
    n_cols : int
    name : str
    rows : int, optional
        Required number of rows ``N``.
    homogeneous : bool
        Also accept ``(N, n_cols + 1)`` rows whose last column is 1
        (:data:`HOMOGENEOUS_TOL`), returned without it.
    limit : float
    error : type

    Raises
    ------
    InvalidMeasurementError
        (or ``error``) Non-numeric, boolean, complex, ragged, wrongly shaped, NaN, inf or
        out-of-range input; an extra column that is not 1.
    """
    if type(x) is np.ndarray and x.dtype is _F64 and x.ndim == 2 and x.shape[1] == n_cols \
            and x.shape[0] and x.flags.c_contiguous:  # the fast path of a clean array
        a = x if _max_abs(x) <= limit else as_array(x, name, limit=limit, error=error)
    else:
        a = as_array(x, name, limit=limit, error=error)
        if homogeneous and a.ndim == 2 and a.shape[1] == n_cols + 1:
            if a.shape[0] and not np.abs(a[:, n_cols] - 1.0).max() <= HOMOGENEOUS_TOL:
                raise error(f"{name}: (N, {n_cols + 1}) rows must be homogeneous with a "
                            f"last column of 1, got {a[:, n_cols].tolist()}")
            a = np.ascontiguousarray(a[:, :n_cols])
        if a.ndim != 2 or a.shape[1] != n_cols:
            extra = f" or (N, {n_cols + 1}) with a last column of 1" if homogeneous else ""
            raise error(f"{name}: expected an (N, {n_cols}) array{extra}, got shape {a.shape}")
    if rows is not None and a.shape[0] != rows:
        raise error(f"{name}: expected {rows} rows, got {a.shape[0]}")
    return a


def as_pixels(p, name: str = "pixels", rows: int | None = None) -> np.ndarray:
    """Pixels ``(N, 2)`` (or homogeneous ``(N, 3)`` rows ``(u, v, 1)``) as a contiguous
    ``(N, 2)`` float array: :func:`as_points` with the pixel policy.

    Raises
    ------
    InvalidMeasurementError
        See :func:`as_points`; also a row count other than ``rows``.
    """
    return as_points(p, 2, name, rows=rows, homogeneous=True)


def as_matrix3(M, name: str, *, limit: float = MATRIX_LIMIT,
               error: type[Exception] = InvalidMeasurementError) -> np.ndarray:
    """A 3x3 matrix of finite numbers (:func:`as_points` with three rows).

    Raises
    ------
    InvalidMeasurementError
        (or ``error``) See :func:`as_array`; a shape other than (3, 3).
    """
    return as_points(M, 3, name, rows=3, limit=limit, error=error)


def as_vector(v, n: int, name: str, *, unit: bool = False, limit: float = COORDINATE_LIMIT,
              error: type[Exception] = InvalidMeasurementError) -> np.ndarray:
    """A vector of ``n`` finite numbers (shape ``(n,)``), divided by its norm if ``unit``.

    Raises
    ------
    InvalidMeasurementError
        (or ``error``) See :func:`as_array`; another shape; a zero vector when ``unit``.
    """
    a = as_array(v, name, ndim=1, limit=limit, error=error)
    if a.shape != (n,):
        raise error(f"{name}: expected {n} numbers, got shape {a.shape}")
    if unit:
        norm = np.linalg.norm(a)
        if not norm > 0.0:
            raise error(f"{name}: a direction cannot be zero")
        return a / norm
    return a


def as_scalar(x, name: str, *, positive: bool = False,
              error: type[Exception] = InvalidMeasurementError) -> float:
    """A finite real number as a float (a Python or numpy number, or a 0-d array).

    Raises
    ------
    InvalidMeasurementError
        (or ``error``) Strings, booleans, complex numbers, arrays of one or more
        dimensions, NaN or inf; not positive when ``positive``.
    """
    if type(x) is float:  # the common case, without numpy
        v = x
    else:
        if isinstance(x, np.ma.MaskedArray):
            x = _unmasked(x, name, error)
        try:
            a = np.asarray(x)
        except (TypeError, ValueError, OverflowError) as exc:
            raise error(f"{name} must be a number, got {type(x).__name__}") from exc
        if a.ndim != 0 or a.dtype.kind not in "fiu":
            raise error(f"{name} must be a real number, got {type(x).__name__} "
                        f"{a.dtype} of shape {a.shape}")
        v = float(a)
    if not math.isfinite(v):
        raise error(f"{name} must be finite, got {v}")
    if positive and not v > 0.0:
        raise error(f"{name} must be positive, got {v}")
    return v


def as_index(i, n: int, name: str, error: type[Exception] = InvalidMeasurementError) -> int:
    """An index ``0 <= i < n`` (an integer, not a boolean) as an int.

    Raises
    ------
    InvalidMeasurementError
        (or ``error``) Otherwise.
    """
    if isinstance(i, bool | np.bool_) or not isinstance(i, int | np.integer):
        raise error(f"{name} must be an integer, got {i!r}")
    if not 0 <= int(i) < n:
        raise error(f"{name} {i} out of range 0..{n - 1}")
    return int(i)
