"""Vanishing points: the rotation they give, and its quaternion (Chapters 6 and 7).

A vanishing point is the image of a point at infinity: a direction ``d`` seen by a
camera of rotation ``R`` projects to ``p_v ~ A R d``; the translation plays no part.
For four (or more) vanishing points ``d* = inf``, so their homography is the rotation
itself, ``H = R`` (6-8), seen through the intrinsics:

- with a best guess ``A_hat`` and ``m_hat = A_hat^-1 p`` (6-1), (6-2):
  ``R_hat = A~ R A~^-1``, ``A~ = A_hat^-1 A`` (6-9);
- without calibration, on pixels: ``R_bar = A R A^-1`` (7-8), the case ``A_hat = I``.

Both are fixed in scale by ``det = 1``, (6-10)-(6-13) and (7-9)-(7-12)
(:func:`vanishing_rotation_6_13`). A matrix similar to a rotation has the quaternion
(6-22), (6-23) / (7-16), (7-17): ``q0 = sqrt(1 + tr) / 2`` and ``qv = u sqrt(3 - tr) / 2``
with ``u`` its unit eigenvector for the eigenvalue 1, up to a sign that each chapter
fixes its own way (:func:`similar_rotation_axis`).

The feature homography of the same image has a scale that the rotation fixes: ``W =
R^-1 M`` has a double eigenvalue ``mu`` (the plane directions), ``lambda = 1/mu``,
(6-6) and Appendix E (:func:`double_eigenvalue`, :func:`scale_6_6`).

Modules:

- :mod:`~armservo.geometry.vanishing.rotation`: ``R_hat`` and ``R_bar`` of vanishing points;
- :mod:`~armservo.geometry.vanishing.quaternion`: their quaternion (6-22), (6-23);
- :mod:`~armservo.geometry.vanishing.scale`: the scale of the feature homography (6-6).
"""

from armservo.geometry.vanishing.quaternion import (
    TRACE_TOL,
    QuaternionEstimator,
    estimate_6_23,
    quaternion_estimate,
    raise_for_estimate,
    similar_rotation_axis,
    skew_part_sign,
)
from armservo.geometry.vanishing.rotation import (
    VanishingRotation,
    calibration_error_matrix,
    estimated_rotation,
    normalized_estimates,
    rotation_from_homography,
    vanishing_pixels,
    vanishing_rotation_6_13,
)
from armservo.geometry.vanishing.scale import (
    RANK_ONE_TOL,
    double_eigenvalue,
    homography_scale,
    point_homography,
    raise_for_scale,
    scale_6_6,
)

__all__ = [
    "TRACE_TOL",
    "RANK_ONE_TOL",
    "vanishing_pixels",
    "normalized_estimates",
    "vanishing_rotation_6_13",
    "similar_rotation_axis",
    "skew_part_sign",
    "double_eigenvalue",
    "scale_6_6",
    "raise_for_scale",
    "estimate_6_23",
    "raise_for_estimate",
    "rotation_from_homography",
    "estimated_rotation",
    "VanishingRotation",
    "point_homography",
    "homography_scale",
    "calibration_error_matrix",
    "quaternion_estimate",
    "QuaternionEstimator",
]
