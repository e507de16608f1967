"""Differential inverse kinematics on the QP resolver: follow a path of poses of a frame.

Every step resolves the body twist that would bring the frame onto the next pose,
``xi = log(T^-1 T_d[k+1]) / dt`` (the path's own twist plus the correction of the
current error), under the joint limits, and integrates it with
:func:`armservo.robot.integrate`: configurations change only through
``pinocchio.integrate``. What the arm cannot follow shows up in the residuals.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from armservo.robot.integrator import integrate
from armservo.robot.model import Robot
from armservo.robot.resolver import VelocityResolver

__all__ = ["PathFollowing", "follow_poses", "reach_pose", "reach_pose_run", "pose_error"]


def pose_error(T: pin.SE3, T_d: pin.SE3) -> tuple[float, float]:
    """``(|translation|, |rotation angle|)`` of ``T^-1 T_d``, m and rad."""
    xi = pin.log6(T.actInv(T_d)).vector
    v, w = xi[:3], xi[3:]
    return math.sqrt(v.dot(v)), math.sqrt(w.dot(w))  # numpy's norm, without its overhead


@dataclass
class PathFollowing:
    """What :func:`follow_poses` did.

    Attributes
    ----------
    q : numpy.ndarray, shape (K, nq)
        Configurations at each pose of the path (``q[0]`` is the start).
    poses : list of pinocchio.SE3
        The frame's achieved poses, one per configuration.
    translation_error, rotation_error : numpy.ndarray, shape (K,)
        Distance to the path's pose at each step, m and rad.
    active_bounds : numpy.ndarray, shape (K,)
        Joint bounds active in the step that led to each pose (0 for ``q[0]``).
    """

    q: np.ndarray
    poses: list
    translation_error: np.ndarray
    rotation_error: np.ndarray
    active_bounds: np.ndarray

    def worst(self) -> tuple[int, float, float]:
        """Index and errors (m, rad) of the step farthest from the path."""
        k = int(np.argmax(self.translation_error + self.rotation_error))
        return k, float(self.translation_error[k]), float(self.rotation_error[k])


def follow_poses(robot: Robot, frame_id: int, q0: np.ndarray, poses: Sequence[pin.SE3],
                 dt: float, resolver: VelocityResolver | None = None,
                 on_step: Callable[[int], None] | None = None,
                 until: tuple[int, float] | None = None) -> PathFollowing:
    """Move the arm so that ``frame_id`` follows ``poses`` (one per step of ``dt``).

    Parameters
    ----------
    robot : Robot
    frame_id : int
        The frame that follows the path.
    q0 : numpy.ndarray
        Start configuration (the frame should be at ``poses[0]``).
    poses : sequence of pinocchio.SE3
        World poses of the frame, ``poses[k]`` at ``k dt``.
    dt : float
        Step, s.
    resolver : VelocityResolver, optional
        Built for ``frame_id`` and ``dt`` if not given.
    on_step : callable, optional
        Called with the step index (progress).
    until : (int, float), optional
        ``(i, tol)``: stop at the first step after ``i`` whose translation plus rotation
        error is below ``tol`` (the rest of the path is not followed).

    Returns
    -------
    PathFollowing
    """
    res = resolver or VelocityResolver(robot, frame_id, dt)
    n = len(poses)
    q = np.array(q0, dtype=float)
    qs = np.empty((n, robot.nq))
    achieved = []
    et, er, act = np.zeros(n), np.zeros(n), np.zeros(n)
    for k in range(n):
        robot.forward(q)
        T = robot.frame_pose(frame_id)
        qs[k] = q
        achieved.append(T)
        et[k], er[k] = pose_error(T, poses[k])
        if on_step is not None:
            on_step(k)
        if until is not None and k > until[0] and et[k] + er[k] < until[1]:
            n = k + 1  # converged: the path's rest is not needed
            qs, et, er, act = qs[:n], et[:n], er[:n], act[:n]
            break
        if k + 1 == n:
            break
        xi = pin.log6(T.actInv(poses[k + 1])).vector / dt  # onto the next pose
        r = res.solve(q, xi, forward=False)
        act[k + 1] = float(np.count_nonzero(r.active_lower | r.active_upper))
        integrate(robot, q, r.qd, dt, out=q)
    return PathFollowing(qs, achieved, et, er, act)


def reach_pose(robot: Robot, frame_id: int, q0: np.ndarray, T_goal: pin.SE3,
               duration: float = 2.0, dt: float = 1e-2, polish: int = 200,
               tol: float = 1e-10) -> tuple[np.ndarray, float, float]:
    """A configuration that puts ``frame_id`` at ``T_goal``, reached from ``q0``.

    The frame moves from its pose at ``q0`` to ``T_goal`` along the geodesic with a
    smooth time law over ``duration``, then up to ``polish`` more steps correct the rest.

    Returns
    -------
    q : numpy.ndarray
    translation_error, rotation_error : float
        What is left, m and rad.
    """
    return reach_pose_run(robot, frame_id, q0, T_goal, duration, dt, polish, tol)[:3]


def reach_pose_run(robot: Robot, frame_id: int, q0: np.ndarray, T_goal: pin.SE3,
                   duration: float = 2.0, dt: float = 1e-2, polish: int = 200,
                   tol: float = 1e-10) -> tuple[np.ndarray, float, float, PathFollowing]:
    """:func:`reach_pose`, and the :class:`PathFollowing` of the way there (its ``q``
    every ``dt``), for messages about the path."""
    robot.forward(q0)
    T0 = robot.frame_pose(frame_id)
    delta = pin.log6(T0.actInv(T_goal)).vector
    n = max(2, int(math.ceil(duration / dt)))
    s = 0.5 * (1.0 - np.cos(np.pi * np.arange(n + 1) / n))
    path = [T0 * pin.exp6(pin.Motion(si * delta)) for si in s]
    res = VelocityResolver(robot, frame_id, dt)
    path += [T_goal] * polish
    run = follow_poses(robot, frame_id, q0, path, dt, res, until=(n, tol))
    k = len(run.q) - 1  # the first converged step after the path, else the last
    return (run.q[k].copy(), float(run.translation_error[k]), float(run.rotation_error[k]),
            run)
