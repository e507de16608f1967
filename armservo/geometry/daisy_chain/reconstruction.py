"""The reconstruction of Section 4.4: pi seen from the reference camera I_R, ``m_i'``
(4-39) and ``z_i'/z_i`` (4-40), from the homographies (4-35), (4-36), (4-38); the
reconstructor of the desired images (4-37).

Branches of the decompositions are chosen with the physics: positive depths
(cheirality), the known normal ``n_r* = R_r* e3`` of pi* in I_R (from ``R_r*`` and the
patch plane), consistency of the normals between homographies, then continuity with
the previous tick.

The chain is compiled (:mod:`~armservo.geometry.daisy_chain.kernels`:
:func:`daisy_chain_4_38`, :func:`daisy_chain_4_39`,
:func:`desired_depth_ratios_4_37`): :class:`DaisyChainReconstructor` and the compiled tick
of Chapter 4 (:func:`~armservo.control.daisy_chain.step_4`) call the same kernels; a
failed stage is named by :func:`raise_chain`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from armservo import status as st
from armservo.errors import ConfigError, InsufficientFeaturesError, InvalidMeasurementError
from armservo.geometry.camera.intrinsics import validate_intrinsics
from armservo.geometry.checks import (
    as_array,
    as_index,
    as_matrix3,
    as_pixels,
    as_points,
    as_scalar,
    as_vector,
)
from armservo.geometry.daisy_chain.homographies import reference_normal
from armservo.geometry.daisy_chain.kernels import (
    daisy_chain_4_38,
    daisy_chain_4_39,
    desired_depth_ratios_4_37,
    m_prime_4_39,
    raise_chain,
    raise_desired,
)
from armservo.geometry.homography.decomposition import plane_basis_rows
from armservo.geometry.homography.estimation import check_features
from armservo.geometry.homography.reconstruction import EuclideanReconstructor
from armservo.geometry.projective import ReferenceHomography, _normalized_coordinates

__all__ = ["reconstruct_m_prime", "DaisyChainReconstruction", "DaisyChainReconstructor",
           "desired_reconstructor", "desired_rotation_map_441"]

_I3 = np.eye(3)


def reconstruct_m_prime(R_r: np.ndarray, x_hr: np.ndarray, alpha: np.ndarray,
                        n_star: np.ndarray, n: np.ndarray, m_star: np.ndarray,
                        m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalized coordinates ``m_i'`` of pi in I_R and ``z_i'/z_i``, (4-39), (4-40).

    Parameters
    ----------
    R_r : numpy.ndarray, shape (3, 3)
        Rotation from I to I_R.
    x_hr : numpy.ndarray, shape (3,)
        ``x_fr / d*`` (4-30).
    alpha : numpy.ndarray, shape (N,)
        ``alpha_i = z_i* / z_i``.
    n_star, n : numpy.ndarray, shape (3,)
        Unit normals of pi* and of pi, expressed in I.
    m_star, m : numpy.ndarray, shape (N, 3)
        Normalized coordinates of pi* and pi in I.

    Returns
    -------
    m_prime : numpy.ndarray, shape (N, 3)
    z_ratio : numpy.ndarray, shape (N,)
        ``z_i' / z_i``.

    Raises
    ------
    InvalidMeasurementError
        Malformed arrays.
    DecompositionError
        pi behind camera I or I_R.
    """
    R_r = as_matrix3(R_r, "R_r")
    x_hr = as_vector(x_hr, 3, "x_hr")
    n_star, n = as_vector(n_star, 3, "n*"), as_vector(n, 3, "n")
    m_star = as_points(m_star, 3, "m*")
    m = as_points(m, 3, "m", rows=m_star.shape[0])
    alpha = as_array(alpha, "alpha", ndim=1)
    if alpha.shape[0] != m.shape[0] or not m.shape[0]:
        raise InvalidMeasurementError(f"alpha: expected {m.shape[0]} ratios, got "
                                      f"{alpha.shape[0]}")
    return _m_prime(R_r, x_hr, alpha, n_star, n, m_star, m)


def _m_prime(R_r: np.ndarray, x_hr: np.ndarray, alpha: np.ndarray, n_star: np.ndarray,
             n: np.ndarray, m_star: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`reconstruct_m_prime` of checked arrays."""
    stage, m_prime, z_ratio = m_prime_4_39(R_r, x_hr, np.ascontiguousarray(alpha), n_star, n,
                                           m_star, m)
    raise_chain(st.NEGATIVE_DEPTH if stage else st.OK, stage)
    return m_prime, z_ratio


@dataclass
class DaisyChainReconstruction:
    """Everything (4-35)-(4-40) give at one instant (frames of Table 4-1).

    Attributes
    ----------
    m, m_star : numpy.ndarray, shape (N, 3)
        Normalized coordinates of pi and pi* in I (4-24).
    H, H_n, H_r : numpy.ndarray, shape (3, 3)
        Normalized Euclidean homographies of (4-26), (4-27), (4-29).
    alpha : numpy.ndarray, shape (N,)
        ``alpha_i = z_i*/z_i``.
    alpha_r : numpy.ndarray, shape (N,)
        ``alpha_ri = z_i*/z_ri*``.
    R_bar, R_n, R_r : numpy.ndarray, shape (3, 3)
        (4-13): ``R R*^T``, ``R* R^T``, ``R_r* R*^T`` (I to I_R).
    x_h, x_nh, x_hr : numpy.ndarray, shape (3,)
        Scaled translations (4-30).
    n_star, n : numpy.ndarray, shape (3,)
        Normals of pi* and pi in I.
    R_star, R, R_prime : numpy.ndarray, shape (3, 3)
        F* to I, F to I, and F to I_R (4-1).
    m_prime : numpy.ndarray, shape (N, 3)
        Normalized coordinates of pi in I_R (4-39).
    z_ratio : numpy.ndarray, shape (N,)
        ``z_i'/z_i`` (4-40).
    """

    m: np.ndarray
    m_star: np.ndarray
    H: np.ndarray
    H_n: np.ndarray
    H_r: np.ndarray
    alpha: np.ndarray
    alpha_r: np.ndarray
    R_bar: np.ndarray
    R_n: np.ndarray
    R_r: np.ndarray
    x_h: np.ndarray
    x_nh: np.ndarray
    x_hr: np.ndarray
    n_star: np.ndarray
    n: np.ndarray
    R_star: np.ndarray
    R: np.ndarray
    R_prime: np.ndarray
    m_prime: np.ndarray
    z_ratio: np.ndarray

    def log_z_prime_over_z_r_star(self, i: int) -> float:
        """``ln(z_i'/z_ri*) = ln((z_i'/z_i) alpha_ri / alpha_i)`` (Section 4.5)."""
        return math.log(float(self.z_ratio[i]) * float(self.alpha_r[i]) / float(self.alpha[i]))


def _check_rotation(R: np.ndarray, name: str) -> np.ndarray:
    R = as_matrix3(R, f"{name} (a 3x3 rotation matrix)", error=ConfigError)
    if np.abs(R.T @ R - _I3).max() > 1e-9 or np.linalg.det(R) < 0.0:
        raise ConfigError(f"{name} is not a rotation matrix:\n{R}")
    return R


class DaisyChainReconstructor:
    """Reconstruction of Section 4.4 from the pixels of camera I and the constant ``p_ri*``.

    Parameters
    ----------
    A1, A2 : numpy.ndarray, shape (3, 3)
        Intrinsics of the moving camera I and of the reference camera I_R (4-31), (4-32).
    p_r_star : numpy.ndarray, shape (N, 2)
        Pixels of pi* in I_R (constant).
    R_r_star : numpy.ndarray, shape (3, 3)
        Rotation from F* to I_R, known a priori (Section 4.3).
    patch_normal : numpy.ndarray, shape (3,), optional
        Normal of the patch plane in its own frame (default e3: points in z = 0).
    branch : {"known-normal", "decompose"}
        How the physical solution of G_r and G is found. ``"decompose"``: all
        candidates of :func:`~armservo.geometry.homography.decompose_homography`, the
        visible ones (positive depths) scored by the physics (``R_r n* = n_r*`` for
        G_r, the normal ``n*`` shared with G_r for G), ties broken by continuity with
        the previous tick. ``"known-normal"`` (default, faster): the same choice in
        closed form, since a homography whose plane normal is known has a single
        decomposition
        (:func:`~armservo.geometry.daisy_chain.homographies.decompose_with_normal`);
        identical on exact data.

    Attributes
    ----------
    n_r_star : numpy.ndarray, shape (3,)
        Normal of pi* in I_R (:func:`reference_normal`).
    m_r_star : numpy.ndarray, shape (N, 3)
        Normalized coordinates of pi* in I_R.
    desired_rec : EuclideanReconstructor
        The (4-37) reconstructor of desired images against ``p_ri*``.

    Raises
    ------
    CameraParameterError, ConfigError, GeometryError
        On invalid intrinsics, a non-rotation ``R_r*`` or degenerate ``p_ri*``.
    """

    def __init__(self, A1: np.ndarray, A2: np.ndarray, p_r_star: np.ndarray,
                 R_r_star: np.ndarray, patch_normal: np.ndarray | None = None,
                 branch: str = "known-normal"):
        if branch not in ("known-normal", "decompose"):
            raise ConfigError(f"branch must be 'known-normal' or 'decompose', got {branch!r}")
        self.branch = branch
        self.A1 = validate_intrinsics(A1)
        self.A2 = validate_intrinsics(A2)
        self.A1_inv = np.linalg.inv(self.A1)
        self.A2_inv = np.linalg.inv(self.A2)
        self.R_r_star = _check_rotation(R_r_star, "R_r*")
        self.p_r_star = check_features(p_r_star, "reference features p_r*")
        self.n_points = self.p_r_star.shape[0]
        self.m_r_star = _normalized_coordinates(self.A2_inv, self.p_r_star)  # (4-32)
        self.n_r_star = reference_normal(self.R_r_star, self.m_r_star, patch_normal)
        self._basis_r = plane_basis_rows(self.n_r_star)  # rows a1, a2, n_r*
        self._ref_r = ReferenceHomography(self.m_r_star, True, "reference features p_r*")
        # (4-37) homographies of desired images against p_r* (stateless use only)
        self.desired_rec = desired_reconstructor(self.A2, self.p_r_star, self.n_r_star)
        self.previous_R_r: np.ndarray | None = None
        self.previous_R_bar: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the branch history (continuity prior)."""
        self.previous_R_r = None
        self.previous_R_bar = None

    def state(self) -> tuple:
        """What a reconstruction may change: the continuity priors."""
        return self.previous_R_r, self.previous_R_bar

    def restore(self, state: tuple) -> None:
        """Undo the reconstructions since :meth:`state`."""
        self.previous_R_r, self.previous_R_bar = state

    def _check(self, p: np.ndarray, name: str) -> np.ndarray:
        if self.n_points == 4:
            # four points: collinear or coincident ones are caught by the exact
            # four-point homography (DegenerateFeaturesError); convert and check the values
            p = as_pixels(p, name)
            if p.shape[0] < 4:
                raise InsufficientFeaturesError(
                    f"{name}: a homography needs at least 4 points, got {p.shape[0]}")
        else:
            p = check_features(p, name)
        if p.shape[0] != self.n_points:
            raise InvalidMeasurementError(
                f"{name}: expected {self.n_points} feature points, got {p.shape[0]}")
        return p

    def reconstruct(self, p: np.ndarray, p_star: np.ndarray,
                    check: bool = True) -> DaisyChainReconstruction:
        """Reconstruct pi in I_R from the pixels of pi and pi* in camera I.

        Parameters
        ----------
        p : numpy.ndarray, shape (N, 2)
            Pixels ``p_i`` of pi in I (4-31).
        p_star : numpy.ndarray, shape (N, 2)
            Pixels ``p_i*`` of pi* in I.
        check : bool
            Validate the pixels (:func:`~armservo.geometry.homography.check_features`);
            ``False`` only converts them (:func:`~armservo.geometry.checks.as_pixels`).

        The continuity priors change only when the reconstruction succeeds.

        Raises
        ------
        InvalidMeasurementError
            Malformed pixels, or a number of points other than that of ``p_r*``.
        GeometryError
            Degenerate pixels, or no physical decomposition.
        """
        if check:
            p = self._check(p, "features of pi")
            p_star = self._check(p_star, "features of pi*")
        else:
            p = as_pixels(p, "features of pi", rows=self.n_points)
            p_star = as_pixels(p_star, "features of pi*", rows=self.n_points)
        m = _normalized_coordinates(self.A1_inv, p)  # (4-31)
        m_s = _normalized_coordinates(self.A1_inv, p_star)
        # p, p_star are checked: the unchecked steps of the public functions from here
        has_prev = self.previous_R_r is not None and self.previous_R_bar is not None
        prev = np.stack((self.previous_R_r, self.previous_R_bar)) if has_prev else \
            np.zeros((2, 3, 3))
        status, stage, H_r, H, R_r, x_hr, n_star, R_bar, x_h = daisy_chain_4_38(
            m, m_s, self.m_r_star, self._basis_r, self.branch == "known-normal", prev,
            has_prev)  # (4-38), (4-35)
        raise_chain(status, stage)
        status, stage, alpha, alpha_r, H_n, R_n, n, x_nh, R_star, R, R_prime, m_prime, \
            z_ratio = daisy_chain_4_39(H_r, H, m, m_s, self.m_r_star, R_r, x_hr, n_star, R_bar,
                                       self.R_r_star)
        raise_chain(status, stage)
        self.previous_R_r, self.previous_R_bar = R_r, R_bar
        return DaisyChainReconstruction(m, m_s, H, H_n, H_r, alpha, alpha_r, R_bar, R_n, R_r,
                                        x_h, x_nh, x_hr, n_star, n, R_star, R, R_prime,
                                        m_prime, z_ratio)

    def desired_depth_ratios(self, m_rd: np.ndarray, i: int, alpha_rd_i: float) -> np.ndarray:
        """``alpha_rdj = z_rj*/z_rdj`` of all points of a desired image, (4-37).

        The homography is taken up to scale (exact on four points) and scaled so that
        feature ``i`` has the depth ratio ``alpha_rd_i`` given (e.g. by the fitted
        desired signals), which avoids an SVD per tick.

        Parameters
        ----------
        m_rd : numpy.ndarray, shape (N, 3)
            Normalized coordinates of the desired image in I_R.
        i : int
        alpha_rd_i : float

        Raises
        ------
        InvalidMeasurementError
            Malformed ``m_rd``, ``i`` or ``alpha_rd_i``.
        GeometryError
            Degenerate desired points.
        """
        i = as_index(i, self.n_points, "feature index")
        alpha_rd_i = as_scalar(alpha_rd_i, "alpha_rd_i", positive=True)
        m_rd = as_points(m_rd, 3, "desired image", rows=self.n_points)
        status, which, a = desired_depth_ratios_4_37(self.m_r_star, self._ref_r.T_ref,
                                                     self._ref_r.C_ref, m_rd, i, alpha_rd_i)
        raise_desired(status, which)
        return a

    def desired_reconstructor(self) -> EuclideanReconstructor:
        """The (4-37) reconstructor of the desired images (:func:`desired_reconstructor`)."""
        return desired_reconstructor(self.A2, self.p_r_star, self.n_r_star)


def desired_reconstructor(A2: np.ndarray, p_r_star: np.ndarray,
                          n_r_star: np.ndarray) -> EuclideanReconstructor:
    """Reconstructor of (4-37), ``m_rdi = alpha_rdi (R_bar_rd + x_hrd n_r*^T) m_ri*``.

    Its ``reconstruct(p_rd)`` returns ``R = R_bar_rd = R_rd R_r*^T`` and
    ``alpha = alpha_rdi = z_ri*/z_rdi``; the known normal ``n_r*`` picks the branch.
    """
    return EuclideanReconstructor(A2, p_r_star, n_r_star)


def desired_rotation_map_441(R_r_star: np.ndarray):
    """``R_bar_rd -> R_rd^T`` with ``R_rd = R_bar_rd R_r*`` (4-13).

    Given to :class:`~armservo.control.desired.DesiredImageTrajectory` as
    ``rotation_map``: the (2-15) quaternion of ``R_rd^T`` it stores is the (4-42)
    quaternion ``q_d`` of ``R_rd``, and its (3-14) rate is ``w_cd`` of (4-50).
    """
    R_r_star = _check_rotation(R_r_star, "R_r*")

    def f(R_bar_rd: np.ndarray) -> np.ndarray:
        return (R_bar_rd @ R_r_star).T

    return f
