"""The compiled tick of the closed loop (the fast path of :func:`armservo.sim.loop.run`).

One tick is: the kinematics (Pinocchio, or the free body's pose), :func:`sense` (the
camera pose, the pixels of every feature with their checks, the state logged), the
controller's own compiled step, :func:`command` (its outputs logged, the QP of the
resolver set up), the QP's closed form when no bound binds (else the solver),
:func:`apply` (the step's command, clipped into the bounds and logged, and ``q + v dt``
clamped when every joint is Euclidean) or ``pinocchio.integrate`` then :func:`clamp`, or
:func:`se3_integrate` for a free body. Everything the kernels need is preallocated;
they write the log rows themselves.
"""

from __future__ import annotations

import math

import numpy as np

from armservo import status as st
from armservo._jit import kernel
from armservo._values import eye3, mat3_of, vec3_of
from armservo.control.quaternion_tracking import step_3_3
from armservo.geometry.camera import project_2_6
from armservo.geometry.catadioptric import project_5_17
from armservo.geometry.linalg3 import mm, mv, skew
from armservo.geometry.rotations import quaternion_2_20
from armservo.robot.limits import clamp, limit_violation
from armservo.robot.qp_kernels import commit_command, qp_unconstrained, ramp_in
from armservo.robot.resolver import qp_post, qp_setup

__all__ = ["SIGNALS", "xyzquat", "sense", "sense_5_17", "command", "apply", "apply_closed",
           "idle", "clamp", "limit_violation", "se3_integrate", "tick_3_3"]

# the signals the kernels write, in the order of the offsets they are given
SIGNALS = ["t", "p", "p_d", "e", "q_tilde", "twist", "z_hat", "camera_pose", "body_pose", "q",
           "joint_limit_violation", "qd", "achieved_twist", "active_bounds",
           "singularity_damping", "below_singular_threshold"]
_T, _P, _PD, _E, _QT, _TW, _Z, _CAM, _BODY, _Q, _VIOL, _QD, _ACH, _ACT, _SD, _SB = range(16)
_NB, _NW, _ND, _ON_BODY, _BASE = 16, 17, 18, 19, 20  # lay: counts, then the chunk's first tick
_X, _NX = 21, 22  # lay: the column and the size of the law's own signals (after p_d in out)


@kernel
def xyzquat(M: np.ndarray) -> np.ndarray:
    """``[x, y, z, qx, qy, qz, qw]`` (pinocchio's order, Hamilton) of a 4x4 pose."""
    q = quaternion_2_20(M[:3, :3])  # (2-15) of R is Hamilton of R^T
    return np.array((M[0, 3], M[1, 3], M[2, 3], -q[1], -q[2], -q[3], q[0]))


@kernel
def se3_integrate(M: np.ndarray, twist: np.ndarray, dt: float) -> None:
    """``M <- M exp6(twist dt)`` in place: a body twist held over one step, exactly on SE(3)."""
    v, w = vec3_of(twist) * dt, vec3_of(twist[3:]) * dt
    th = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    W = skew(w)
    W2 = mm(W, W)
    t2 = th * th
    if th < 1e-2:  # series of a, b, c: exact to double precision here
        a = 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0))
        b = 0.5 - t2 / 24.0 * (1.0 - t2 / 30.0 * (1.0 - t2 / 56.0))
        c = 1.0 / 6.0 - t2 / 120.0 * (1.0 - t2 / 42.0 * (1.0 - t2 / 72.0))
    else:  # sin(th)/th, (1 - cos th)/th^2 = 2 sin^2(th/2)/th^2, (th - sin th)/th^3
        a, b = math.sin(th) / th, 2.0 * (math.sin(0.5 * th) / th) ** 2
        c = (th - math.sin(th)) / (t2 * th)
    R = eye3() + a * W + b * W2  # Rodrigues
    p = mv(eye3() + b * W + c * W2, v)  # the left Jacobian of SO(3)
    M[:3, 3] = M[:3, 3] + mv(M[:3, :3], p)
    M[:3, :3] = mm(M[:3, :3], R)


@kernel(inline="always")
def _camera_points(lay: np.ndarray, M_body: np.ndarray, M_cam: np.ndarray, pts: np.ndarray):
    """The camera pose ``(R, x)`` and every point and direction of ``pts`` in the camera
    frame."""
    nb, nw, nd, on_body = lay[_NB], lay[_NW], lay[_ND], lay[_ON_BODY]
    R_b, x_b = mat3_of(M_body), vec3_of(M_body[:3, 3])
    if on_body:  # the body's pose times the camera's placement on it
        R, x = mm(R_b, M_cam), mv(R_b, M_cam[:3, 3]) + x_b
    else:
        R, x = mat3_of(M_cam), vec3_of(M_cam[:3, 3])
    Rt = R.T
    Xc = np.empty((nb + nw + nd, 3))
    for j in range(nb):  # the body's points, to the world, then R^T (X - x)
        Xc[j] = mv(Rt, mv(R_b, pts[j]) + x_b - x)
    for j in range(nb, nb + nw):
        Xc[j] = mv(Rt, pts[j] - x)
    for j in range(nb + nw, nb + nw + nd):  # directions: the rotation only
        Xc[j] = mv(Rt, pts[j])
    return R, x, Xc


@kernel(inline="always")
def _log_sense(buf: np.ndarray, k: int, t: float, lay: np.ndarray, M_body: np.ndarray,
               R: np.ndarray, x: np.ndarray, q: np.ndarray, q_lim: np.ndarray, status: int,
               pix: np.ndarray, p: np.ndarray) -> int:
    """The state of tick ``k`` logged, and the pixels (into ``p``) when ``status`` is OK."""
    row = buf[k - lay[_BASE]]
    row[lay[_T]] = t
    c = lay[_CAM]
    for r in range(3):  # [R | x], read back as x, quaternion
        row[c + 4 * r:c + 4 * r + 3] = R[r]
        row[c + 4 * r + 3] = x[r]
    row[lay[_BODY]:lay[_BODY] + 12] = M_body[:3].ravel()
    if lay[_Q] >= 0:
        row[lay[_Q]:lay[_Q] + q.shape[0]] = q
        row[lay[_VIOL]] = limit_violation(q, q_lim)
    if status != st.OK:
        return status
    p[:] = pix
    row[lay[_P]:lay[_P] + 2 * p.shape[0]] = pix.ravel()
    return st.OK


@kernel(inline="always")
def sense(buf: np.ndarray, k: int, t: float, lay: np.ndarray, M_body: np.ndarray,
          M_cam: np.ndarray, pts: np.ndarray, cam: np.ndarray, p: np.ndarray,
          q: np.ndarray, q_lim: np.ndarray) -> int:
    """The measurement of tick ``k``: the camera pose, the pixels (checked) and the state.

    ``lay``: the column offsets of :data:`SIGNALS`, then the numbers of body points, world
    points and directions (rows of ``pts``, body points in the body frame), then 1 when
    ``M_cam`` is the camera's placement on the body (else its world pose), then the tick
    of the buffer's first row. ``cam`` (4, 3):
    ``A``, then width, height and smallest depth. ``p`` receives the pixels.
    """
    R, x, Xc = _camera_points(lay, M_body, M_cam, pts)
    status, pix = project_2_6(cam[:3], Xc, cam[3, 0], cam[3, 1], cam[3, 2], True)
    return _log_sense(buf, k, t, lay, M_body, R, x, q, q_lim, status, pix, p)


@kernel
def sense_5_17(buf: np.ndarray, k: int, t: float, lay: np.ndarray, M_body: np.ndarray,
               M_cam: np.ndarray, pts: np.ndarray, cam: np.ndarray, p: np.ndarray,
               q: np.ndarray, q_lim: np.ndarray) -> int:
    """:func:`sense` through a central catadioptric camera: the unified model
    :func:`~armservo.geometry.catadioptric.project_5_17` with the checks of
    ``CatadioptricCamera.project``. ``cam`` (5, 3): ``A``, then width, height and the
    smallest denominator, then ``xi`` and the cosine of the rim angle."""
    R, x, Xc = _camera_points(lay, M_body, M_cam, pts)
    status, pix = project_5_17(cam[:3], cam[4, 0], Xc, cam[4, 1], cam[3, 0], cam[3, 1],
                               cam[3, 2], True)
    return _log_sense(buf, k, t, lay, M_body, R, x, q, q_lim, status, pix, p)


@kernel(inline="always")
def command(buf: np.ndarray, k: int, lay: np.ndarray, out: np.ndarray, J: np.ndarray,
            q: np.ndarray, wd: np.ndarray, P: np.ndarray) -> bool:
    """The controller's outputs of tick ``k`` logged (``out``: twist, e, q~, z_hat, p_d of
    every row, then the law's own signals, ``lay[_NX]`` numbers logged from column
    ``lay[_X]``), and the resolver's QP set up in ``P`` (:func:`qp_setup`; ``wd``: the
    weights, the damping, the position gain, dt, the active tolerance; an empty ``J`` for
    a free body or the last tick). Returns whether the QP's bounds are feasible."""
    rows = lay[_NB] + lay[_NW] + lay[_ND]
    row = buf[k - lay[_BASE]]
    row[lay[_TW]:lay[_TW] + 6] = out[0:6]
    row[lay[_E]:lay[_E] + 3] = out[6:9]
    row[lay[_QT]:lay[_QT] + 4] = out[9:13]
    row[lay[_Z]] = out[13]
    row[lay[_PD]:lay[_PD] + 2 * rows] = out[14:14 + 2 * rows]
    j, nx = 14 + 2 * rows, lay[_NX]
    if nx > 0:
        row[lay[_X]:lay[_X] + nx] = out[j:j + nx]
    if J.shape[1] == 0:
        return True
    # any-layout views ([::1]): the signature VelocityResolver compiles, not a second one
    return qp_setup(J, out[0:6:1], q[::1], wd, P)


@kernel
def apply(buf: np.ndarray, k: int, lay: np.ndarray, x: np.ndarray, P: np.ndarray,
          wd: np.ndarray, R: np.ndarray, qd: np.ndarray, v: np.ndarray, q: np.ndarray,
          q_lim: np.ndarray, euclidean: bool) -> float:
    """The command of tick ``k``: ``qd`` clipped into the bounds (:func:`qp_post`, into
    ``R`` and ``qd``), logged with the achieved twist and the active bounds; ``v = qd dt``
    for the integrator, which is done here when every joint is Euclidean (``q + v``, then
    :func:`clamp`). Returns the twist error."""
    nv = qd.shape[0]
    err = qp_post(x, P, wd, R)
    qd[:] = R[:nv]
    commit_command(P, qd, wd[8])  # the previous command of the dynamics limits
    row = buf[k - lay[_BASE]]
    row[lay[_QD]:lay[_QD] + nv] = qd
    row[lay[_ACH]:lay[_ACH] + 6] = R[3 * nv:3 * nv + 6]
    row[lay[_ACT]] = R[3 * nv + 7]
    row[lay[_SD]] = R[3 * nv + 8]  # the singularity damping added, lambda^2
    row[lay[_SB]] = R[3 * nv + 9]  # 1 below the singularity threshold
    for j in range(nv):
        v[j] = qd[j] * wd[8]
    if euclidean:
        for j in range(nv):
            q[j] += v[j]  # pinocchio.integrate on R^n
        clamp(q, q, q_lim)
    return err


@kernel
def apply_closed(buf: np.ndarray, k: int, lay: np.ndarray, P: np.ndarray, wd: np.ndarray,
                 C: np.ndarray, R: np.ndarray, qd: np.ndarray, v: np.ndarray, q: np.ndarray,
                 q_lim: np.ndarray, euclidean: bool) -> bool:
    """The QP of tick ``k`` in closed form (:func:`qp_unconstrained`) and :func:`apply`,
    in one call, when no bound binds. Returns False, nothing applied, when one does (a
    QP solver must then solve it)."""
    if not qp_unconstrained(P, wd, C):
        return False
    nv = P.shape[1]
    apply(buf, k, lay, C[min(nv, 6), :nv], P, wd, R, qd, v, q, q_lim, euclidean)
    return True


@kernel
def idle(buf: np.ndarray, k: int, lay: np.ndarray, nv: int) -> None:
    """The last tick applies nothing: a zero command."""
    row = buf[k - lay[_BASE]]
    if lay[_QD] >= 0:
        row[lay[_QD]:lay[_QD] + nv] = 0.0
        row[lay[_ACH]:lay[_ACH] + 6] = 0.0
        row[lay[_ACT]] = row[lay[_SD]] = row[lay[_SB]] = 0.0


@kernel
def tick_3_3(buf: np.ndarray, k: int, lay: np.ndarray, M_body: np.ndarray, M_cam: np.ndarray,
             pts: np.ndarray, cam: np.ndarray, p: np.ndarray, q: np.ndarray,
             q_lim: np.ndarray, geo: np.ndarray, m_ref: np.ndarray, times: np.ndarray,
             coef: np.ndarray, par: np.ndarray, state: np.ndarray, out: np.ndarray,
             J: np.ndarray, wd: np.ndarray, P: np.ndarray) -> int:
    """:func:`sense`, the Section 3.3 law :func:`~armservo.control.quaternion_tracking.
    step_3_3` and :func:`command` in one call (the hot path of ``arm-tracking``)."""
    dt = wd[8]
    t = k * dt
    status = sense(buf, k, t, lay, M_body, M_cam, pts, cam, p, q, q_lim)
    if status != st.OK:
        return status
    # the law's estimates advance by the ramp-in's share of dt, as its twist does
    status = step_3_3(p, t, dt * ramp_in(P), geo, m_ref, times, coef, par, state, out)
    if status != st.OK:
        return status
    if not command(buf, k, lay, out, J, q, wd, P):
        return st.DEGENERATE
    return st.OK
