"""The pose of a known planar target from one image: the homography of its plane.

The target's points ``(X_j, Y_j, 0)`` in its own frame map to the normalized image
points ``m_j ~ H (X_j, Y_j, 1)`` with ``H ~ [r1 r2 t]`` (Zhang 2000): ``t`` and the first
two columns of ``R`` up to one scale, fixed by ``|r1| = |r2| = 1`` and ``t_z > 0``; ``R``
is then projected on SO(3). This is the pose PBVS servoes on (the ``cv2.solvePnP``
answer for four coplanar points, without OpenCV in the tick).
"""

from __future__ import annotations

import math

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo._values import eye3, mat3, mat3_of, vec3
from armservo.errors import ConfigError
from armservo.geometry.camera.sensor import normalize_2_6
from armservo.geometry.checks import as_matrix3, as_pixels, as_points
from armservo.geometry.homography.decomposition import so3_projection
from armservo.geometry.homography.estimation import check_features
from armservo.geometry.linalg3 import all_finite, cross, dot
from armservo.geometry.projective import point_homography

__all__ = ["target_frame", "planar_pose_kernel", "planar_pose"]


def target_frame(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A frame on a planar target and its points' plane coordinates: the model PBVS knows.

    The origin is the centroid, ``x`` points from the centroid along the first point's
    direction in the plane, ``z`` is the plane normal (right-handed with ``x`` and the
    second point's side).

    Parameters
    ----------
    points : numpy.ndarray, shape (N, 3)
        The target's points in any frame (N >= 4, coplanar).

    Returns
    -------
    R, c : numpy.ndarray
        Axes (columns) and origin of the target frame in that frame.
    model : numpy.ndarray, shape (N, 2)
        ``(X_j, Y_j)`` of the points in the target frame.

    Raises
    ------
    ConfigError
        Fewer than four points, or points not on one plane (1e-9 of their spread).
    """
    P = as_points(points, 3, "target points", error=ConfigError)
    if P.shape[0] < 4:
        raise ConfigError(f"a planar target needs at least 4 points, got {P.shape[0]}")
    c = P.mean(0)
    _, s, Vt = np.linalg.svd(P - c)
    if s[2] > 1e-9 * s[0] or s[1] <= 1e-9 * s[0]:
        raise ConfigError(f"the target points are not a plane patch (singular values {s})")
    z = Vt[2]
    x = P[0] - c
    x = x - z * (x @ z)
    x /= np.linalg.norm(x)
    R = np.column_stack((x, np.cross(z, x), z))
    return R, c, (P - c) @ R[:, :2]


@kernel
def planar_pose_kernel(model: np.ndarray, m: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    """``(status, R, t)`` of the target in the camera from its plane coordinates ``model``
    (N, 3 rows ``(X, Y, 1)``) and the normalized image points ``m`` (N, 3):
    ``m_j ~ [r1 r2 t] (X_j, Y_j, 1)``."""
    status, H = point_homography(model, m, True)
    if status != st.OK:
        return status, eye3(), vec3(0.0, 0.0, 0.0)
    h = H.T  # the columns of H
    s = 2.0 / (math.sqrt(dot(h[0], h[0])) + math.sqrt(dot(h[1], h[1])))
    if H[2, 2] < 0.0:  # the origin, inside the patch, in front: t_z > 0
        s = -s
    r1, r2, t = s * h[0], s * h[1], s * h[2]
    R = mat3_of(so3_projection(mat3(r1, r2, cross(r1, r2)).T))
    if not (all_finite(R) and all_finite(t)) or t[2] <= 0.0:
        return st.BEHIND, eye3(), vec3(0.0, 0.0, 0.0)
    return st.OK, R, t


def planar_pose(A: np.ndarray, model: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The target's pose ``(R, t)`` in the camera (``X_cam = R X_target + t``).

    Parameters
    ----------
    A : numpy.ndarray, shape (3, 3)
        Intrinsics.
    model : numpy.ndarray, shape (N, 2)
        The points' plane coordinates (:func:`target_frame`).
    p : numpy.ndarray, shape (N, 2)
        Their pixels.

    Raises
    ------
    InvalidMeasurementError, InsufficientFeaturesError, DegenerateFeaturesError
        Bad pixels (:func:`~armservo.geometry.homography.check_features`).
    PointsBehindCameraError
        A pose with the target behind the camera.
    """
    A = as_matrix3(A, "A")
    p = check_features(as_pixels(p), "target features")
    mod = np.column_stack((as_points(model, 2, "target model", rows=p.shape[0]),
                           np.ones(p.shape[0])))
    status, R, t = planar_pose_kernel(mod, normalize_2_6(np.linalg.inv(A), p))
    st.raise_for(status, "planar pose")
    return R, t
