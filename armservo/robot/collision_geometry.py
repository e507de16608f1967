"""The Coal model of a robot and its obstacles: the robot's collision meshes as their
convex hulls, the obstacles as primitives on the universe joint, the collision pairs and
Coal's tolerances (see :mod:`armservo.robot.collision`)."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin

from armservo.errors import ConfigError
from armservo.robot.obstacles import Obstacle

__all__ = ["EPA_TOLERANCE", "GJK_TOLERANCE", "convex_geometry", "hull_points", "motion_mask",
           "pair_data"]

# Coal's GJK tolerance (its default, 1e-6, leaves distances ~1e-6 off) and EPA's (the
# penetration depth): at 1e-9 EPA fails now and then against a cylinder (-DBL_MAX)
GJK_TOLERANCE = 1e-9
EPA_TOLERANCE = 1e-6


def _obstacle_shape(o: Obstacle) -> coal.CollisionGeometry:
    if o.shape == "box":
        return coal.Box(*o.dims)
    if o.shape == "cylinder":
        return coal.Cylinder(o.dims[0], o.dims[1])
    if o.shape == "sphere":
        return coal.Sphere(o.dims[0])
    return coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0)  # below the local xy plane


def hull_points(g: pin.GeometryObject) -> np.ndarray:
    """Points whose convex hull contains a geometry, in its joint's frame: a convex
    shape's vertices, else the corners of its local AABB."""
    geom = g.geometry
    if isinstance(geom, coal.ConvexBase):
        P = np.array(geom.points(), dtype=float).reshape(-1, 3)
    else:
        geom.computeLocalAABB()
        lo, hi = np.array(geom.aabb_local.min_), np.array(geom.aabb_local.max_)
        P = np.array([[(lo, hi)[i >> k & 1][k] for k in range(3)] for i in range(8)])
    R, p = g.placement.rotation, g.placement.translation
    return P @ R.T + p



def convex_geometry(collision_model: pin.GeometryModel,
                     obstacles: tuple[Obstacle, ...] | list[Obstacle]) -> pin.GeometryModel:
    """The robot's collision geometry (every mesh as its convex hull), then the
    obstacles on the universe joint."""
    gm = pin.GeometryModel()
    for g in collision_model.geometryObjects:
        geom = g.geometry
        if isinstance(geom, coal.BVHModelBase):
            geom = geom.clone()  # the robot's meshes stay as they are
            geom.buildConvexHull(True, "Qt")
            geom = geom.convex
        gm.addGeometryObject(pin.GeometryObject(g.name, g.parentJoint, g.parentFrame,
                                                g.placement, geom))
    for o in obstacles:
        if gm.existGeometryName(o.name):
            raise ConfigError(f"obstacle {o.name!r} has the name of a robot geometry")
        gm.addGeometryObject(pin.GeometryObject(o.name, 0, 0, o.pose, _obstacle_shape(o)))
    return gm


def motion_mask(model: pin.Model) -> np.ndarray:
    """``mask[j, c] = 1`` when velocity ``c`` moves joint ``j``'s body (row 0: the
    universe)."""
    mask = np.zeros((model.njoints, model.nv))
    for j in range(1, model.njoints):
        for a in model.supports[j]:
            if a > 0:
                jm = model.joints[a]
                mask[j, jm.idx_v:jm.idx_v + jm.nv] = 1.0
    return mask


def pair_data(gm: pin.GeometryModel, pairs: list[tuple[int, int]]) -> pin.GeometryData:
    """``gm``'s collision pairs set to ``pairs``, and a new data with this module's
    tolerances."""
    gm.removeAllCollisionPairs()
    for i, j in pairs:
        gm.addCollisionPair(pin.CollisionPair(i, j))
    gd = pin.GeometryData(gm)
    _tight(gd)
    return gd


def _tight(gd: pin.GeometryData) -> None:
    """Coal's tolerances of this module on every distance request of ``gd``."""
    for req in gd.distanceRequests:
        req.gjk_tolerance, req.epa_tolerance = GJK_TOLERANCE, EPA_TOLERANCE
