"""Euclidean reconstruction of a catadioptric view against the reference pixels ``p*``
(5-16): the sphere homography decomposed by
:func:`~armservo.geometry.homography.decompose_2_4`, its physical candidate kept."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armservo.errors import InvalidMeasurementError
from armservo.geometry.catadioptric.camera import CatadioptricCamera
from armservo.geometry.catadioptric.sphere import (
    _normalize_sphere_homography,
    _sphere_depth_ratios,
    check_sphere_points,
    normalize_sphere_homography,
    sphere_homography,
)
from armservo.geometry.checks import as_pixels, as_scalar
from armservo.geometry.homography.decomposition import (
    _decompose_homography,
    decompose_homography,
    plane_basis,
)
from armservo.geometry.homography.selection import _select_solution, shared_normal
from armservo.geometry.projective import ReferenceHomography
from armservo.geometry.rotations import project_to_so3

__all__ = ["estimate_sphere_normal", "SphereReconstruction", "SphereReconstructor"]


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
        # s is checked (lift): the unchecked steps of the same functions
        H = _normalize_sphere_homography(self.reference.homography(s, "current sphere points"),
                                         self.s_ref, s)
        R, t, n = self._select(H)
        alpha = _sphere_depth_ratios(H, self.s_ref)
        if self.normal is None and not np.isnan(n).any():  # accepted: learn the normal
            self.normal = n
        self.previous_R = R
        return SphereReconstruction(R, t, n, alpha, H, s)

    def _select(self, H: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        sols = _decompose_homography(H, self.s_ref, self.normal)  # H normalized above
        if len(sols) == 1:  # pure rotation: x_f = 0, n unobservable
            n = self.normal if self.normal is not None else np.full(3, np.nan)
            return project_to_so3(H), np.zeros(3), n
        best = _select_solution(sols, self.normal, self.previous_R)
        return best.R, best.t, best.n
