"""Gains of Chapter 7's laws and their conditions: the bounds (7-2), (7-3) on ``A``, the
rotation gain conditions (7-26) of (7-25), and the gains of (7-35), (7-36).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armservo.control.base import positive_gains
from armservo.control.uncalibrated_regressor import N_PARAMETERS, PIXEL_DEGREES
from armservo.errors import CameraParameterError, GainConditionError
from armservo.geometry.camera import (
    as_array,
    as_matrix3,
    as_scalar,
    validate_intrinsics,
    validate_resolution,
)

__all__ = ["CalibrationBounds", "RotationGainCheck", "check_rotation_gains",
           "TranslationGains", "gamma_from_pixel_degrees"]


# --- bounds and the rotation gain conditions ------------------------------------------
@dataclass(frozen=True)
class CalibrationBounds:
    """Known bounds on the elements of ``A``, (7-2) and (7-3).

    Attributes
    ----------
    a11, a22 : (float, float)
        ``(lower, upper)``: ``lower < a11 < upper`` (7-2), both positive.
    a12_max, a13_max, a23_max : float
        ``|a12| < a12_max`` and so on (7-3), positive.
    """

    a11: tuple[float, float]
    a22: tuple[float, float]
    a12_max: float
    a13_max: float
    a23_max: float

    def __post_init__(self) -> None:
        for name in ("a11", "a22"):
            pair = getattr(self, name)
            if isinstance(pair, str) or not hasattr(pair, "__len__") or len(pair) != 2:
                raise CameraParameterError(f"bounds (7-2) on {name} must be (lower, upper), "
                                           f"got {pair!r}")
            lo, hi = (as_scalar(x, f"bound (7-2) on {name}", error=CameraParameterError)
                      for x in pair)
            if not 0.0 < lo < hi:
                raise CameraParameterError(f"bounds (7-2) on {name} must be 0 < lower < upper, "
                                           f"got ({lo}, {hi})")
            object.__setattr__(self, name, (lo, hi))
        for name in ("a12_max", "a13_max", "a23_max"):
            x = as_scalar(getattr(self, name), f"bound (7-3) {name}", positive=True,
                          error=CameraParameterError)
            object.__setattr__(self, name, x)

    @classmethod
    def from_nominal(cls, A: np.ndarray, resolution, focal_margin: float) -> CalibrationBounds:
        """Bounds a designer knows from a nominal ``A`` and the image: focal lengths within
        ``1 -+ focal_margin``, the principal point in the image, ``|a12|`` below 1 % of the
        focal length plus a pixel.

        Raises
        ------
        CameraParameterError
            Bad ``A``, resolution, or a margin outside ``(0, 1)``.
        """
        A = validate_intrinsics(A)
        w, h = validate_resolution(resolution)
        m = as_scalar(focal_margin, "focal_margin", error=CameraParameterError)
        if not 0.0 < m < 1.0:
            raise CameraParameterError(f"focal_margin must lie in (0, 1), got {m}")
        f1, f2 = float(A[0, 0]), float(A[1, 1])
        return cls((f1 * (1 - m), f1 * (1 + m)), (f2 * (1 - m), f2 * (1 + m)), 0.01 * f1 + 1.0,
                   float(w), float(h))

    def contains(self, A: np.ndarray) -> bool:
        """Whether ``A`` satisfies (7-2) and (7-3) (for checks and tests only).

        Raises
        ------
        InvalidMeasurementError
            ``A`` not a finite 3x3 matrix.
        """
        A = as_matrix3(A, "A")
        return bool(self.a11[0] < A[0, 0] < self.a11[1] and self.a22[0] < A[1, 1] < self.a22[1]
                    and abs(A[0, 1]) < self.a12_max and abs(A[0, 2]) < self.a13_max
                    and abs(A[1, 2]) < self.a23_max)


@dataclass(frozen=True)
class RotationGainCheck:
    """The split of (7-25) that satisfies (7-26), and the lower bounds it had to beat.

    Attributes
    ----------
    K_w : numpy.ndarray, shape (3,)
        ``(k_w1, k_w2, k_w3)``.
    lower_bounds : dict
        Right-hand sides of (7-26): ``k_w21``, ``k_w31``, ``k_w32``.
    split : dict
        ``k_w11, k_w21, k_w22, k_w31, k_w32, k_w33``, all positive, with
        ``k_w1 = k_w11 + 2``, ``k_w2 = k_w21 + k_w22 + 1``,
        ``k_w3 = k_w31 + k_w32 + k_w33`` (7-25).
    """

    K_w: np.ndarray
    lower_bounds: dict
    split: dict


def check_rotation_gains(K_w, bounds: CalibrationBounds, damping: dict | None = None
                         ) -> RotationGainCheck:
    """Check the sufficient gain conditions (7-26) of the rotation controller (7-25).

    Parameters
    ----------
    K_w : array_like, shape (3,)
        ``(k_w1, k_w2, k_w3)``.
    bounds : CalibrationBounds
        (7-2), (7-3).
    damping : dict, optional
        Explicit damping gains ``k_w21``, ``k_w31``, ``k_w32``. By default the slack of
        each of ``k_w2`` and ``k_w3`` above its bounds is shared equally between the
        damping gain(s) and the feedback gain (any split with positive gains will do).

    Returns
    -------
    RotationGainCheck

    Raises
    ------
    GainConditionError
        ``k_w1 <= 2``, or no positive ``k_w22`` / ``k_w33`` exists with damping gains
        above (7-26), or given damping gains violate (7-26).
    """
    k = positive_gains(K_w, 3, "K_w")
    k1, k2, k3 = k.tolist()
    lo11, lo22 = bounds.a11[0], bounds.a22[0]
    z12, z13, z23 = bounds.a12_max, bounds.a13_max, bounds.a23_max
    b21 = 0.25 * k1 * k1 * z12 * z12 / (lo11 * lo22)  # (7-26)
    b31 = 0.25 * k1 * k1 / lo11 * (z12 * z23 / lo22 + z13) ** 2
    b32 = 0.25 * k2 * k2 * z23 * z23 / lo22
    lower = {"k_w21": b21, "k_w31": b31, "k_w32": b32}
    if k1 <= 2.0:
        raise GainConditionError(f"(7-25) needs k_w1 = k_w11 + 2 > 2, got k_w1 = {k1}")
    if damping is None:
        s2 = (k2 - 1.0 - b21) / 2.0
        s3 = (k3 - b31 - b32) / 3.0
        if s2 <= 0.0:
            raise GainConditionError(
                f"(7-26): k_w2 = {k2} leaves no positive k_w22: k_w2 must exceed "
                f"1 + k_w21 > {1.0 + b21:.6g} (k_w21 > {b21:.6g} from the bounds (7-2), (7-3))")
        if s3 <= 0.0:
            raise GainConditionError(
                f"(7-26): k_w3 = {k3} leaves no positive k_w33: k_w3 must exceed "
                f"k_w31 + k_w32 > {b31 + b32:.6g} (k_w31 > {b31:.6g}, k_w32 > {b32:.6g} "
                f"with k_w1 = {k1}, k_w2 = {k2} and the bounds (7-2), (7-3))")
        d21, d31, d32 = b21 + s2, b31 + s3, b32 + s3
    else:
        d21, d31, d32 = (float(damping[n]) for n in ("k_w21", "k_w31", "k_w32"))
        for name, val in (("k_w21", d21), ("k_w31", d31), ("k_w32", d32)):
            if not val > lower[name]:
                raise GainConditionError(f"(7-26): {name} = {val} must exceed {lower[name]:.6g}")
    split = {"k_w11": k1 - 2.0, "k_w21": d21, "k_w22": k2 - 1.0 - d21,
             "k_w31": d31, "k_w32": d32, "k_w33": k3 - d31 - d32}
    bad = [n for n in ("k_w22", "k_w33") if not split[n] > 0.0]
    if bad:
        raise GainConditionError(f"(7-25): {', '.join(bad)} not positive with the damping "
                                 f"gains {damping}: {split}")
    return RotationGainCheck(k, lower, split)

# --- the translation gains ---------------------------------------------------------
def gamma_from_pixel_degrees(c1: float = 0.03, c2: float = 0.03, c3: float = 5.0,
                             base: float = 100.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Adaptation gains ``Gamma_k = c_k diag(base^-degree)``, the rule of Section 7.5.

    Each printed gain of Section 7.5 is ``0.03 x 100^-d`` (``Gamma1``, ``Gamma2``) or
    ``0.5 x 10 x 100^-d`` (``Gamma3``), where ``d`` is the degree of the regressor entry
    in the pixel coordinates ``(u_i, v_i)`` (pixels are ~100 there). The defaults apply
    the same rule to this parameterization; ``Gamma3`` is then exactly the printed one.
    ``base = P^2`` (P a typical pixel coordinate) instead makes ``Gamma_j y_j^2``
    independent of the degree.
    """
    if not (base > 0.0 and all(c > 0.0 for c in (c1, c2, c3))):
        raise GainConditionError("adaptation gains and their base must be positive")
    return tuple(c * float(base) ** -np.array(d, float)
                 for c, d in zip((c1, c2, c3), PIXEL_DEGREES, strict=True))


@dataclass(frozen=True)
class TranslationGains:
    """Gains of (7-35) and (7-36).

    Attributes
    ----------
    K_v : numpy.ndarray, shape (3,)
    Gamma : tuple of numpy.ndarray, shapes (15,), (13,), (5,)
        Diagonals of ``Gamma1``, ``Gamma2``, ``Gamma3`` (positive).
    """

    K_v: np.ndarray
    Gamma: tuple

    def __post_init__(self) -> None:
        kv = positive_gains(self.K_v, 3, "K_v")
        if not isinstance(self.Gamma, tuple | list) or len(self.Gamma) != 3:
            raise GainConditionError("Gamma must hold the diagonals of Gamma1, Gamma2, Gamma3")
        gam = []
        for k, (g, n) in enumerate(zip(self.Gamma, N_PARAMETERS, strict=True)):
            g = as_array(g, f"Gamma{k + 1}", error=GainConditionError)
            if g.shape != (n,) or np.any(g <= 0.0):
                raise GainConditionError(f"Gamma{k + 1} must be {n} positive numbers, got {g}")
            gam.append(g)
        object.__setattr__(self, "K_v", kv)
        object.__setattr__(self, "Gamma", tuple(gam))
