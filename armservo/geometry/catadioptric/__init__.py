"""Central catadioptric camera: the unified sphere model of Chapter 5, (5-1)-(5-17).

A point ``m_bar = (x, y, z)`` in the frame F of the single effective viewpoint is
projected on the unit sphere, ``m_s = m_bar / L`` (5-1), (5-2), then from the
reprojection centre a distance ``xi`` behind the viewpoint onto the normalized plane,
``m_p = (x, y) / (z + xi L)`` (5-3), (5-4), and into pixels by ``p = A m_p`` (5-17).
:meth:`CatadioptricCamera.lift` inverts the map back onto the sphere (5-6).

Visible region (stated precisely)
---------------------------------
With ``theta`` the angle between a point's ray and the optical axis (``cos theta =
z / L``):

1. *Model condition* (5-6): ``z / L + xi > 0``, that is ``theta < arccos(-xi)``; for
   ``0 < xi <= 1`` more than a hemisphere, so points with ``z < 0`` are imaged. Outside
   it (or at the viewpoint): :class:`~armservo.errors.PointsBehindCameraError`. Inside,
   the map is a bijection (``r = sin(theta) / (cos(theta) + xi)`` increases with theta).
2. *Image bounds* (our choice, the dissertation is silent): the mirror's rim,
   ``theta <= rim_angle``, and the sensor rectangle ``[0, w] x [0, h]``. Outside:
   :class:`~armservo.errors.FeaturesOutOfViewError`. ``rim_angle`` defaults to
   ``min(105 deg, arccos(-xi) - 1 deg)``.

Modules
-------
- :mod:`~armservo.geometry.catadioptric.camera`: projection (5-4), (5-17), lifting (5-6)
  and :class:`CatadioptricCamera`;
- :mod:`~armservo.geometry.catadioptric.sphere`: the homography on the sphere (5-16) and
  its depth ratios;
- :mod:`~armservo.geometry.catadioptric.reconstruction`: :class:`SphereReconstructor`.
"""

from armservo.geometry.catadioptric.camera import (
    DEFAULT_RIM_ANGLE,
    CatadioptricCamera,
    lift_5_6,
    project_5_17,
    validate_xi,
)
from armservo.geometry.catadioptric.reconstruction import (
    SphereReconstruction,
    SphereReconstructor,
    estimate_sphere_normal,
)
from armservo.geometry.catadioptric.sphere import (
    check_sphere_points,
    normalize_sphere_homography,
    pinhole_depth_ratios,
    scale_sphere_5_16,
    sphere_depth_ratios,
    sphere_homography,
)

__all__ = [
    "DEFAULT_RIM_ANGLE",
    "validate_xi",
    "project_5_17",
    "lift_5_6",
    "CatadioptricCamera",
    "check_sphere_points",
    "sphere_homography",
    "scale_sphere_5_16",
    "normalize_sphere_homography",
    "sphere_depth_ratios",
    "pinhole_depth_ratios",
    "estimate_sphere_normal",
    "SphereReconstruction",
    "SphereReconstructor",
]
