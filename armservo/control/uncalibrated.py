"""Combined robust and adaptive regulation with an uncalibrated camera (Chapter 7).

The controller never sees the intrinsic matrix ``A``. It uses the pixels of N >= 4
coplanar features followed by M >= 4 vanishing points, the same pixels in the desired
(reference) image, and the bounds (7-2), (7-3) on the elements of ``A`` (only to check
the rotation gains (7-26)).

* Rotation: the robust law ``w_c = -K_w q_bar_v`` (7-25) on the measurable quaternion
  (7-16), (7-17), whose gains must satisfy (7-26).
* Translation: ``e = p_e - p_e*`` (7-21), (7-22) and the adaptive law (7-35), (7-36)
  on the linear parameterization (7-34) of the open-loop terms.

The parameterization is derived in-house (Appendix G is damaged):
``scripts/derive_ch7_regressor.py`` derives it with sympy and ``--check`` verifies the
functions below symbolically. One regressor entry per monomial of the measurable
signals: ``n1 = 15``, ``n2 = 13``, ``n3 = 5`` (the text's 20/15/5 split some of the
coefficients into sums). ``Y3`` and ``phi3`` are the text's up to order and signs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from armservo._jit import kernel
from armservo.control.base import ServoController, ServoOutput, positive_gains
from armservo.errors import CameraParameterError, GainConditionError, InvalidMeasurementError
from armservo.geometry.camera import (
    as_array,
    as_index,
    as_matrix3,
    as_scalar,
    validate_intrinsics,
    validate_resolution,
)
from armservo.geometry.uncalibrated import UncalibratedReconstructor

__all__ = [
    "CalibrationBounds",
    "RotationGainCheck",
    "check_rotation_gains",
    "TranslationGains",
    "PIXEL_DEGREES",
    "N_PARAMETERS",
    "regressor_row1",
    "regressor_row2",
    "regressor_row3",
    "true_parameters",
    "true_parameters_symbols",
    "open_loop_terms",
    "gamma_from_pixel_degrees",
    "rotation_law_7_25",
    "translation_law_7_35",
    "UncalibratedServo",
]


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


# --- the linear parameterization (7-34), derived by scripts/derive_ch7_regressor.py ------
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


# --- the laws, compiled from the same regressor functions ----------------------------------
_Y1, _Y2, _Y3 = (kernel(f) for f in (regressor_row1, regressor_row2, regressor_row3))


@kernel
def rotation_law_7_25(K_w: np.ndarray, q_bar: np.ndarray) -> np.ndarray:
    """``w_c = -K_w q_bar_v``, (7-25)."""
    return -K_w * q_bar[1:]


@kernel
def translation_law_7_35(p_i: np.ndarray, alpha: float, w: np.ndarray, e: np.ndarray,
                         K_v: np.ndarray, phi1: np.ndarray, phi2: np.ndarray,
                         phi3: np.ndarray):
    """``v_ck = (K_vk e_k + Y_k phi_hat_k) / alpha_i``, (7-35), rows 3, 2, 1 in turn (``Y2``
    needs ``v_c3``, ``Y1`` needs ``v_c2`` and ``v_c3``). Returns ``(v_c, Y1, Y2, Y3)``."""
    u, v = p_i[0], p_i[1]
    Y3 = np.array(_Y3(u, v, w[0], w[1], w[2]))
    vc3 = (K_v[2] * e[2] + Y3 @ phi3) / alpha
    Y2 = np.array(_Y2(u, v, alpha, w[0], w[1], w[2], vc3))
    vc2 = (K_v[1] * e[1] + Y2 @ phi2) / alpha
    Y1 = np.array(_Y1(u, v, alpha, w[0], w[1], w[2], vc2, vc3))
    vc1 = (K_v[0] * e[0] + Y1 @ phi1) / alpha
    return np.array((vc1, vc2, vc3)), Y1, Y2, Y3


# --- the controller ------------------------------------------------------------------
class UncalibratedServo(ServoController):
    """Robust rotation (7-25) and adaptive translation (7-35), (7-36) regulation.

    Parameters
    ----------
    p_star : numpy.ndarray, shape (N + M, 2)
        Desired image: the N feature pixels ``p_i*`` then the M vanishing points.
    n_features : int
        N (>= 4; M >= 4 as well).
    bounds : CalibrationBounds
        (7-2), (7-3); used to check (7-26) only.
    K_w : array_like, shape (3,)
        ``(k_w1, k_w2, k_w3)`` of (7-25).
    translation : TranslationGains
    phi_hat0 : sequence of three arrays, shapes (15,), (13,), (5,)
        Initial parameter estimates.
    feature : int
        Index ``i`` of the feature used in (7-22).
    damping : dict, optional
        Explicit damping gains for :func:`check_rotation_gains`.
    check_gains : bool
        Raise :class:`GainConditionError` when (7-26) fails (default). ``False`` only
        records the outcome in :attr:`gain_check_error`.

    Attributes
    ----------
    gain_check : RotationGainCheck or None
    gain_check_error : str or None
    phi_hat : list of numpy.ndarray
        Current estimates (after the last update).
    phi_hat_tick : numpy.ndarray, shape (33,)
        The estimates used by the last control tick (before its update).
    """

    _state_names = ("_phi", "phi_hat_tick", "last")

    def __init__(self, p_star: np.ndarray, n_features: int, bounds: CalibrationBounds,
                 K_w, translation: TranslationGains, phi_hat0, feature: int = 0,
                 damping: dict | None = None, check_gains: bool = True):
        self.rec = UncalibratedReconstructor(p_star, n_features)
        self.n = self.rec.n
        self.n_rows = self.rec.p_star.shape[0]
        self.i = as_index(feature, self.n, "feature index")
        self.bounds = bounds
        self.gain_check, self.gain_check_error = None, None
        try:
            self.gain_check = check_rotation_gains(K_w, bounds, damping)  # (7-26)
        except GainConditionError as err:
            if check_gains:
                raise
            self.gain_check_error = str(err)
        self.K_w = positive_gains(K_w, 3, "K_w")
        self.gains = translation
        try:
            phi0 = [as_array(x, "phi_hat0") for x in phi_hat0]
        except (TypeError, InvalidMeasurementError) as exc:
            raise InvalidMeasurementError(f"phi_hat0 must be three finite arrays of "
                                          f"{N_PARAMETERS}: {exc}") from exc
        if [x.shape for x in phi0] != [(n,) for n in N_PARAMETERS]:
            raise InvalidMeasurementError(f"phi_hat0 must be finite arrays of {N_PARAMETERS}")
        self.phi_hat0 = np.concatenate(phi0)
        self.p_star = self.rec.p_star
        self._cuts = np.cumsum(N_PARAMETERS)[:2]
        self._phi = self.phi_hat0.copy()
        self.phi_hat_tick = self.phi_hat0.copy()
        self.last = None

    @property
    def phi_hat(self) -> list[np.ndarray]:
        """The estimates after the last update, as three arrays."""
        return [x.copy() for x in np.split(self._phi, self._cuts)]

    def reset(self) -> None:
        """Restore the initial parameter estimates."""
        self._phi[:] = self.phi_hat0
        self.phi_hat_tick[:] = self.phi_hat0
        self.last = None

    def log_shapes(self) -> dict[str, tuple[int, ...]]:
        """Shapes of the signals put in ``ServoOutput.extra``."""
        return {"phi_hat": (sum(N_PARAMETERS),), "alpha": (self.n,), "q_bar": (4,)}

    def _update(self, p: np.ndarray, t: float, dt: float) -> ServoOutput:
        """``twist`` = ``(v_c, w_c)``; ``e`` (7-21); ``q_tilde`` = ``q_bar`` (its
        ``||q_bar_v|| = ||q_v||``, (7-18)); ``z_hat`` = NaN (``z_i*`` is inside ``phi``);
        ``p_d = p*``; ``extra``: ``phi_hat`` used this tick, ``alpha``, ``q_bar``. ``p`` is
        (N + M, 2) float64 and finite (ServoController.update)."""
        meas = self.rec.measure_checked(p)
        self.last = meas  # restored with the state if the sample is rejected
        i = self.i
        alpha = float(meas.alpha[i])
        w_c = rotation_law_7_25(self.K_w, meas.q_bar)  # (7-25)
        e = np.concatenate((p[i] - self.p_star[i], [-math.log(alpha)]))  # (7-21), (7-22)
        phi = np.split(self._phi, self._cuts)
        v_c, Y1, Y2, Y3 = translation_law_7_35(p[i], alpha, w_c, e, self.gains.K_v,
                                               *phi)  # (7-35)
        used = self._phi.copy()
        Y = np.concatenate((Y1, Y2, Y3))
        e_k = np.repeat(e, N_PARAMETERS)  # e_k multiplies the entries of row k
        self._phi += np.concatenate(self.gains.Gamma) * Y * e_k * dt  # (7-36): Gamma Y^T e
        self.phi_hat_tick[:] = used
        return ServoOutput(np.concatenate((v_c, w_c)), e, meas.q_bar, math.nan, self.p_star,
                           {"phi_hat": used, "alpha": meas.alpha, "q_bar": meas.q_bar})


def lyapunov_7_28(q: np.ndarray) -> np.ndarray:
    """``V1 = q_v^T q_v + (1 - q0)^2``, (7-28), over a batch."""
    qv = q[..., 1:]
    return (qv * qv).sum(-1) + (1.0 - q[..., 0]) ** 2


def lyapunov_7_38(e: np.ndarray, phi_tilde: np.ndarray, A: np.ndarray, z_star: float,
                  Gamma: np.ndarray) -> np.ndarray:
    """``V2 = (z_i*/2) (e1^2/a11 + e2^2/a22 + e3^2) + phi~^T Gamma^-1 phi~ / 2``, (7-38)."""
    w = np.array([1.0 / A[0, 0], 1.0 / A[1, 1], 1.0])
    return 0.5 * z_star * (e * e * w).sum(-1) + 0.5 * (phi_tilde ** 2 / Gamma).sum(-1)
