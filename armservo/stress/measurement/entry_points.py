"""The public entry points the measurement fuzzer calls: how to call each on the fixtures,
and the kind of each argument it mutates."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from armservo.control.calibration_error import CalibrationErrorController
from armservo.control.spline import SmoothSignal
from armservo.geometry import catadioptric as cat
from armservo.geometry import daisy_chain as dc
from armservo.geometry import homography as hg
from armservo.geometry import uncalibrated as uc
from armservo.geometry import vanishing as vp
from armservo.geometry.camera import PinholeCamera, intrinsics_from_angles
from armservo.geometry.linalg3 import inverse3
from armservo.geometry.rotations import quaternion_from_rotation

__all__ = ["Entry", "ENTRY_POINTS"]


@dataclass(frozen=True)
class Entry:
    """One public entry point: how to call it on the fixtures, the kind of each argument
    (None: not mutated)."""

    name: str
    args: tuple[str, ...]  # fixture names
    kinds: tuple[str | None, ...]
    call: Callable


def _e(name: str, args: str, kinds: str, call: Callable) -> Entry:
    return Entry(name, tuple(args.split()), tuple(None if k == "-" else k
                                                   for k in kinds.split()), call)


ENTRY_POINTS: tuple[Entry, ...] = (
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
       lambda H, n, m: dc.decompose_with_normal(inverse3(np.asarray(H)) if isinstance(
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

