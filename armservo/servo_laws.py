"""The laws a :class:`~armservo.servo.Servo` runs, built from its desired images: Hu's
tracking laws (Section 3.3 camera in hand, Section 3.4 camera to hand, Chapter 4's daisy
chain with a moving camera, Chapter 5 through a catadioptric camera), his Chapter 6 and
Chapter 7 regulation laws (a wrong or no calibration, with vanishing points), and the
camera-in-hand baselines on the same signals (IBVS, PBVS and 2.5-D visual servoing,
:mod:`armservo.scenarios.baselines`), with their gains and cameras checked (their
set-ups: :mod:`armservo.servo_setups`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from armservo.errors import ConfigError

if TYPE_CHECKING:  # light to import: the command line's parser reads FRAME_LAWS
    import numpy as np

    from armservo.servo_setups import DaisyChain, FixedCamera

__all__ = ["LAWS", "VANISHING_LAWS", "FRAME_LAWS", "ARM_CH4_GAINS", "ARM_CH6_GAINS",
           "ARM_CH7_GAINS", "build_law", "law_camera", "law_gains", "pbvs_target"]

LAWS = ("hu", "camera-to-hand", "daisy-chain", "catadioptric", "calibration-error",
        "uncalibrated", "ibvs", "pbvs", "2.5d")
"""The laws a :class:`~armservo.servo.Servo` runs: Hu's Section 3.3 law, his Section 3.4
law for a fixed camera watching a patch on the hand (``camera-to-hand``), his Chapter 4
law for a moving camera that films the patch on the hand and a stationary one
(``daisy-chain``), his Chapter 5
law for a central catadioptric camera (``catadioptric``), his Chapter 6
(``calibration-error``) and Chapter 7 (``uncalibrated``) laws, and the camera-in-hand
baselines."""

VANISHING_LAWS = ("calibration-error", "uncalibrated")
"""The laws that regulate to one desired image of N features and M >= 4 vanishing
points (their rotation comes from the vanishing points' homography, (6-9), (7-7))."""

FRAME_LAWS = tuple(law for law in LAWS
                   if law not in (*VANISHING_LAWS, "catadioptric", "camera-to-hand",
                                  "daisy-chain"))
"""The laws ``armservo servo`` runs on the frames of a pinhole camera on the wrist (its
detector finds the target's corners, not vanishing points)."""

ARM_CH4_GAINS = (2.0, 3.0, 2.0)
"""Chapter 4's ``K_w`` (4-52), ``K_v`` (4-54) and ``gamma`` (4-55) on the shipped arms
(``arm-daisy-chain``)."""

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
    """The law's gains, checked: Hu's ``TrackingGains`` of Sections 3.3, 3.4 and Chapter 5
    (default those of ``arm-regulation``), Chapter 6's ``CalibrationErrorGains`` (default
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
    if law in ("hu", "camera-to-hand", "daisy-chain", "catadioptric"):
        if gains is None:
            return TrackingGains(*ARM_CH4_GAINS) if law == "daisy-chain" else \
                TrackingGains(2.0, 4.0, 2e-3)
        if not isinstance(gains, TrackingGains):
            raise ConfigError(f"law {law!r} takes gains=TrackingGains(...), got {gains!r}")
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


def law_camera(law: str, spec, camera=None, resolution=None, distortion=None):
    """The camera the law's pixels come from: ``camera`` itself if it is one (a
    :class:`~armservo.geometry.camera.PinholeCamera` or a
    :class:`~armservo.geometry.catadioptric.CatadioptricCamera`), a pinhole of the 3x3
    intrinsic matrix ``camera`` with ``resolution`` and the lens ``distortion``, or the
    robot config's camera ``spec`` (its lens, or its catadioptric mirror). Chapter 5's law
    needs a catadioptric camera, the others a pinhole.

    Raises
    ------
    ConfigError
        A ``camera`` that is neither, ``resolution`` or ``distortion`` beside a camera that
        has its own, or the wrong model for the law.
    CameraParameterError
        Bad intrinsics, resolution or lens.
    """
    import numpy as np

    from armservo.geometry.camera import PinholeCamera
    from armservo.geometry.camera.lens import Lens
    from armservo.geometry.camera.sensor import ImageSensor
    from armservo.geometry.catadioptric import CatadioptricCamera

    if isinstance(camera, ImageSensor):
        if resolution is not None or distortion is not None:
            raise ConfigError("resolution= and distortion= go with camera= an intrinsic "
                              "matrix; the camera given has its own")
        sensor = camera
    elif camera is None and spec.model == "catadioptric":
        if distortion is not None:
            raise ConfigError("distortion= is a pinhole's lens; the config's camera is "
                              "catadioptric")
        sensor = CatadioptricCamera(spec.A, spec.xi, spec.resolution if resolution is None
                                    else resolution)
    else:
        try:
            A = np.array(spec.A if camera is None else camera, dtype=float)
        except (TypeError, ValueError):
            A = np.zeros(0)
        if A.shape != (3, 3) or not np.isfinite(A).all():
            raise ConfigError(f"camera must be a 3x3 intrinsic matrix or a camera, got "
                              f"{camera!r}")
        lens = spec.lens if distortion is None and camera is None else \
            (None if distortion is None else Lens(distortion))
        sensor = PinholeCamera(A, spec.resolution if resolution is None else resolution,
                               lens=lens)
    if (law == "catadioptric") != isinstance(sensor, CatadioptricCamera):
        need = "a CatadioptricCamera" if law == "catadioptric" else "a pinhole camera"
        raise ConfigError(f"law {law!r} needs {need}, got {sensor!r}")
    return sensor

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
    import numpy as np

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
              n_features: int | None = None, resolution=None, camera=None,
              hand: FixedCamera | None = None, chain: DaisyChain | None = None):
    """The controller of ``law`` on the desired images, from the first measurement
    ``p0`` (``normal``: the target plane's known ``n*``, else estimated from ``p0``, the
    images and ``views``; ``gains`` and ``target`` as :func:`law_gains` and
    :func:`pbvs_target` return them). The :data:`VANISHING_LAWS` regulate to
    ``images[0]``: its first ``n_features`` rows are the features, the rest vanishing
    points; Chapter 7 takes only bounds on ``A`` (around it, in an image of
    ``resolution``) and starts its estimates at the parameters (7-34) of ``A`` and
    ``z_star_hat0``. Chapter 5 images through ``camera``, a
    :class:`~armservo.geometry.catadioptric.CatadioptricCamera`; Section 3.4 is set up
    by ``hand``, Chapter 4 by ``chain`` (``A`` is camera I's, ``p_star`` is ``p_r*``, pi*
    in I_R, the images are I_R's; ``z_star_hat0`` None: from ``p_r*`` and the shape).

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
    if law == "camera-to-hand":
        from armservo.control.camera_to_hand import CameraToHandTracker

        return CameraToHandTracker.from_images(A, p_star, times, images, p0, hand.R_star,
                                               gains, hand.Gamma, z_star_hat0, hand.s_hat0,
                                               views, normal)
    if law == "daisy-chain":
        from armservo.control.daisy_chain import DaisyChainTracker

        return DaisyChainTracker.from_images(A, chain.A2, p_star, chain.R_r_star, times,
                                             images, chain.s, gains, z_star_hat0)
    if law == "catadioptric":
        from armservo.control.catadioptric import build_catadioptric_tracker

        return build_catadioptric_tracker(camera, p_star, times, images, p0, gains,
                                          z_star_hat0, views=views, normal=normal)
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
    import numpy as np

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
