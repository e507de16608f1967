"""Euclidean reconstruction of a catadioptric view against the reference pixels ``p*``
(5-16): the sphere homography decomposed by
:func:`~armservo.geometry.homography.decompose_2_4`, its physical candidate kept."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo._values import mat3_of, vec3, vec3_of
from armservo.errors import InvalidMeasurementError
from armservo.geometry.catadioptric.camera import CatadioptricCamera
from armservo.geometry.catadioptric.sphere import (
    check_sphere_points,
    depth_ratios_5_16,
    normalize_sphere_homography,
    scale_sphere_5_16,
    sphere_homography,
    sphere_points_status,
)
from armservo.geometry.checks import as_pixels, as_scalar
from armservo.geometry.homography.decomposition import (
    decompose_2_4,
    decompose_homography,
    plane_basis,
    so3_projection,
)
from armservo.geometry.homography.reconstruction import failed_reconstruction
from armservo.geometry.homography.selection import select_candidate, shared_normal
from armservo.geometry.linalg3 import all_finite
from armservo.geometry.projective import ReferenceHomography, homography_to_reference

__all__ = ["estimate_sphere_normal", "reconstruct_5_16", "SphereReconstruction",
           "SphereReconstructor"]


@kernel
def reconstruct_5_16(s: np.ndarray, s_ref: np.ndarray, T_ref: np.ndarray, C_ref: np.ndarray,
                     normal: np.ndarray, has_normal: bool, previous_R: np.ndarray,
                     has_previous: bool, check: bool):
    """``R``, ``x_f/d*``, ``n*``, ``alpha`` and ``H`` of the sphere points ``s`` against
    the reference ``s_ref`` (its part precomputed by
    :func:`~armservo.geometry.projective.reference_basis`, not affine), (5-16).

    With ``check`` and more than four points, :func:`sphere_points_status` first; then the
    homography, :func:`scale_sphere_5_16`, the decomposition :func:`decompose_2_4` and
    :func:`select_candidate` (visible, the normal, continuity), and
    :func:`depth_ratios_5_16`. A pure rotation: ``R`` the rotation nearest ``H``, ``t = 0``
    and the normal kept (NaN if unknown).

    Returns
    -------
    status : int
        ``OK`` or the first failure; the detail is that of :meth:`SphereReconstructor.
        reconstruct`.
    R : (3, 3), t : (3,), n : (3,), alpha : (N,), H : (3, 3)
    """
    N = s.shape[0]
    if check and N > 4:
        status = sphere_points_status(s)[0]
        if status != st.OK:
            return failed_reconstruction(status, N)
    status, G = homography_to_reference(s_ref, T_ref, C_ref, s, False)
    if status == st.OK and not all_finite(G):  # points too close for double precision
        status = st.DEGENERATE
    if status != st.OK:
        return failed_reconstruction(status, N)
    status, H = scale_sphere_5_16(G, s_ref, s)  # (5-16)
    if status != st.OK:
        return failed_reconstruction(status, N)
    count, Rs, ts, ns, vis = decompose_2_4(H, s_ref)
    if count == 0:  # pure rotation: x_f = 0, n unobservable
        R, t = mat3_of(so3_projection(H)), vec3(0.0, 0.0, 0.0)
        n = vec3_of(normal) if has_normal else vec3(np.nan, np.nan, np.nan)
    else:
        status, k = select_candidate(ns, Rs, vis, normal, has_normal, previous_R,
                                     has_previous)
        if status != st.OK:
            return failed_reconstruction(status, N)
        R, t, n = mat3_of(Rs[k]), vec3_of(ts[k]), vec3_of(ns[k])
    status, alpha = depth_ratios_5_16(H, s_ref)  # (5-16)
    if status != st.OK:
        return failed_reconstruction(status, N)
    return st.OK, R, t, n, alpha, H


def estimate_sphere_normal(camera: CatadioptricCamera, p_ref: np.ndarray,
                           images: list[np.ndarray], min_translation: float = 1e-3
                           ) -> np.ndarray:
    """The normal ``n*`` in F*, shared by several views (the sphere version of
    :func:`armservo.geometry.homography.estimate_reference_normal`).

    Raises
    ------
    DecompositionError
        Fewer than two views with translation.
    InvalidMeasurementError
        Malformed pixels.
    """
    min_translation = as_scalar(min_translation, "min_translation")
    s_ref = camera.lift(p_ref)
    sets = []
    for p in images:
        s = camera.lift(p)
        H = normalize_sphere_homography(sphere_homography(s_ref, s), s_ref, s)
        cands = [c for c in decompose_homography(H, s_ref) if c.visible]
        if not cands or np.isnan(cands[0].n).any():
            continue
        if min(np.linalg.norm(c.t) for c in cands) < min_translation:
            continue
        sets.append([c.n for c in cands])
    return shared_normal(sets)


@dataclass
class SphereReconstruction:
    """Euclidean reconstruction of one catadioptric view against the reference, (5-16).

    Attributes
    ----------
    R : numpy.ndarray, shape (3, 3)
        Rotation of F* relative to F.
    t : numpy.ndarray, shape (3,)
        ``x_f / d*`` in F.
    n : numpy.ndarray, shape (3,)
        ``n*`` in F*.
    alpha : numpy.ndarray, shape (N,)
        ``L_i*/L_i``.
    H : numpy.ndarray, shape (3, 3)
    s : numpy.ndarray, shape (N, 3)
        Current sphere points ``m_si``.
    """

    R: np.ndarray
    t: np.ndarray
    n: np.ndarray
    alpha: np.ndarray
    H: np.ndarray
    s: np.ndarray


class SphereReconstructor:
    """``R``, ``x_f/d*`` and ``alpha_i`` of each catadioptric image against ``p*``, (5-16).

    The physical decomposition is kept by the plane in front of the reference
    viewpoint, the known normal ``n*`` and continuity with the previous rotation.

    Parameters
    ----------
    camera : CatadioptricCamera
    p_ref : numpy.ndarray, shape (N, 2)
        Reference pixels ``p*``.
    normal : numpy.ndarray, shape (3,), optional
        ``n*`` in F*, if known (see :func:`estimate_sphere_normal`).

    Raises
    ------
    InvalidMeasurementError, InsufficientFeaturesError, DegenerateFeaturesError
        Bad reference pixels, or a bad normal (wrong shape, NaN, zero).
    """

    def __init__(self, camera: CatadioptricCamera, p_ref: np.ndarray,
                 normal: np.ndarray | None = None):
        self.camera = camera
        self.p_ref = as_pixels(p_ref, "reference pixels")
        self.s_ref = check_sphere_points(camera.lift(self.p_ref), "reference sphere points")
        self.reference = ReferenceHomography(self.s_ref, False, "reference sphere points")
        self.normal = None if normal is None else plane_basis(normal)[2]
        self.previous_R: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the previous rotation (the continuity prior)."""
        self.previous_R = None

    def state(self) -> tuple:
        """What a reconstruction may change: the continuity prior and the normal."""
        return (None if self.previous_R is None else self.previous_R.copy(), self.normal)

    def restore(self, state: tuple) -> None:
        """Undo the reconstructions since :meth:`state`."""
        self.previous_R, self.normal = state

    def reconstruct(self, p: np.ndarray, check: bool = True) -> SphereReconstruction:
        """Reconstruction of the view with pixels ``p`` (N, 2).

        The continuity prior (and an unknown normal) change only when the reconstruction
        succeeds.

        Raises
        ------
        InvalidMeasurementError
            Malformed pixels, or a number other than the reference's.
        GeometryError
            Degenerate input, or no physical decomposition.
        """
        s = self.camera.lift(p)
        if s.shape[0] != self.s_ref.shape[0]:
            raise InvalidMeasurementError(
                f"expected {self.s_ref.shape[0]} feature points, got {s.shape[0]}")
        if check and s.shape[0] > 4:
            check_sphere_points(s, "current sphere points")
        if check and s.shape[0] > 4:
            check_sphere_points(s, "current sphere points")  # the detail of a failure
        has_prev, has_normal = self.previous_R is not None, self.normal is not None
        status, R, t, n, alpha, H = reconstruct_5_16(
            s, self.s_ref, self.reference.T_ref, self.reference.C_ref,
            self.normal if has_normal else np.zeros(3), has_normal,
            self.previous_R if has_prev else np.eye(3), has_prev, False)
        st.raise_for(status, _WHERE.get(status, "sphere homography"),
                     _DETAIL.get(status, ""))
        if self.normal is None and not np.isnan(n).any():  # accepted: learn the normal
            self.normal = n
        self.previous_R = R
        return SphereReconstruction(R, t, n, alpha, H, s)

    @property
    def kernel_data(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(s_ref, T_ref, C_ref)`` for :func:`reconstruct_5_16`."""
        return self.s_ref, self.reference.T_ref, self.reference.C_ref


# the names and the details of the failures, as the Python steps raised them
_WHERE = {st.DEGENERATE: "current sphere points", st.NONFINITE: "current sphere points",
          st.NOT_VISIBLE: "decomposition", st.AMBIGUOUS: "decomposition"}
_DETAIL = {st.NEGATIVE_DEPTH: "the homography gives depth ratios of both signs"}
