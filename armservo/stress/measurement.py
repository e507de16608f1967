"""Fuzzing of the measurement path: randomized bad and good inputs into every public entry
point of :mod:`armservo.geometry` and :mod:`armservo.control` that takes pixels, points, a
homography, intrinsics, a normal, ``t`` or ``dt``.

Each case calls one entry point with one argument replaced by a mutation of a valid value
(a list, a string, a ragged list, complex or boolean numbers, a wrong shape, NaN or inf at
a random position, huge or tiny values, duplicate, collinear or mirrored points, a
singular or non-triangular ``A``, a zero normal, NaN, inf, negative ``t`` or ``dt``, times
far outside the desired sequence, ...) and classifies what happens:

- an exception that is not an :class:`~armservo.errors.ArmservoError` is *untyped*;
- a returned array (or number) with NaN or inf is a *NaN output* (documented NaN
  sentinels excepted: the normal of a pure rotation, ``z_hat`` of the laws without a
  depth estimate);
- a controller that rejected a sample and then answers the next valid sample differently
  from its twin, which never saw the bad sample, is *poisoned* (bit-identical outputs are
  required).

The fixtures are synthetic scenes built from :mod:`armservo.geometry` and
:mod:`armservo.control` only (no simulator). Everything is deterministic per seed.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import warnings
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from armservo.control.base import ServoOutput, TrackingGains
from armservo.control.calibration_error import CalibrationErrorController
from armservo.control.camera_to_hand import CameraToHandTracker
from armservo.control.catadioptric import build_catadioptric_tracker
from armservo.control.daisy_chain import DaisyChainTracker
from armservo.control.quaternion_tracking import CameraInHandTracker
from armservo.control.spline import SmoothSignal
from armservo.control.uncalibrated import (
    CalibrationBounds,
    TranslationGains,
    UncalibratedServo,
    gamma_from_pixel_degrees,
    true_parameters,
)
from armservo.errors import ArmservoError
from armservo.geometry import catadioptric as cat
from armservo.geometry import daisy_chain as dc
from armservo.geometry import homography as hg
from armservo.geometry import uncalibrated as uc
from armservo.geometry import vanishing as vp
from armservo.geometry.camera import PinholeCamera, intrinsics_from_angles
from armservo.geometry.rotations import quaternion_from_rotation

__all__ = ["fuzz_measurement", "ENTRY_POINTS"]

_MAX_EXAMPLES = 8
_RESET_EVERY = 200  # valid updates of a controller before it is rebuilt (no drift)
_CONTROLLER_SHARE = 0.3  # of the cases: a controller update and its follow-up


# --- synthetic scenes -----------------------------------------------------------------------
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
class _Fixtures:
    """Everything the entry points are called with, and the controllers."""

    values: dict  # name -> a valid value
    controllers: dict  # name -> (controller, valid pixels, has a depth estimate)


@lru_cache(maxsize=1)
def _fixtures() -> _Fixtures:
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
    return _Fixtures(v, controllers)


# --- the entry points -------------------------------------------------------------------
@dataclass(frozen=True)
class _Entry:
    """One public entry point: how to call it on the fixtures, the kind of each argument
    (None: not mutated)."""

    name: str
    args: tuple[str, ...]  # fixture names
    kinds: tuple[str | None, ...]
    call: Callable


def _e(name: str, args: str, kinds: str, call: Callable) -> _Entry:
    return _Entry(name, tuple(args.split()), tuple(None if k == "-" else k
                                                   for k in kinds.split()), call)


ENTRY_POINTS: tuple[_Entry, ...] = (
    _e("check_features", "p", "pixels", hg.check_features),
    _e("projective_homography", "p_star p", "pixels pixels", hg.projective_homography),
    _e("decompose_homography", "H m_ref n_star", "matrix points normal",
       hg.decompose_homography),
    _e("euclidean_homography", "G A m_ref", "matrix intrinsics points",
       lambda G, A, m: hg.euclidean_homography(G, A, m_ref=m)),
    _e("depth_ratios", "H m_ref m_cur", "matrix points points", hg.depth_ratios),
    _e("plane_basis", "n_star", "normal", hg.plane_basis),
    _e("EuclideanReconstructor", "A p_star n_star", "intrinsics pixels normal",
       hg.EuclideanReconstructor),
    _e("EuclideanReconstructor.reconstruct", "rec p", "- pixels",
       lambda rec, p: rec.reconstruct(p)),
    _e("EuclideanReconstructor.normalize", "rec p", "- pixels",
       lambda rec, p: rec.normalize(p)),
    _e("EuclideanReconstructor.homography", "rec m_cur", "- points",
       lambda rec, m: rec.homography(m)),
    _e("PinholeCamera", "A resolution", "intrinsics resolution", PinholeCamera),
    _e("PinholeCamera.project", "camera X", "- points3d", lambda c, X: c.project(X)),
    _e("PinholeCamera.normalize", "camera p", "- pixels", lambda c, p: c.normalize(p)),
    _e("PinholeCamera.check_in_image", "camera p", "- pixels",
       lambda c, p: c.check_in_image(p)),
    _e("intrinsics_from_angles", "focal_u beta phi u0 v0", "scalar scalar scalar scalar scalar",
       intrinsics_from_angles),
    _e("CatadioptricCamera", "A xi resolution", "intrinsics scalar resolution",
       cat.CatadioptricCamera),
    _e("CatadioptricCamera.project", "catadioptric X", "- points3d",
       lambda c, X: c.project(X, check_bounds=False)),
    _e("CatadioptricCamera.lift", "catadioptric c_p", "- pixels", lambda c, p: c.lift(p)),
    _e("check_sphere_points", "s_cur", "points", cat.check_sphere_points),
    _e("sphere_homography", "s_ref s_cur", "points points", cat.sphere_homography),
    _e("normalize_sphere_homography", "G_s s_ref s_cur", "matrix points points",
       cat.normalize_sphere_homography),
    _e("SphereReconstructor.reconstruct", "sphere_rec c_p", "- pixels",
       lambda r, p: r.reconstruct(p)),
    _e("rotation_from_homography", "R_hat", "matrix", vp.rotation_from_homography),
    _e("estimated_rotation", "p_v_star p_v A_hat", "pixels pixels intrinsics",
       vp.estimated_rotation),
    _e("homography_scale", "M R_hat", "matrix matrix", vp.homography_scale),
    _e("quaternion_estimate", "R_hat", "matrix", vp.quaternion_estimate),
    _e("vanishing_pixels", "A R directions", "intrinsics matrix points3d",
       vp.vanishing_pixels),
    _e("VanishingRotation.__call__", "vanishing_rotation p_v", "- pixels",
       lambda f, p: f(p)),
    _e("rotation_bar_from_vanishing_points", "p_v_star p_v", "pixels pixels",
       uc.rotation_bar_from_vanishing_points),
    _e("uncalibrated_homography", "p_star p R_bar", "pixels pixels matrix",
       uc.uncalibrated_homography),
    _e("measurable_quaternion", "R_bar", "matrix", uc.measurable_quaternion),
    _e("UncalibratedReconstructor.measure", "uncalibrated p_fv", "- pixels",
       lambda r, p: r.measure(p)),
    _e("DaisyChainReconstructor.reconstruct", "chain p_pi p_pi_star", "- pixels pixels",
       lambda c, p, q: c.reconstruct(p, q)),
    _e("normalized_homography", "m_s m_r_star", "points points", dc.normalized_homography),
    _e("decompose_with_normal", "H_r n_r_star m_s", "matrix normal points",
       lambda H, n, m: dc.decompose_with_normal(dc.inverse3(np.asarray(H)) if isinstance(
           H, np.ndarray) and H.shape == (3, 3) and H.dtype == float else H, n, m)),
    _e("quaternion_from_rotation", "R", "matrix", quaternion_from_rotation),
    _e("rotation_from_quaternion_441", "q", "vector", dc.rotation_from_quaternion_441),
    _e("quaternion_441_from_rotation", "R", "matrix", dc.quaternion_441_from_rotation),
    _e("reference_normal", "R_r_star m_r_star n_patch", "matrix points vector",
       dc.reference_normal),
    _e("DaisyChainReconstructor", "A1 A2 p_r_star R_r_star", "intrinsics intrinsics pixels matrix",
       dc.DaisyChainReconstructor),
    _e("DaisyChainReconstructor.desired_depth_ratios", "chain m_r_star i alpha_i",
       "- points scalar scalar", lambda c, m, i, a: c.desired_depth_ratios(m, i, a)),
    _e("depths_from_known_patch", "A2 p_r_star s", "intrinsics pixels points3d",
       dc.depths_from_known_patch),
    _e("sphere_depth_ratios", "G_s s_ref", "matrix points", cat.sphere_depth_ratios),
    _e("pinhole_depth_ratios", "alpha_s s_ref s_cur", "vector points points",
       cat.pinhole_depth_ratios),
    _e("SphereReconstructor", "catadioptric c_star n_star", "- pixels normal",
       cat.SphereReconstructor),
    _e("estimate_sphere_normal", "catadioptric c_star views_c more_c", "- pixels pixels -",
       lambda c, p, v, more: cat.estimate_sphere_normal(c, p, [v, *more])),
    _e("estimate_reference_normal", "A p_star views more", "intrinsics pixels pixels -",
       lambda A, p, v, more: hg.estimate_reference_normal(A, p, [v, *more])),
    _e("normalized_estimates", "A_hat_inv p", "matrix pixels", vp.normalized_estimates),
    _e("vanishing.point_homography", "m_hat_star m_hat", "points points", vp.point_homography),
    _e("calibration_error_matrix", "A_hat A", "intrinsics intrinsics",
       vp.calibration_error_matrix),
    _e("VanishingRotation", "p_v_star A_hat", "pixels intrinsics", vp.VanishingRotation),
    _e("homography_dlt", "p_star p", "pixels pixels", uc.homography_dlt),
    _e("project_directions", "A R directions", "intrinsics matrix points3d",
       uc.project_directions),
    _e("UncalibratedReconstructor", "p_fv_star", "pixels",
       lambda p: uc.UncalibratedReconstructor(p, 4)),
    _e("CalibrationErrorController", "A_hat p_star p_v_star", "intrinsics pixels pixels",
       CalibrationErrorController),
    _e("SmoothSignal", "times samples", "vector points", SmoothSignal),
    _e("SmoothSignal.__call__", "signal t", "- time", lambda f, t: f(t)),
    _e("DesiredImageTrajectory.sample", "desired t", "- time", lambda d, t: d.sample(t)),
    _e("CatadioptricDesiredTrajectory.sample", "c_desired t", "- time",
       lambda d, t: d.sample(t)),
)


# --- mutations -----------------------------------------------------------------------------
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


def _mutations(kind: str) -> tuple[str, ...]:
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


def _mutate(x, kind: str, how: str, rng: np.random.Generator):
    if kind == "intrinsics":
        return _mutate_intrinsics(np.asarray(x, float), how, rng)
    if kind == "matrix":
        return _mutate_matrix(np.asarray(x, float), how, rng)
    if kind in ("pixels", "points", "points3d", "normal", "vector"):
        return _mutate_array(np.asarray(x, float), kind, how, rng)
    if kind == "resolution":
        return _mutate_resolution(x, how)
    return _mutate_scalar(float(x), kind, how)


# --- classification ----------------------------------------------------------------------------
def _non_finite(x, path: str = "") -> str | None:
    """The path of the first NaN or inf in a returned value (None if all finite)."""
    if isinstance(x, np.ndarray):
        if x.dtype.kind in "fc" and not np.all(np.isfinite(x)):
            return path or "array"
        return None
    if isinstance(x, float | np.floating):
        return None if math.isfinite(x) else (path or "number")
    if isinstance(x, list | tuple):
        for k, item in enumerate(x):
            bad = _non_finite(item, f"{path}[{k}]")
            if bad:
                return bad
        return None
    if isinstance(x, dict):
        for k, item in x.items():
            bad = _non_finite(item, f"{path}.{k}")
            if bad:
                return bad
        return None
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        for f in dataclasses.fields(x):
            item = getattr(x, f.name)
            # the documented sentinel: the normal of a pure rotation is unobservable
            if f.name == "n" and isinstance(item, np.ndarray) and np.all(np.isnan(item)):
                continue
            bad = _non_finite(item, f"{path}.{f.name}")
            if bad:
                return bad
    return None


def _servo_non_finite(out: ServoOutput, has_depth: bool) -> str | None:
    fields = {"twist": out.twist, "e": out.e, "q_tilde": out.q_tilde, "p_d": out.p_d,
              "extra": out.extra}
    if has_depth:  # z_hat is NaN by design in the laws without a depth estimate
        fields["z_hat"] = out.z_hat
    return _non_finite(fields)


def _same_output(a: ServoOutput, b: ServoOutput) -> bool:
    """Bit-identical outputs (NaN equal to NaN)."""
    def eq(x, y) -> bool:
        if isinstance(x, dict):
            return x.keys() == y.keys() and all(eq(x[k], y[k]) for k in x)
        return np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)

    return all(eq(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))


class _Counts:
    def __init__(self) -> None:
        self.cases = self.untyped = self.nan = self.poisoned = 0
        self.examples: list[str] = []
        self.outcomes: Counter = Counter()  # (call, "accepted" or the error class)

    def example(self, what: str, text: str) -> None:
        if len(self.examples) < _MAX_EXAMPLES:
            self.examples.append(f"{what}: {text}"[:200])

    def call(self, what: str, fn: Callable, *args, check=_non_finite):
        """``fn(*args)`` classified; returns ``(ok, result)``."""
        try:
            out = fn(*args)
        except ArmservoError as exc:
            self.outcomes[what, type(exc).__name__] += 1
            return False, None
        except Exception as exc:  # noqa: BLE001 - what the fuzzer counts
            self.outcomes[what, "untyped " + type(exc).__name__] += 1
            self.untyped += 1
            self.example(what, f"untyped {type(exc).__name__}: {exc}")
            return False, None
        self.outcomes[what, "accepted"] += 1
        bad = check(out)
        if bad:
            self.nan += 1
            self.example(what, f"NaN or inf in {bad}")
        return True, out


class _ControllerPair:
    """A controller and its twin, kept in lockstep on the accepted samples."""

    def __init__(self, name: str, pristine, p: np.ndarray, has_depth: bool):
        self.name, self.pristine, self.p, self.has_depth = name, pristine, p, has_depth
        self.k = 0
        self.rebuild()

    def rebuild(self) -> None:
        self.ctrl = copy.deepcopy(self.pristine)
        self.twin = copy.deepcopy(self.pristine)
        self.valid_updates = 0

    def next_time(self) -> float:
        self.k += 1
        return 0.01 * (self.k % 290)  # inside the desired span [0, 3] s

    def check(self, out) -> str | None:
        return _servo_non_finite(out, self.has_depth)


def _controller_case(pair: _ControllerPair, counts: _Counts, rng: np.random.Generator) -> None:
    slot = int(rng.integers(4))  # 0: pixels, 1: t, 2: dt, 3: a valid sample
    t, dt = pair.next_time(), 1e-3
    args = [pair.p.copy(), t, dt]
    what = f"{pair.name}.update"
    if slot < 3:
        kind = ("pixels", "time", "dt")[slot]
        hows = _mutations(kind)
        how = hows[int(rng.integers(len(hows)))]
        args[slot] = _mutate(args[slot], kind, how, rng)
        what = f"{what}[{('p', 't', 'dt')[slot]}={how}]"
    ok, _ = counts.call(what, pair.ctrl.update, *args, check=pair.check)
    if ok:  # accepted: the twin sees it too
        try:
            pair.twin.update(*args)
        except Exception as exc:  # noqa: BLE001 - a twin that disagrees is a finding
            counts.poisoned += 1
            counts.example(what, f"the twin rejected an accepted sample: {exc}")
            pair.rebuild()
            return
    # the next valid samples: bit-identical to the twin's
    for _ in range(1 if ok else 2):
        t_next = pair.next_time()
        ok_c, out_c = counts.call(f"{pair.name}.update[valid after {what}]", pair.ctrl.update,
                                  pair.p, t_next, dt, check=pair.check)
        try:
            out_t = pair.twin.update(pair.p, t_next, dt)
        except ArmservoError:
            out_t = None
        if (out_c is None) != (out_t is None) or (out_c is not None
                                                 and not _same_output(out_c, out_t)):
            counts.poisoned += 1
            counts.example(what, "the next valid update differs from the twin's")
            pair.rebuild()
            return
        pair.valid_updates += 1
    if pair.valid_updates >= _RESET_EVERY:
        pair.rebuild()


def _fuzz(n_cases: int, seed: int) -> _Counts:
    fx = _fixtures()
    rng = np.random.default_rng(seed)
    counts = _Counts()
    pairs = [_ControllerPair(name, c, p, depth) for name, (c, p, depth)
             in fx.controllers.items()]
    values = {k: copy.deepcopy(v) for k, v in fx.values.items()}
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        # a silently discarded imaginary part is a finding: it raises, counted untyped
        warnings.simplefilter("error", np.exceptions.ComplexWarning)
        for _ in range(int(n_cases)):
            counts.cases += 1
            if rng.random() < _CONTROLLER_SHARE:
                _controller_case(pairs[int(rng.integers(len(pairs)))], counts, rng)
                continue
            entry = ENTRY_POINTS[int(rng.integers(len(ENTRY_POINTS)))]
            args = [values[a] for a in entry.args]
            slots = [k for k, kind in enumerate(entry.kinds) if kind is not None]
            k = slots[int(rng.integers(len(slots)))]
            hows = _mutations(entry.kinds[k])
            how = hows[int(rng.integers(len(hows)))]
            args[k] = _mutate(args[k], entry.kinds[k], how, rng)
            counts.call(f"{entry.name}[{entry.args[k]}={how}]", entry.call, *args)
    return counts


def fuzz_measurement(n_cases: int, seed: int = 0) -> dict:
    """Randomized bad and good inputs into every measurement entry point.

    Parameters
    ----------
    n_cases : int
        Number of cases (one call each, a controller case also its follow-up valid
        samples).
    seed : int
        The cases are a deterministic function of the seed.

    Returns
    -------
    dict
        ``cases``; ``untyped_errors`` (exceptions that are not an
        :class:`~armservo.errors.ArmservoError`); ``nan_outputs`` (returned values with NaN
        or inf, documented sentinels excepted); ``poisoned_controllers`` (a rejected
        sample changed the next valid update); ``examples`` (short descriptions of the
        first failures).
    """
    counts = _fuzz(n_cases, seed)
    return {"cases": counts.cases, "untyped_errors": counts.untyped,
            "nan_outputs": counts.nan, "poisoned_controllers": counts.poisoned,
            "examples": counts.examples}
