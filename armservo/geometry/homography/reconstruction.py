"""Euclidean reconstruction of a view against the reference pixels ``p*``, (2-4):
``R``, ``x_f / d*``, ``n*`` and the depth ratios ``alpha_i = z_i* / z_i``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo._values import eye3, mat3_of, vec3, vec3_of
from armservo.errors import DecompositionError, InvalidMeasurementError
from armservo.geometry.camera.intrinsics import validate_intrinsics
from armservo.geometry.camera.sensor import normalize_2_6
from armservo.geometry.checks import as_matrix3, as_pixels, as_points, as_scalar
from armservo.geometry.homography.decomposition import (
    decompose_2_4,
    decompose_homography,
    known_normal_2_4,
    plane_basis,
    so3_projection,
)
from armservo.geometry.homography.estimation import check_features, scale_euclidean_2_4
from armservo.geometry.homography.selection import select_candidate, shared_normal
from armservo.geometry.linalg3 import dot, mv
from armservo.geometry.projective import homography_to_reference, reference_basis

__all__ = ["depth_ratios_2_4", "reconstruct_2_4", "failed_reconstruction", "depth_ratios",
           "Reconstruction",
           "EuclideanReconstructor", "estimate_reference_normal"]


@kernel
def depth_ratios_2_4(H: np.ndarray, m_ref: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``alpha_i = z_i*/z_i`` from ``m_i = alpha_i H m_i*`` (2-4), least squares along each
    ray: ``alpha_i = m_i . (H m_i*) / |H m_i*|^2``."""
    out = np.empty(m.shape[0])
    for i in range(m.shape[0]):
        Hm = mv(H, m_ref[i])
        out[i] = dot(m[i], Hm) / dot(Hm, Hm)
    return out


@kernel
def reconstruct_2_4(m: np.ndarray, m_ref: np.ndarray, T_ref: np.ndarray, C_ref: np.ndarray,
                    basis: np.ndarray, has_normal: bool, previous_R: np.ndarray,
                    has_previous: bool):
    """``R``, ``x_f/d*``, ``n*``, ``alpha`` and ``H`` of a view against the reference (2-4).

    The homography of ``m`` (normalized coordinates) to ``m_ref`` (its reference part
    precomputed by :func:`~armservo.geometry.projective.reference_basis`); with the
    normal known (``basis`` rows ``a1, a2, n*``) the closed form of
    :func:`known_normal_2_4`; otherwise, or when ``H`` does not fit it, the decomposition
    :func:`decompose_2_4` and :func:`select_candidate`. A pure rotation keeps the normal.

    Returns
    -------
    status : int
    R : (3, 3), t : (3,), n : (3,), alpha : (N,), H : (3, 3)
    """
    N = m.shape[0]
    status, H_raw = homography_to_reference(m_ref, T_ref, C_ref, m, True)
    if status != st.OK:
        return failed_reconstruction(status, N)
    if has_normal:
        status, H, R, t = known_normal_2_4(H_raw, basis[2], basis[0], basis[1], m_ref)
        if status == st.OK:
            alpha = depth_ratios_2_4(H, m_ref, m)
            if not alpha.min() > 0.0:
                return failed_reconstruction(st.NEGATIVE_DEPTH, N)
            return st.OK, R, t, vec3_of(basis[2]), alpha, H
    status, H = scale_euclidean_2_4(H_raw, m_ref)
    if status != st.OK:
        return failed_reconstruction(status, N)
    count, Rs, ts, ns, vis = decompose_2_4(H, m_ref)
    if count == 0:  # pure rotation: x_f = 0, the normal is unobservable
        n = vec3_of(basis[2]) if has_normal else vec3(np.nan, np.nan, np.nan)
        R, t = mat3_of(so3_projection(H)), vec3(0.0, 0.0, 0.0)
    else:
        status, k = select_candidate(ns, Rs, vis, basis[2], has_normal, previous_R,
                                     has_previous)
        if status != st.OK:
            return failed_reconstruction(status, N)
        R, t, n = mat3_of(Rs[k]), vec3_of(ts[k]), vec3_of(ns[k])
    alpha = depth_ratios_2_4(H, m_ref, m)
    if not alpha.min() > 0.0:
        return failed_reconstruction(st.NEGATIVE_DEPTH, N)
    return st.OK, R, t, n, alpha, H


@kernel
def failed_reconstruction(status: int, N: int):
    """What :func:`reconstruct_2_4` returns with a failed ``status``."""
    z3 = vec3(0.0, 0.0, 0.0)
    return status, eye3(), z3, z3, np.zeros(N), eye3()


def depth_ratios(H: np.ndarray, m_ref: np.ndarray, m_cur: np.ndarray | None = None,
                 out: np.ndarray | None = None) -> np.ndarray:
    """Depth ratios ``alpha_i = z_i*/z_i`` from ``m_i = alpha_i H m_i*``, (2-4).

    With ``m_cur`` the least-squares ratio along each ray, else ``1 / (H m_i*)_z``.

    Raises
    ------
    InvalidMeasurementError
        Malformed arrays (rows of ``m_cur`` other than those of ``m_ref``).
    DecompositionError
        A point that ``H`` maps to infinity (an infinite ratio).
    """
    H = as_matrix3(H, "homography")
    m_ref = as_points(m_ref, 3, "reference points")
    if m_cur is not None:
        m_cur = as_points(m_cur, 3, "current points", rows=m_ref.shape[0])
    a = _depth_ratios(H, m_ref, m_cur)
    if out is None:
        return a
    out[:] = a
    return out


def _depth_ratios(H: np.ndarray, m_ref: np.ndarray, m_cur: np.ndarray | None) -> np.ndarray:
    """:func:`depth_ratios` of checked arrays."""
    try:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            a = 1.0 / (m_ref @ H[2]) if m_cur is None else depth_ratios_2_4(H, m_ref, m_cur)
    except ZeroDivisionError:  # the kernel's H m_i* = 0
        a = np.array([np.inf])
    if not np.all(np.isfinite(a)):
        raise DecompositionError("depth ratios: the homography maps a point to infinity")
    return a


@dataclass
class Reconstruction:
    """Euclidean reconstruction of the current view relative to the reference, (2-4).

    Attributes
    ----------
    R : numpy.ndarray, shape (3, 3)
        Rotation of F* relative to F.
    t : numpy.ndarray, shape (3,)
        ``x_f / d*``.
    n : numpy.ndarray, shape (3,)
        ``n*`` in F*.
    alpha : numpy.ndarray, shape (N,)
        Depth ratios ``z_i* / z_i``.
    H : numpy.ndarray, shape (3, 3)
        Normalized Euclidean homography.
    m : numpy.ndarray, shape (N, 3)
        Normalized current coordinates ``m_i``.
    """

    R: np.ndarray
    t: np.ndarray
    n: np.ndarray
    alpha: np.ndarray
    H: np.ndarray
    m: np.ndarray


class EuclideanReconstructor:
    """``R``, ``x_f/d*`` and ``alpha_i`` of each new image against the reference ``p*``.

    With the normal ``n*`` known, :func:`known_normal_2_4` gives the physical branch
    directly; otherwise (or when ``H`` does not fit it) the decomposition's candidates
    are selected by visibility, the normal and continuity with the previous tick.

    Parameters
    ----------
    A : numpy.ndarray, shape (3, 3)
        Intrinsics used for the reconstruction (a best guess in Chapter 6).
    p_ref : numpy.ndarray, shape (N, 2)
        Reference pixels ``p*``.
    normal : numpy.ndarray, shape (3,), optional
        ``n*`` in F*, if known (see :func:`estimate_reference_normal`).

    Raises
    ------
    CameraParameterError
        Bad ``A``.
    InvalidMeasurementError, InsufficientFeaturesError, DegenerateFeaturesError
        Bad reference pixels (:func:`check_features`), or a bad normal (wrong shape, NaN,
        zero).
    """

    def __init__(self, A: np.ndarray, p_ref: np.ndarray, normal: np.ndarray | None = None):
        self.A = validate_intrinsics(A)
        self.A_inv = np.linalg.inv(self.A)
        self.p_ref = check_features(p_ref, "reference features")
        self.m_ref = self.normalize(self.p_ref)
        status, self._T_ref, self._C_ref = reference_basis(self.m_ref, True)
        st.raise_for(status, "reference features")
        self._normal: np.ndarray | None = None
        self._basis = np.zeros((3, 3))
        self.normal = normal
        self.previous_R: np.ndarray | None = None

    @property
    def normal(self) -> np.ndarray | None:
        """The plane normal ``n*`` in F* (None until known)."""
        return self._normal

    @normal.setter
    def normal(self, n) -> None:
        if n is None:
            self._normal = None
            return
        a1, a2, nn = plane_basis(n)
        self._normal = nn
        self._basis = np.vstack((a1, a2, nn))

    def reset(self) -> None:
        """Forget the previous rotation (the continuity prior)."""
        self.previous_R = None

    def state(self) -> tuple:
        """What a reconstruction may change: the continuity prior and the normal."""
        return (None if self.previous_R is None else self.previous_R.copy(), self._normal,
                self._basis)

    def restore(self, state: tuple) -> None:
        """Undo the reconstructions since :meth:`state` (bit for bit: the normal and its
        basis are put back, not recomputed)."""
        self.previous_R, self._normal, self._basis = state

    def normalize(self, p: np.ndarray) -> np.ndarray:
        """``m = A^-1 p`` of pixels (N, 2), rows ``(x, y, 1)``.

        Raises
        ------
        InvalidMeasurementError
            Not pixels (:func:`~armservo.geometry.checks.as_pixels`).
        """
        return normalize_2_6(self.A_inv, as_pixels(p))

    def raw_homography(self, m: np.ndarray) -> np.ndarray:
        """``H`` up to scale with ``m_i ~ H m_i*`` (normalized coordinates, (2-4)).

        Raises
        ------
        InvalidMeasurementError
            ``m`` not (N, 3) finite rows, N that of the reference.
        DegenerateFeaturesError
            Degenerate points.
        """
        m = as_points(m, 3, "normalized coordinates", rows=self.m_ref.shape[0])
        status, H = homography_to_reference(self.m_ref, self._T_ref, self._C_ref, m, True)
        st.raise_for(status, "current features")
        return H

    def homography(self, m: np.ndarray) -> np.ndarray:
        """The normalized Euclidean homography ``H`` with ``m_i ~ H m_i*``, (2-4).

        Raises
        ------
        GeometryError
            See :meth:`raw_homography`; a singular ``H`` or depths of both signs.
        """
        status, H = scale_euclidean_2_4(self.raw_homography(m), self.m_ref)
        st.raise_for(status, "homography",
                     "the homography maps some reference points behind the camera"
                     if status == st.NEGATIVE_DEPTH else "")
        return H

    def reconstruct(self, p: np.ndarray, check: bool = True) -> Reconstruction:
        """Reconstruction of the view with pixels ``p`` (N, 2), (2-4).

        ``check = False`` skips the degeneracy tests of :func:`check_features` (the
        homography kernel still refuses degenerate points); the conversion is always done.
        The continuity prior changes only when the reconstruction succeeds.

        Raises
        ------
        InvalidMeasurementError
            Malformed pixels, or a number of points other than the reference's.
        InsufficientFeaturesError, DegenerateFeaturesError, DecompositionError
            Too few or degenerate points, or no physical decomposition.
        """
        if check:
            p = check_features(p, "current features")
        else:
            p = as_pixels(p, "current features")
        if p.shape[0] != self.p_ref.shape[0]:
            raise InvalidMeasurementError(
                f"expected {self.p_ref.shape[0]} feature points, got {p.shape[0]}")
        m = normalize_2_6(self.A_inv, p)
        has_prev = self.previous_R is not None
        status, R, t, n, alpha, H = reconstruct_2_4(
            m, self.m_ref, self._T_ref, self._C_ref, self._basis, self._normal is not None,
            self.previous_R if has_prev else self._basis, has_prev)
        st.raise_for(status, "reconstruction",
                     "the homography maps some reference points behind the camera"
                     if status == st.NEGATIVE_DEPTH else "")
        if self._normal is None and np.all(np.isfinite(n)):
            self.normal = n
        self.previous_R = R
        return Reconstruction(R, t, n, alpha, H, m)

    @property
    def kernel_data(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(m_ref, T_ref, C_ref, basis)`` for :func:`reconstruct_2_4`."""
        return self.m_ref, self._T_ref, self._C_ref, self._basis


def estimate_reference_normal(A: np.ndarray, p_ref: np.ndarray, images: list[np.ndarray],
                              min_translation: float = 1e-3) -> np.ndarray:
    """The normal ``n*`` of the reference plane in F*, the one shared by several views.

    Each view's decomposition has two visible candidates; the true ``n*`` is common to
    all views, the false ones are not. Views with ``||x_f/d*|| < min_translation`` are
    uninformative and skipped.

    Raises
    ------
    DecompositionError
        Fewer than two informative views.
    InvalidMeasurementError, CameraParameterError, InsufficientFeaturesError,
    DegenerateFeaturesError
        Bad views, ``A`` or ``p_ref``.
    """
    min_translation = as_scalar(min_translation, "min_translation")
    rec = EuclideanReconstructor(A, p_ref)
    sets = []
    for p in images:
        H = rec.homography(rec.normalize(check_features(p, "view")))
        cands = [s for s in decompose_homography(H, rec.m_ref) if s.visible]
        if len(cands) == 1 and np.isnan(cands[0].n).any():
            continue
        if min(np.linalg.norm(s.t) for s in cands) < min_translation:
            continue
        sets.append([s.n for s in cands])
    return shared_normal(sets)
