"""Intrinsics: the upper-triangular ``A`` of (2-7) and the sensor resolution."""

from __future__ import annotations

import math

import numpy as np

from armservo.errors import CameraParameterError
from armservo.geometry.checks import as_array, as_scalar

__all__ = ["INTRINSICS_COND_LIMIT", "validate_intrinsics", "validate_resolution",
           "intrinsics_from_angles"]

INTRINSICS_COND_LIMIT = 1e12
"""``A`` is singular (for computation) when its condition number exceeds this."""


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
