"""The synthetic scenes of the measurement fuzzer and the valid values it mutates.

Scenes of every chapter built from :mod:`armservo.geometry` and :mod:`armservo.control`
only (no simulator): the controllers, their valid pixels, and a valid value for each
argument name of :data:`~armservo.stress.measurement.entry_points.ENTRY_POINTS`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from armservo.control.base import TrackingGains
from armservo.control.calibration_error import CalibrationErrorController
from armservo.control.camera_to_hand import CameraToHandTracker
from armservo.control.catadioptric import build_catadioptric_tracker
from armservo.control.daisy_chain import DaisyChainTracker
from armservo.control.quaternion_tracking import CameraInHandTracker
from armservo.control.uncalibrated import UncalibratedServo
from armservo.control.uncalibrated_gains import (
    CalibrationBounds,
    TranslationGains,
    gamma_from_pixel_degrees,
)
from armservo.control.uncalibrated_regressor import true_parameters
from armservo.geometry import catadioptric as cat
from armservo.geometry import daisy_chain as dc
from armservo.geometry import homography as hg
from armservo.geometry import uncalibrated as uc
from armservo.geometry import vanishing as vp
from armservo.geometry.camera import PinholeCamera

__all__ = ["Fixtures", "fixtures"]


def _rot(axis: str, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    if axis == "x":
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    if axis == "y":
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _pix(A: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Pinhole pixels of points in the camera frame."""
    return ((X / X[:, 2:3]) @ A.T)[:, :2]


_S = np.array([[0.12, 0.1, 0.0], [0.1, -0.11, 0.0], [-0.1, -0.12, 0.0], [-0.11, 0.1, 0.0]])
_DIRECTIONS = np.array([[0.3, 0.2, 1.0], [-0.3, 0.25, 1.0], [-0.25, -0.3, 1.0],
                        [0.3, -0.2, 1.0]])


def _pose(k: float) -> tuple[np.ndarray, np.ndarray]:
    """The camera motion of the desired images: ``m = R m* + x`` at ``k`` in [0, 1]."""
    R = _rot("z", 0.4 * k) @ _rot("x", 0.15 * math.sin(3.0 * k))
    x = np.array([0.06 * math.sin(2.0 * k), 0.04 * k, 0.15 * k])
    return R, x


@dataclass
class _Scene:
    A: np.ndarray
    m_star: np.ndarray  # the plane points in F*
    m: np.ndarray  # ... in the current frame F
    R: np.ndarray  # F* relative to F
    n_star: np.ndarray
    times: np.ndarray
    images: np.ndarray
    p_star: np.ndarray
    p: np.ndarray
    p0: np.ndarray


def _scene() -> _Scene:
    A = np.array([[800.0, 1.5, 320.0], [0.0, 790.0, 240.0], [0.0, 0.0, 1.0]])
    R_p = _rot("x", 0.35) @ _rot("y", -0.2)  # the plane, tilted, in F*
    m_star = _S @ R_p.T + np.array([0.02, -0.01, 1.5])
    n_star = R_p[:, 2] * np.sign(R_p[:, 2] @ m_star[0])
    times = np.linspace(0.0, 3.0, 31)
    poses = [_pose(t / 3.0) for t in times]
    images = np.array([_pix(A, m_star @ R.T + x) for R, x in poses])
    R, x = _rot("y", 0.12) @ _rot("z", -0.1), np.array([0.08, -0.05, 0.1])
    m = m_star @ R.T + x
    R0, x0 = _rot("x", -0.1), np.array([-0.05, 0.07, 0.12])
    return _Scene(A, m_star, m, R, n_star, times, images, _pix(A, m_star), _pix(A, m),
                  _pix(A, m_star @ R0.T + x0))


@dataclass
class Fixtures:
    """Everything the entry points are called with, and the controllers."""

    values: dict  # name -> a valid value
    controllers: dict  # name -> (controller, valid pixels, has a depth estimate)


@lru_cache(maxsize=1)
def fixtures() -> Fixtures:
    sc = _scene()
    A, v = sc.A, {}
    gains = TrackingGains()
    # Chapter 3: camera in hand and camera to hand
    ch3 = CameraInHandTracker.from_images(A, sc.p_star, sc.times, sc.images, sc.p0, gains,
                                          1.2)
    eye = CameraToHandTracker.from_images(A, sc.p_star, sc.times, sc.images, sc.p0,
                                          _rot("x", 0.4) @ _rot("z", 0.2), gains,
                                          [1e-4, 1e-4, 1e-4], 1.2, [0.0, 0.0, 0.0])
    # Chapter 4: daisy chain
    A1 = np.array([[1000.0, 0.0, 640.0], [0.0, 1000.0, 512.0], [0.0, 0.0, 1.0]])
    A2 = np.array([[900.0, 3.0, 420.0], [0.0, 880.0, 300.0], [0.0, 0.0, 1.0]])
    R_r_star, x_r_star = _rot("x", 0.3) @ _rot("y", -0.2), np.array([0.1, -0.1, 4.0])
    R_i_star, x_i_star = _rot("x", -0.2) @ _rot("z", 0.5), np.array([0.2, 0.1, 3.5])
    R_i_f, x_i_f = _rot("x", 0.1) @ _rot("y", 0.3), np.array([-0.3, 0.2, 4.0])
    p_r_star = _pix(A2, _S @ R_r_star.T + x_r_star)
    video = []
    for t in sc.times:
        R_d = R_r_star @ _rot("z", 0.3 * t / 3.0)
        video.append(_pix(A2, _S @ R_d.T + x_r_star + np.array([0.1 * t / 3.0, 0.0, 0.0])))
    daisy = DaisyChainTracker.from_images(A1, A2, p_r_star, R_r_star, sc.times,
                                          np.array(video), _S, gains)
    p_daisy = np.vstack((_pix(A1, _S @ R_i_f.T + x_i_f), _pix(A1, _S @ R_i_star.T + x_i_star)))
    # Chapter 5: catadioptric
    camera = cat.CatadioptricCamera([[300.0, 0.0, 640.0], [0.0, 300.0, 512.0],
                                     [0.0, 0.0, 1.0]], 0.8, (1280, 1024))
    c_images = np.array([camera.project(sc.m_star @ R.T + x, check_bounds=False)
                         for R, x in (_pose(t / 3.0) for t in sc.times)])
    c_star = camera.project(sc.m_star, check_bounds=False)
    c_p = camera.project(sc.m, check_bounds=False)
    catadioptric = build_catadioptric_tracker(camera, c_star, sc.times, c_images, c_p, gains,
                                              1.2)
    # Chapters 6 and 7: vanishing points
    A_hat = np.array([[820.0, 0.0, 330.0], [0.0, 770.0, 235.0], [0.0, 0.0, 1.0]])
    p_v_star = vp.vanishing_pixels(A, np.eye(3), _DIRECTIONS)
    p_v = vp.vanishing_pixels(A, sc.R, _DIRECTIONS)
    ch6 = CalibrationErrorController(A_hat, sc.p_star, p_v_star)
    bounds = CalibrationBounds.from_nominal(A, (640, 480), 0.2)
    slow = TranslationGains(np.ones(3), gamma_from_pixel_degrees(1e-4, 1e-4, 1e-2, 9e4))
    ch7 = UncalibratedServo(np.vstack((sc.p_star, p_v_star)), 4, bounds, (4.0, 2.0, 1000.0),
                            slow, true_parameters(A, 1.5), check_gains=False)
    p_fv = np.vstack((sc.p, p_v))
    controllers = {
        "CameraInHandTracker": (ch3, sc.p, True),
        "CameraToHandTracker": (eye, sc.p, True),
        "DaisyChainTracker": (daisy, p_daisy, True),
        "CatadioptricTracker": (catadioptric, c_p, True),
        "CalibrationErrorController": (ch6, p_fv, False),
        "UncalibratedServo": (ch7, p_fv, False),
    }
    # the geometry's valid values
    rec = hg.EuclideanReconstructor(A, sc.p_star, sc.n_star)
    m_cur = rec.normalize(sc.p)
    s_ref, s_cur = camera.lift(c_star), camera.lift(c_p)
    m_hat_star = vp.normalized_estimates(np.linalg.inv(A_hat), sc.p_star)
    m_hat = vp.normalized_estimates(np.linalg.inv(A_hat), sc.p)
    R_hat = vp.estimated_rotation(p_v_star, p_v, A_hat)
    chain = daisy.chain
    v.update(
        A=A, A_hat=A_hat, p_star=sc.p_star, p=sc.p, n_star=sc.n_star, m_ref=rec.m_ref,
        m_cur=m_cur, X=sc.m, H=rec.homography(m_cur),
        G=hg.projective_homography(sc.p_star, sc.p), rec=rec, camera=PinholeCamera(A, (640, 480)),
        catadioptric=camera, c_star=c_star, c_p=c_p, s_ref=s_ref, s_cur=s_cur,
        G_s=cat.sphere_homography(s_ref, s_cur), sphere_rec=cat.SphereReconstructor(
            camera, c_star, catadioptric.rec.normal),
        p_v_star=p_v_star, p_v=p_v, R_hat=R_hat, M=vp.point_homography(m_hat_star, m_hat),
        R_bar=uc.rotation_bar_from_vanishing_points(p_v_star, p_v), R=sc.R,
        vanishing_rotation=vp.VanishingRotation(p_v_star, A_hat),
        uncalibrated=uc.UncalibratedReconstructor(np.vstack((sc.p_star, p_v_star)), 4),
        p_fv=p_fv, directions=_DIRECTIONS, chain=chain, p_pi=p_daisy[:4], p_pi_star=p_daisy[4:],
        m_s=chain.reconstruct(p_daisy[:4], p_daisy[4:]).m_star,
        m_r_star=chain.m_r_star, n_r_star=chain.n_r_star,
        desired=ch3.desired, c_desired=catadioptric.desired, t=1.0, xi=0.8, focal_u=800.0,
        beta=790.0, phi=1.5, u0=320.0, v0=240.0, q=np.array([0.9, 0.1, -0.3, 0.2]),
        R_r_star=R_r_star, n_patch=np.array([0.0, 0.0, 1.0]), A1=A1, A2=A2,
        p_r_star=p_r_star, i=0, alpha_i=1.1, s=_S, alpha_s=np.full(4, 0.9),
        views=sc.images[10], views_c=c_images[10], more=[sc.images[20], sc.images[30]],
        more_c=[c_images[20], c_images[30]], A_hat_inv=np.linalg.inv(A_hat),
        m_hat_star=m_hat_star, m_hat=m_hat, p_fv_star=np.vstack((sc.p_star, p_v_star)),
        times=sc.times, samples=np.column_stack((sc.images[:, :, 0], np.sin(sc.times))),
        signal=ch3.desired._signal,
        resolution=(640, 480))
    v["H_r"] = dc.normalized_homography(v["m_s"], chain.m_r_star)
    chain.reset()
    return Fixtures(v, controllers)
