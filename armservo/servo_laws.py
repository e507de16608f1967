"""The laws a :class:`~armservo.servo.Servo` runs, built from its desired images: Hu's
Section 3.3 tracking law, his Chapter 6 and Chapter 7 regulation laws (a wrong or no
calibration, with vanishing points), and the camera-in-hand baselines on the same signals
(IBVS, PBVS and 2.5-D visual servoing, :mod:`armservo.scenarios.baselines`), with their
gains and PBVS's known patch checked."""

from __future__ import annotations

import numpy as np

from armservo.errors import ConfigError

__all__ = ["LAWS", "VANISHING_LAWS", "FRAME_LAWS", "ARM_CH6_GAINS", "ARM_CH7_GAINS", "build_law",
           "law_gains", "pbvs_target"]

LAWS = ("hu", "calibration-error", "uncalibrated", "ibvs", "pbvs", "2.5d")
"""The laws a :class:`~armservo.servo.Servo` runs: Hu's Section 3.3 law, his Chapter 6
(``calibration-error``) and Chapter 7 (``uncalibrated``) laws, and the camera-in-hand
baselines."""

VANISHING_LAWS = ("calibration-error", "uncalibrated")
"""The laws that regulate to one desired image of N features and M >= 4 vanishing
points (their rotation comes from the vanishing points' homography, (6-9), (7-7))."""

FRAME_LAWS = tuple(law for law in LAWS if law not in VANISHING_LAWS)
"""The laws ``armservo servo`` runs on a camera's frames (its detector finds the target's
corners, not vanishing points)."""

ARM_CH6_GAINS = {"K_w": 4.0, "K_v": 1.5}
"""Chapter 6's ``K_w``, ``K_v`` of (6-33), (6-36) on the shipped arms
(``arm-calibration-error``)."""

ARM_CH7_GAINS = {"K_w": (2.2, 1.5, 1600.0), "K_v": (0.001, 0.001, 0.5),
                 "Gamma_scale": (1e-3, 1e-3, 1e-3), "Gamma_base": 1e5, "focal_margin": 0.25}
"""Chapter 7's gains on the shipped arms (``arm-uncalibrated``): ``K_w`` of (7-25)
(``k_w3`` above the (7-26) bound of those arms), ``K_v`` of (7-35), the adaptation gains
``Gamma_k = Gamma_scale_k Gamma_base^-degree`` of (7-36) and the bounds (7-2), (7-3):
focal lengths within ``1 -+ focal_margin`` of the nominal ``A``."""


def law_gains(law: str, gains):
    """The law's gains, checked: Hu's ``TrackingGains`` (default those of
    ``arm-regulation``), Chapter 6's ``CalibrationErrorGains`` (default
    :data:`ARM_CH6_GAINS`), a dict over the defaults of Chapter 7
    (:data:`ARM_CH7_GAINS`) or of a baseline (:data:`~armservo.scenarios.baselines.GAINS`).

    Raises
    ------
    ConfigError
        An unknown law, or gains of the wrong kind or with unknown names.
    """
    from armservo.control.base import TrackingGains

    if law not in LAWS:
        raise ConfigError(f"unknown law {law!r}; the Servo runs {', '.join(LAWS)}")
    if law == "hu":
        if gains is None:
            return TrackingGains(2.0, 4.0, 2e-3)
        if not isinstance(gains, TrackingGains):
            raise ConfigError(f"law 'hu' takes gains=TrackingGains(...), got {gains!r}")
        return gains
    if law == "calibration-error":
        from armservo.control.calibration_error import CalibrationErrorGains

        if gains is None:
            return CalibrationErrorGains(**ARM_CH6_GAINS)
        if not isinstance(gains, CalibrationErrorGains):
            raise ConfigError(f"law 'calibration-error' takes gains=CalibrationErrorGains(...),"
                              f" got {gains!r}")
        return gains
    if law == "uncalibrated":
        base = dict(ARM_CH7_GAINS)
    else:
        from armservo.scenarios.baselines import GAINS

        base = dict(GAINS["*"][law])
    if gains is None:
        return base
    if not isinstance(gains, dict) or set(gains) - set(base):
        raise ConfigError(f"law {law!r} takes gains= a dict of {sorted(base)}, got {gains!r}")
    return {**base, **gains}


def pbvs_target(law: str, target, n_features: int) -> np.ndarray | None:
    """PBVS's patch in its plane's coordinates
    (:func:`~armservo.geometry.planar_pose.target_frame`); None for the other laws.

    Raises
    ------
    ConfigError
        PBVS without ``target`` or with one of the wrong shape, or a ``target`` for
        another law.
    GeometryError
        Points not on a plane, or degenerate.
    """
    from armservo.geometry.planar_pose import target_frame

    if law != "pbvs":
        if target is not None:
            raise ConfigError(f"target= is PBVS's known patch; law {law!r} does not use it")
        return None
    if target is None:
        raise ConfigError("law 'pbvs' needs target=: the (N, 3) feature positions on the "
                          "target plane, m")
    pts = np.array(target, dtype=float)
    if pts.shape != (n_features, 3) or not np.isfinite(pts).all():
        raise ConfigError(f"target must be ({n_features}, 3) finite positions, m; got shape "
                          f"{pts.shape}")
    return target_frame(pts)[2]


def build_law(law: str, A: np.ndarray, p_star: np.ndarray, times: np.ndarray,
              images: np.ndarray, p0: np.ndarray, *, views=(), normal=None, gains=None,
              z_star_hat0: float = 0.3, target: np.ndarray | None = None,
              n_features: int | None = None, resolution=None):
    """The controller of ``law`` on the desired images, from the first measurement
    ``p0`` (``normal``: the target plane's known ``n*``, else estimated from ``p0``, the
    images and ``views``; ``gains`` and ``target`` as :func:`law_gains` and
    :func:`pbvs_target` return them). The :data:`VANISHING_LAWS` regulate to
    ``images[0]``: its first ``n_features`` rows are the features, the rest vanishing
    points; Chapter 7 takes only bounds on ``A`` (around it, in an image of
    ``resolution``) and starts its estimates at the parameters (7-34) of ``A`` and
    ``z_star_hat0``.

    Raises
    ------
    GeometryError, InvalidMeasurementError
        The desired images cannot be reconstructed (or, PBVS, their poses found).
    GainConditionError
        Chapter 7's gains fail (7-26) for the bounds.
    """
    if law in VANISHING_LAWS:
        return _vanishing_law(law, A, images[0], n_features, gains, z_star_hat0, resolution)
    from armservo.control.ibvs import IBVSController
    from armservo.control.pbvs import PBVSController
    from armservo.control.quaternion_tracking import CameraInHandTracker
    from armservo.control.vs_2_5d import Servo25D

    if law == "pbvs":
        return PBVSController(A, target, times, images, gains["lam"], gains["translation"])
    if law == "hu":
        return CameraInHandTracker.from_images(A, p_star, times, images, p0, gains,
                                               z_star_hat0, views, normal)
    common = dict(views=views, normal=normal)
    if law == "ibvs":
        return IBVSController(A, p_star, times, images, p0, gains["lam"], z_star_hat0,
                              gains["interaction"], **common)
    return Servo25D(A, p_star, times, images, p0, gains["lam_v"], gains["lam_w"], z_star_hat0,
                    **common)


def _vanishing_law(law: str, A: np.ndarray, desired: np.ndarray, n: int, gains,
                   z_star_hat0: float, resolution):
    """Chapter 6's controller (``A`` the best guess ``A_hat``) or Chapter 7's (``A`` only
    the nominal camera of the bounds and of ``phi_hat(0)``)."""
    from armservo.control.calibration_error import CalibrationErrorController
    from armservo.control.uncalibrated import (
        CalibrationBounds,
        TranslationGains,
        UncalibratedServo,
        gamma_from_pixel_degrees,
        true_parameters,
    )

    if law == "calibration-error":
        return CalibrationErrorController(A, desired[:n], desired[n:], gains)
    bounds = CalibrationBounds.from_nominal(A, resolution, gains["focal_margin"])
    Gamma = gamma_from_pixel_degrees(*gains["Gamma_scale"], base=gains["Gamma_base"])
    return UncalibratedServo(desired, n, bounds, np.asarray(gains["K_w"], float),
                             TranslationGains(np.asarray(gains["K_v"], float), Gamma),
                             true_parameters(A, z_star_hat0))
