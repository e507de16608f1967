"""Homographies of a planar patch: validation, decomposition and Euclidean reconstruction.

Notation of Section 2.1: ``m_i = alpha_i H m_i*`` with the Euclidean homography
``H = R + (x_f / d*) n*^T`` (2-4), and in pixels ``p_i = alpha_i G p_i*`` with the
projective homography ``G = A H A^-1`` (2-8).

Modules:

- :mod:`~armservo.geometry.homography.estimation`: feature checks, ``G`` and ``H``;
- :mod:`~armservo.geometry.homography.decomposition`: ``H = R + t n^T``, its candidates;
- :mod:`~armservo.geometry.homography.selection`: the physical candidate, the shared
  normal;
- :mod:`~armservo.geometry.homography.reconstruction`: depth ratios and
  :class:`EuclideanReconstructor`.
"""

from armservo.geometry.homography.decomposition import (
    KNOWN_NORMAL_TOL,
    NORMALIZED_TOL,
    PURE_ROTATION_TOL,
    HomographySolution,
    decompose_2_4,
    decompose_homography,
    known_normal_2_4,
    plane_basis,
    so3_projection,
)
from armservo.geometry.homography.estimation import (
    check_features,
    euclidean_homography,
    features_status,
    projective_homography,
    scale_euclidean_2_4,
)
from armservo.geometry.homography.reconstruction import (
    EuclideanReconstructor,
    Reconstruction,
    depth_ratios,
    depth_ratios_2_4,
    estimate_reference_normal,
    reconstruct_2_4,
)
from armservo.geometry.homography.selection import select_candidate, select_solution, shared_normal

__all__ = [
    "PURE_ROTATION_TOL",
    "NORMALIZED_TOL",
    "KNOWN_NORMAL_TOL",
    "check_features",
    "features_status",
    "projective_homography",
    "euclidean_homography",
    "scale_euclidean_2_4",
    "decompose_2_4",
    "known_normal_2_4",
    "select_candidate",
    "depth_ratios_2_4",
    "so3_projection",
    "reconstruct_2_4",
    "HomographySolution",
    "decompose_homography",
    "select_solution",
    "depth_ratios",
    "estimate_reference_normal",
    "shared_normal",
    "plane_basis",
    "Reconstruction",
    "EuclideanReconstructor",
]
