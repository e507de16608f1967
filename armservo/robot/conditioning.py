"""How well a frame's body Jacobian is conditioned: ``sigma_min(J)``, the joints of its
singular direction, the home check and the smallest value along a path.

``sigma_min`` is the smallest of the ``min(6, nv)`` singular values of the 6 x nv body
Jacobian (``pinocchio.LOCAL``), the quantity the resolver's singularity damping tests
(:mod:`armservo.robot.singularity`). Plain numpy (an SVD): for load time and for error
messages, not for the control tick.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from armservo.errors import FeasibilityError, SingularConfigurationError
from armservo.robot.singularity import SINGULARITY_THRESHOLD

__all__ = ["check_home_conditioning", "path_sigma_min", "sigma_min", "singular_joints",
           "with_path_sigma_min"]

# a joint "takes part" in the singular direction when its share of it is at least this
# fraction of the largest share
_JOINT_SHARE = 0.3


def sigma_min(model: pin.Model, data: pin.Data, q: np.ndarray,
              frame_id: int) -> tuple[float, np.ndarray]:
    """``sigma_min`` of a frame's body Jacobian at ``q`` and its right singular vector.

    Parameters
    ----------
    model, data : pinocchio.Model, pinocchio.Data
        ``data`` is overwritten (use a scratch one to keep a robot's data).
    q : numpy.ndarray
        Configuration, length nq.
    frame_id : int
        The frame.

    Returns
    -------
    sigma : float
        The ``min(6, nv)``-th singular value.
    v : numpy.ndarray
        The unit joint-velocity direction (length nv) it belongs to.
    """
    J = pin.computeFrameJacobian(model, data, np.asarray(q, dtype=float), frame_id, pin.LOCAL)
    _, s, Vt = np.linalg.svd(J)
    k = min(6, model.nv) - 1
    return float(s[k]), Vt[k].copy()


def singular_joints(v: np.ndarray, v_names: Sequence[str]) -> tuple[str, ...]:
    """The joints that move most along the joint direction ``v``, largest first: those
    with ``|v_i|`` at least 0.3 of the largest."""
    a = np.abs(np.asarray(v, dtype=float))
    top = float(a.max()) if a.size else 0.0
    order = [int(i) for i in np.argsort(-a, kind="stable") if a[i] >= _JOINT_SHARE * top]
    return tuple(dict.fromkeys(v_names[i] for i in order))


def check_home_conditioning(robot, threshold: float = SINGULARITY_THRESHOLD) -> None:
    """Refuse a home where the camera frame's or the end effector's body Jacobian is
    singular.

    Parameters
    ----------
    robot : Robot
        Its ``q_home``, ``camera_frame_id`` and ``ee_frame_id`` (its data are untouched).
    threshold : float
        The singularity threshold of the resolver (``singularity_threshold``); 0 checks
        nothing.

    Raises
    ------
    SingularConfigurationError
        ``sigma_min`` below ``threshold`` at home for one of the two frames; the message
        and the attributes give ``sigma_min``, the threshold and the joints involved.
    """
    if not threshold > 0.0 or robot.nv == 0:
        return
    data = robot.model.createData()
    worst = None
    for fid in dict.fromkeys((robot.camera_frame_id, robot.ee_frame_id)):
        s, v = sigma_min(robot.model, data, robot.q_home, fid)
        if worst is None or s < worst[0]:
            worst = (s, v, fid)
    s, v, fid = worst
    if s >= threshold:
        return
    joints = singular_joints(v, robot.v_names)
    where = str(robot.config.path or robot.config.name)
    frame = robot.model.frames[fid].name
    raise SingularConfigurationError(
        f"{where}: model.home is singular: sigma_min of the {frame!r} body Jacobian is"
        f" {s:.3g} < the singularity threshold {threshold:g}, so the arm cannot move that"
        f" frame in one direction there; joints involved: {list(joints)}. Choose another"
        " model.home with those joints away from the singular pose (e.g. the elbow bent,"
        " the wrist not aligned with the forearm); --motion-scale or the camera will not"
        " help", sigma_min=s, threshold=float(threshold), joints=joints)


def path_sigma_min(robot, frame_id: int, qs: np.ndarray) -> tuple[float, int]:
    """The smallest ``sigma_min`` of a frame along a path of configurations.

    Parameters
    ----------
    robot : Robot
        Its data are untouched.
    frame_id : int
        The frame.
    qs : numpy.ndarray, shape (K, nq)
        The configurations.

    Returns
    -------
    sigma : float
        The smallest ``sigma_min`` (inf for an empty path).
    k : int
        Its index (-1 for an empty path).
    """
    data = robot.model.createData()
    best, at = float("inf"), -1
    for k, q in enumerate(np.asarray(qs, dtype=float)):
        s, _ = sigma_min(robot.model, data, q, frame_id)
        if s < best:
            best, at = s, k
    return best, at


def with_path_sigma_min(err: FeasibilityError, robot, frame_id: int, qs: np.ndarray,
                        dt: float, what: str,
                        threshold: float = SINGULARITY_THRESHOLD) -> FeasibilityError:
    """``err`` (a teaching or start failure) with the smallest ``sigma_min`` of the
    frame along the path ``qs`` (one configuration every ``dt``) added to its quantity
    and as the attributes ``sigma_min`` and ``sigma_min_time_s``; below ``threshold``
    the remedy starts with the home and the joints of the singular direction.

    Parameters
    ----------
    err : FeasibilityError
    robot : Robot
    frame_id : int
        The controlled frame.
    qs : numpy.ndarray, shape (K, nq)
        The path.
    dt : float
        Its step, s.
    what : str
        The path's name in the message (``"taught path"``).
    threshold : float
        The singularity threshold.

    Returns
    -------
    FeasibilityError
        A new error with the same phase and time.
    """
    s, k = path_sigma_min(robot, frame_id, qs)
    quantity = (f"{err.quantity}; smallest sigma_min(J) along the {what} {s:.3g} at"
                f" t = {k * dt:.3f} s (singularity threshold {threshold:g})")
    remedy = err.remedy
    if s < threshold:
        _, v = sigma_min(robot.model, robot.model.createData(), qs[k], frame_id)
        remedy = ("another home configuration in the robot config, away from the"
                  f" singularity the arm passes (joints {list(singular_joints(v, robot.v_names))});"
                  f" else {remedy}")
    new = FeasibilityError(err.phase, err.time, quantity, remedy)
    new.sigma_min, new.sigma_min_time_s = s, k * dt
    return new
