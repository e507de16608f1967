"""Pinhole camera with a full upper-triangular intrinsic matrix A, (2-6)-(2-7).

- :mod:`~armservo.geometry.camera.intrinsics`: ``A`` of (2-7) and the resolution;
- :mod:`~armservo.geometry.camera.sensor`: pixels ``p = A m`` on ``[0, w] x [0, h]``,
  shared with the catadioptric camera;
- :mod:`~armservo.geometry.camera.pinhole`: the projection (2-3), (2-6) and
  :class:`PinholeCamera`.

The boundary conversion of every measurement (:func:`as_array` and its shape policies)
lives in :mod:`armservo.geometry.checks`; it is re-exported here, its old home.
"""

from armservo.geometry.camera.intrinsics import (
    INTRINSICS_COND_LIMIT,
    intrinsics_from_angles,
    validate_intrinsics,
    validate_resolution,
)
from armservo.geometry.camera.pinhole import PinholeCamera, project_2_6
from armservo.geometry.camera.sensor import ImageSensor, in_image_kernel, normalize_2_6
from armservo.geometry.checks import (
    COORDINATE_LIMIT,
    HOMOGENEOUS_TOL,
    MATRIX_LIMIT,
    as_array,
    as_index,
    as_matrix3,
    as_pixels,
    as_points,
    as_scalar,
    as_vector,
)

__all__ = ["COORDINATE_LIMIT", "MATRIX_LIMIT", "HOMOGENEOUS_TOL", "INTRINSICS_COND_LIMIT",
           "as_array", "as_points", "as_pixels", "as_matrix3", "as_vector", "as_scalar",
           "as_index", "validate_intrinsics", "validate_resolution", "intrinsics_from_angles",
           "ImageSensor", "PinholeCamera", "project_2_6", "normalize_2_6", "in_image_kernel"]
