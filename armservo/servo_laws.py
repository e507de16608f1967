"""The laws a :class:`~armservo.servo.Servo` runs, built from its desired images: Hu's
Section 3.3 law and the camera-in-hand baselines on the same signals (IBVS, PBVS and
2.5-D visual servoing, :mod:`armservo.scenarios.baselines`), with their gains and PBVS's
known patch checked."""

from __future__ import annotations

import numpy as np

from armservo.errors import ConfigError

__all__ = ["LAWS", "build_law", "law_gains", "pbvs_target"]

LAWS = ("hu", "ibvs", "pbvs", "2.5d")
"""The laws a :class:`~armservo.servo.Servo` runs: Hu's Section 3.3 law and the
camera-in-hand baselines."""


def law_gains(law: str, gains):
    """The law's gains, checked: Hu's ``TrackingGains`` (default those of
    ``arm-regulation``), a baseline's dict over its defaults
    (:data:`~armservo.scenarios.baselines.GAINS`).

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
              z_star_hat0: float = 0.3, target: np.ndarray | None = None):
    """The controller of ``law`` on the desired images, from the first measurement
    ``p0`` (``normal``: the target plane's known ``n*``, else estimated from ``p0``, the
    images and ``views``; ``gains`` and ``target`` as :func:`law_gains` and
    :func:`pbvs_target` return them).

    Raises
    ------
    GeometryError, InvalidMeasurementError
        The desired images cannot be reconstructed (or, PBVS, their poses found).
    """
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
