"""Pinhole camera with a full upper-triangular intrinsic matrix A, (2-6)-(2-7), and the
one conversion every measurement goes through.

Camera frame: z along the optical axis, x right, y down. Pixels are (u, v); the image
is ``[0, w] x [0, h]``.

Measurements at the boundary
----------------------------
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
from collections.abc import Sequence

import numpy as np

from armservo._jit import kernel
from armservo.errors import (
    CameraParameterError,
    FeaturesOutOfViewError,
    InvalidMeasurementError,
    PointsBehindCameraError,
)
from armservo.geometry.linalg3 import all_finite
from armservo.status import BEHIND, NONFINITE, OK, OUT_OF_VIEW

__all__ = ["COORDINATE_LIMIT", "MATRIX_LIMIT", "HOMOGENEOUS_TOL", "INTRINSICS_COND_LIMIT",
           "as_array", "as_points", "as_pixels", "as_matrix3", "as_vector", "as_scalar",
           "as_index", "validate_intrinsics", "validate_resolution", "intrinsics_from_angles",
           "PinholeCamera", "project_2_6", "normalize_2_6", "in_image_kernel"]

COORDINATE_LIMIT = 1e12
"""Largest magnitude accepted for a coordinate: pixels (a vanishing point 1e-9 rad off the
image plane is still inside), normalized coordinates, points in metres, normals. Beyond
it the products of the 3x3 algebra lose every significant digit."""

MATRIX_LIMIT = 1e100
"""Largest magnitude accepted for an entry of a matrix known up to scale (a homography):
products of three entries (a determinant) stay finite."""

HOMOGENEOUS_TOL = 1e-9
"""An ``(N, 3)`` row is a homogeneous pixel ``(u, v, 1)`` when ``|w - 1| <= HOMOGENEOUS_TOL``."""

INTRINSICS_COND_LIMIT = 1e12
"""``A`` is singular (for computation) when its condition number exceeds this."""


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


# --- intrinsics --------------------------------------------------------------------------
def validate_intrinsics(A: np.ndarray) -> np.ndarray:
    """Check that ``A`` has the form (2-7) and return it as a float array.

    Raises
    ------
    CameraParameterError
        If ``A`` is not 3x3, numeric and finite, not upper triangular, has a non-positive
        focal term on its diagonal, ``A[2, 2] != 1``, or is singular for computation
        (condition number above :data:`INTRINSICS_COND_LIMIT`).
    """
    A = as_array(A, "A", error=CameraParameterError)
    if A.shape != (3, 3):
        raise CameraParameterError(f"A must be a finite 3x3 matrix, got shape {A.shape}")
    if A[1, 0] != 0.0 or A[2, 0] != 0.0 or A[2, 1] != 0.0:
        raise CameraParameterError(f"A must be upper triangular (2-7), got\n{A}")
    if A[0, 0] <= 0.0 or A[1, 1] <= 0.0:
        raise CameraParameterError(f"A must have a positive diagonal (2-7), got\n{A}")
    if A[2, 2] != 1.0:
        raise CameraParameterError(f"A[2, 2] must be 1 (2-7), got {A[2, 2]}")
    s = np.linalg.svd(A, compute_uv=False)
    if not s[0] <= INTRINSICS_COND_LIMIT * s[2]:
        raise CameraParameterError(f"A is singular (condition number {s[0] / s[2]:.3g} > "
                                   f"{INTRINSICS_COND_LIMIT:.0e}):\n{A}")
    return A


def validate_resolution(resolution) -> tuple[int, int]:
    """``(width, height)`` as two positive integers (integral floats are accepted).

    Raises
    ------
    CameraParameterError
        Otherwise.
    """
    r = as_array(resolution, "resolution", ndim=1, error=CameraParameterError)
    if r.shape != (2,) or not np.all(r == np.round(r)) or not np.all(r > 0):
        raise CameraParameterError(f"resolution must be two positive integers (width, "
                                   f"height), got {resolution!r}")
    return int(r[0]), int(r[1])


def intrinsics_from_angles(alpha: float, beta: float, phi: float, u0: float,
                           v0: float) -> np.ndarray:
    """Intrinsic matrix from focal terms, skew angle and principal point, (2-7).

    Parameters
    ----------
    alpha, beta : float
        Products of the scale factors and the focal length, in pixels.
    phi : float
        Skew angle between the camera axes, rad (pi/2 means no skew).
    u0, v0 : float
        Principal point, pixels.

    Raises
    ------
    CameraParameterError
        Non-numeric or non-finite parameters, or an ``A`` that (2-7) refuses.
    """
    alpha, beta, phi, u0, v0 = (as_scalar(x, name, error=CameraParameterError) for x, name in
                                zip((alpha, beta, phi, u0, v0),
                                    ("alpha", "beta", "phi", "u0", "v0"), strict=True))
    if not 0.0 < phi < math.pi:
        raise CameraParameterError(f"the skew angle phi must lie in (0, pi), got {phi}")
    return validate_intrinsics(
        [
            [alpha, -alpha / math.tan(phi), u0],  # (2-7)
            [0.0, beta / math.sin(phi), v0],
            [0.0, 0.0, 1.0],
        ]
    )


@kernel
def in_image_kernel(p: np.ndarray, width: float, height: float) -> bool:
    """Whether every pixel lies in ``[0, w] x [0, h]`` (False for NaN)."""
    for i in range(p.shape[0]):
        if not (0.0 <= p[i, 0] <= width and 0.0 <= p[i, 1] <= height):
            return False
    return True


@kernel
def project_2_6(A: np.ndarray, X: np.ndarray, width: float, height: float, min_depth: float,
                check_bounds: bool) -> tuple[int, np.ndarray]:
    """Pixels ``p = A m`` (2-6) of points ``X`` in the camera frame, ``m = X / z`` (2-3).

    Returns
    -------
    status : int
        ``OK``, ``NONFINITE``, ``BEHIND`` (``z <= min_depth``) or ``OUT_OF_VIEW``.
    p : numpy.ndarray, shape (N, 2)
    """
    n = X.shape[0]
    p = np.empty((n, 2))
    if not all_finite(X):
        return NONFINITE, p
    for i in range(n):
        z = X[i, 2]
        if not z > min_depth:
            return BEHIND, p
        x, y = X[i, 0] / z, X[i, 1] / z  # (2-3)
        p[i, 0] = A[0, 0] * x + A[0, 1] * y + A[0, 2]  # (2-6)
        p[i, 1] = A[1, 1] * y + A[1, 2]
    if check_bounds and not in_image_kernel(p, width, height):
        return OUT_OF_VIEW, p
    return OK, p


@kernel
def normalize_2_6(A_inv: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Normalized coordinates ``m = A^-1 [u, v, 1]^T`` of pixels (rows ``(x, y, 1)``)."""
    n = p.shape[0]
    m = np.empty((n, 3))
    for i in range(n):
        m[i, 0] = A_inv[0, 0] * p[i, 0] + A_inv[0, 1] * p[i, 1] + A_inv[0, 2]
        m[i, 1] = A_inv[1, 1] * p[i, 1] + A_inv[1, 2]
        m[i, 2] = 1.0
    return m


class PinholeCamera:
    """A calibrated pinhole camera ``p = A m``, (2-6).

    Parameters
    ----------
    A : array_like, shape (3, 3)
        Intrinsic matrix (2-7), upper triangular with a positive diagonal.
    resolution : (int, int)
        Image width and height in pixels; features must lie in ``[0, w] x [0, h]``.
    min_depth : float
        Smallest depth accepted in front of the camera (the epsilon of (2-3)), m.

    Raises
    ------
    CameraParameterError
        Bad ``A`` (:func:`validate_intrinsics`), resolution or ``min_depth``.
    """

    model = "pinhole"

    def __init__(self, A: np.ndarray, resolution: Sequence[int], min_depth: float = 1e-6):
        self.A = validate_intrinsics(A)
        self.resolution = validate_resolution(resolution)
        self.min_depth = as_scalar(min_depth, "min_depth", error=CameraParameterError)
        if self.min_depth < 0.0:
            raise CameraParameterError(f"min_depth must not be negative, got {min_depth}")
        self.A_inv = np.linalg.inv(self.A)

    # -- projection ---------------------------------------------------------------
    def project(self, points: np.ndarray, check_bounds: bool = True,
                out: np.ndarray | None = None) -> np.ndarray:
        """Pixels of 3-D points expressed in the camera frame, (2-3) and (2-6).

        Parameters
        ----------
        points : numpy.ndarray, shape (N, 3)
            Euclidean coordinates ``m_bar_i`` in the camera frame, m.
        check_bounds : bool
            Raise if a feature falls outside the image.
        out : numpy.ndarray, shape (N, 2), optional

        Raises
        ------
        PointsBehindCameraError, FeaturesOutOfViewError, InvalidMeasurementError
        """
        X = as_points(points, 3, "points")
        w, h = self.resolution
        status, p = project_2_6(self.A, X, float(w), float(h), self.min_depth, check_bounds)
        if status != OK:
            self._raise(status, X, p)
        if out is None:
            return p
        out[...] = p
        return out

    def _raise(self, status: int, X: np.ndarray, p: np.ndarray) -> None:
        if status == NONFINITE:  # as_points refuses NaN: only an overflow in the kernel
            raise InvalidMeasurementError("points: NaN or inf in the projection")
        if status == BEHIND:
            bad = np.flatnonzero(~(X[:, 2] > self.min_depth))
            raise PointsBehindCameraError(
                f"feature point(s) {(bad + 1).tolist()} behind the camera "
                f"(z = {X[bad, 2].tolist()} m)")
        self.check_in_image(p)

    def in_image(self, uv: np.ndarray) -> np.ndarray:
        """Boolean mask of the pixels that lie inside the image.

        Raises
        ------
        InvalidMeasurementError
            Not pixels (:func:`as_pixels`).
        """
        uv = as_pixels(uv)
        w, h = self.resolution
        return (uv[:, 0] >= 0.0) & (uv[:, 0] <= w) & (uv[:, 1] >= 0.0) & (uv[:, 1] <= h)

    def check_in_image(self, uv: np.ndarray) -> None:
        """Raise :class:`FeaturesOutOfViewError` if a pixel lies outside the image.

        Raises
        ------
        FeaturesOutOfViewError, InvalidMeasurementError
        """
        uv = as_pixels(uv)
        inside = self.in_image(uv)
        if not np.all(inside):
            w, h = self.resolution
            bad = np.flatnonzero(~inside)
            raise FeaturesOutOfViewError(
                f"feature point(s) {(bad + 1).tolist()} left the {w}x{h} image: "
                f"{np.round(uv[bad], 1).tolist()} px")

    def margin(self, uv: np.ndarray) -> float:
        """Smallest distance of the pixels to the image border, px (negative outside).

        Raises
        ------
        InvalidMeasurementError
            Not pixels, or none (:func:`as_pixels`).
        """
        uv = as_pixels(uv)
        if not uv.shape[0]:
            raise InvalidMeasurementError("margin: no pixels")
        w, h = self.resolution
        return float(np.min(np.minimum.reduce([uv[:, 0], w - uv[:, 0], uv[:, 1],
                                               h - uv[:, 1]])))

    # -- back-projection --------------------------------------------------------------
    def normalize(self, uv: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Normalized coordinates ``m = A^-1 p`` of pixels, rows ``(x/z, y/z, 1)``, (2-6).

        Raises
        ------
        InvalidMeasurementError
            Not pixels (:func:`as_pixels`).
        """
        m = normalize_2_6(self.A_inv, as_pixels(uv))
        if out is None:
            return m
        out[...] = m
        return out

    def corners(self) -> np.ndarray:
        """Pixel corners of the image, shape (4, 2), clockwise from the top left."""
        w, h = self.resolution
        return np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])

    def half_fov(self) -> float:
        """Largest angle off the optical axis seen in the image, rad."""
        m = self.normalize(self.corners())
        return float(np.max(np.arctan(np.hypot(m[:, 0], m[:, 1]))))

    def view_half_angle(self) -> float:
        """Smallest angle off the optical axis to the image border, rad: the half field
        of view within which a feature is seen in every direction."""
        w, h = self.resolution
        u0, v0 = self.A[0, 2], self.A[1, 2]
        edges = np.array([[0.0, v0], [w, v0], [u0, 0.0], [u0, h]])
        m = self.normalize(edges)
        return float(np.min(np.arctan(np.hypot(m[:, 0], m[:, 1]))))

    def __repr__(self) -> str:
        return f"PinholeCamera(A={self.A.tolist()}, resolution={self.resolution})"
