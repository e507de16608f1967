"""The teaching phase of every scenario: the desired images, the reference image and the
start.

The controlled frame moves along the desired motion (exactly when free-flying; through
the QP resolver when on an arm) while the teaching camera films the desired image
sequence; the reference image is taken at the reference pose; the start pose is reached
(by IK from home on an arm) and its image is the first measurement. Every step is
checked before anything runs: a :class:`~armservo.errors.FeasibilityError` names the
phase, the time, the quantity and a remedy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from tqdm import tqdm

from armservo.errors import ArmservoError, FeasibilityError
from armservo.robot import VelocityResolver
from armservo.robot.conditioning import with_path_sigma_min
from armservo.robot.ik import PathFollowing, follow_poses, reach_pose_run
from armservo.scenarios import cache
from armservo.scenarios.model import Rig, Teaching, View
from armservo.sim.loop import measure

__all__ = ["teach", "image_of", "IK_TOLERANCE", "MARGIN"]

IK_TOLERANCE = (1e-4, 1e-3)  # m, rad: how far an arm may stray from a taught pose
MARGIN = 0.02  # of the smaller image side: the desired features keep this from the border

_REMEDY = ("a smaller --motion-scale (e.g. 0.5), a wider camera, or another home "
           "configuration in the robot config")


def image_of(rig: Rig, view: View, T_body: pin.SE3, t: float = 0.0,
             measured: bool = False) -> np.ndarray:
    """What ``view`` sees with the controlled frame at ``T_body``.

    ``measured``: every measurement row (body points, world points, directions);
    otherwise the controlled feature set (world points and directions for a camera on
    the body, the body points for a camera elsewhere).
    """
    T_wc = view.mount.pose(t, T_body)
    body = None if rig.body_points is None else \
        rig.body_points @ T_body.rotation.T + T_body.translation
    if measured:
        pts = [x for x in (body, rig.world_points) if x is not None]
        return measure(view.camera, T_wc, np.vstack(pts), rig.directions)
    if view.mount.on_body is not None or rig.body_points is None:
        return measure(view.camera, T_wc, rig.world_points, rig.directions)
    return measure(view.camera, T_wc, body)


def _check_image(view: View, p: np.ndarray, phase: str, t: float | None, what: str,
                 margin: float) -> None:
    cam = view.camera
    m = cam.margin(p)
    need = margin * min(cam.resolution)
    if not m >= need:
        raise FeasibilityError(
            phase, t, f"{what}: a feature {'outside the image' if m < 0 else 'at'} "
            f"{abs(m):.1f} px {'beyond' if m < 0 else 'from'} the border of the "
            f"{cam.resolution[0]}x{cam.resolution[1]} image (margin {need:.1f} px)", _REMEDY)


def _image_checked(rig: Rig, view: View, T: pin.SE3, t: float, phase: str, what: str,
                   margin: float, measured: bool = False) -> np.ndarray:
    try:
        p = image_of(rig, view, T, t, measured)
    except ArmservoError as err:
        raise FeasibilityError(phase, t, f"{what}: {type(err).__name__}: {err}",
                               _REMEDY) from err
    _check_image(view, p, phase, t, what, margin)
    return p


def _check_following(run, phase: str, dt: float) -> None:
    k, et, er = run.worst()
    if et > IK_TOLERANCE[0] or er > IK_TOLERANCE[1]:
        raise FeasibilityError(
            phase, k * dt, f"the arm strays {1e3 * et:.2f} mm and {math.degrees(er):.3f} deg "
            f"from the path (limit {1e3 * IK_TOLERANCE[0]:.1f} mm, "
            f"{math.degrees(IK_TOLERANCE[1]):.3f} deg), {int(run.active_bounds[k])} joint "
            "bound(s) active", _REMEDY)


def _with_sigma(err: FeasibilityError, arm, qs: np.ndarray, dt: float,
                what: str) -> FeasibilityError:
    """``err`` with the smallest ``sigma_min`` along the arm's path ``qs``."""
    return with_path_sigma_min(err, arm.robot, arm.frame_id, qs, dt, what)


@dataclass(frozen=True)
class _Taught:
    """The arm's following of a taught path (shared by the runs that teach it: read
    only), and the achieved poses as ``(x, y, z, quaternion)`` rows."""

    run: PathFollowing
    vec: np.ndarray


def _read_only(a: np.ndarray) -> np.ndarray:
    a = np.array(a)
    a.setflags(write=False)
    return a


def _frozen(run: PathFollowing) -> PathFollowing:
    """``run`` with read-only arrays and a tuple of poses, to be shared."""
    return PathFollowing(_read_only(run.q), tuple(run.poses), _read_only(run.translation_error),
                         _read_only(run.rotation_error), _read_only(run.active_bounds))


def _key(*parts) -> str | None:
    """The cache key of ``parts``, or None when one cannot be keyed exactly."""
    if any(p is None for p in parts):
        return None
    try:
        return cache.fingerprint(*parts)
    except cache.Unkeyable:
        return None


def _reach(arm, T_goal: pin.SE3, robot_key: str | None) -> tuple:
    """:func:`reach_pose_run` from the arm's home to ``T_goal``, remembered per process
    (:data:`~armservo.scenarios.cache.REACHED`): ``(q, et, er, way)``, ``q`` the run's
    own copy."""
    key = _key("reach", robot_key, arm.frame_id, arm.q_home, T_goal)
    hit = cache.REACHED.get(key)
    if hit is None:
        q, et, er, way = reach_pose_run(arm.robot, arm.frame_id, arm.q_home, T_goal)
        hit = (_read_only(q), et, er, _frozen(way))
        cache.REACHED.put(key, hit)
    return (np.array(hit[0]), *hit[1:])


def _taught(rig: Rig, n_move: int, n_follow: int, dt: float, robot_key: str | None
            ) -> _Taught:
    """The arm reaches the desired start from home and follows the taught path there:
    the desired motion's first ``n_move`` steps and ``n_follow - n_move`` held ones.

    Remembered per process (:data:`~armservo.scenarios.cache.TAUGHT`): runs that differ
    only in their start, camera or gains (a sweep) teach the same path. The key is the
    robot (:func:`~armservo.scenarios.cache.robot_fingerprint`), the frame, the home, the
    desired start, the motion (its functions' code and closures), the step counts and
    ``dt``: everything the path and its following are computed from.

    Raises
    ------
    FeasibilityError
        The desired start is out of reach.
    """
    arm = rig.arm
    key = _key("taught", robot_key, arm.frame_id, arm.q_home, rig.desired_start, rig.motion,
               n_move, n_follow, dt)
    hit = cache.TAUGHT.get(key)
    if hit is not None:
        return hit
    q_d0, et, er, way = _reach(arm, rig.desired_start, robot_key)
    if et > IK_TOLERANCE[0] or er > IK_TOLERANCE[1]:
        raise _with_sigma(FeasibilityError(
            "teaching", 0.0, f"the desired start is {1e3 * et:.2f} mm and "
            f"{math.degrees(er):.3f} deg out of reach", _REMEDY), arm, way.q, 1e-2,
            "way from home to the desired start")
    rel = rig.motion.poses(n_move, dt)
    path = [rig.desired_start * rel[min(k, n_move)] for k in range(n_follow + 1)]
    run = follow_poses(arm.robot, arm.frame_id, q_d0, path, dt,
                       VelocityResolver(arm.robot, arm.frame_id, dt))
    taught = _Taught(_frozen(run), _read_only([pin.SE3ToXYZQUAT(T) for T in run.poses]))
    if len(path) <= cache.TAUGHT_MAX_POSES:  # bounded memory: a long one is not kept
        cache.TAUGHT.put(key, taught)
    return taught


def teach(rig: Rig, duration: float, dt: float, progress: bool = False) -> Teaching:
    """Record the desired image sequence, the reference image and the start.

    The desired pose is kept at every tick of the motion only; it is held after the
    motion's span (so memory grows with the motion, not with the run). ``progress``:
    a progress bar over the desired images.

    Raises
    ------
    FeasibilityError
        A desired image leaves the image margin, the arm cannot follow the taught path
        or reach the start, or the target is not in view.
    """
    margin = MARGIN if rig.arm is not None else 0.0
    p_star = _image_checked(rig, rig.teacher, rig.reference, 0.0, "target placement",
                            "the reference image", margin)
    # the desired motion at every tick until it rests: ground truth, and the images
    span = rig.motion.span if np.isfinite(rig.motion.span) else 0.0
    n_path = int(round(span / dt)) if rig.regulation else \
        int(round((max(duration, span) + 0.5) / dt))
    n_move = n_path if not np.isfinite(rig.motion.span) else \
        min(n_path, int(round(rig.motion.span / dt)))
    q_end, q0 = None, None
    robot_key = None if rig.arm is None else cache.robot_fingerprint(rig.arm.robot)
    if rig.arm is None:
        poses = [rig.desired_start * T for T in rig.motion.poses(n_move, dt)]
        vec = np.array([pin.SE3ToXYZQUAT(T) for T in poses])
    else:
        n_follow = min(n_path, n_move + 1)  # one held step after the motion
        taught = _taught(rig, n_move, n_follow, dt, robot_key)
        run = taught.run
        try:
            _check_following(run, "teaching", dt)
        except FeasibilityError as err:
            raise _with_sigma(err, rig.arm, run.q, dt, "taught path") from None
        poses, vec = run.poses, taught.vec
        q_end = run.q[-1].copy()
    held = len(poses) - 1  # ticks after this one hold its pose

    def pose(k: int) -> pin.SE3:
        return poses[min(k, held)]

    step = max(1, int(round(1.0 / (rig.frame_rate * dt))))
    # images until 1.5 s after the motion rests; the desired trajectory holds the last
    n_images = n_path if n_move == n_path else min(n_path, n_move + int(round(1.5 / dt)))
    idx = [n_path] if rig.regulation else list(range(0, n_images + 1, step))
    times = np.array([0.0]) if rig.regulation else np.array(idx) * dt
    try:
        images = np.array([_image_checked(rig, rig.teacher, pose(k), k * dt, "teaching",
                                          "a desired image", margin)
                           for k in tqdm(idx, desc="teaching", unit="image", leave=False,
                                         disable=True if not progress or len(idx) < 300 else None,
                                         mininterval=0.5)])
    except FeasibilityError as err:
        if rig.arm is None:
            raise
        raise _with_sigma(err, rig.arm, run.q, dt, "taught path") from None
    # the start
    T0 = rig.start
    if rig.arm is not None:
        arm = rig.arm
        q0, et, er, way = _reach(arm, rig.start, robot_key)
        if et > IK_TOLERANCE[0] or er > IK_TOLERANCE[1]:
            raise _with_sigma(FeasibilityError(
                "start", None, f"the start pose is {1e3 * et:.2f} mm and "
                f"{math.degrees(er):.3f} deg out of reach", _REMEDY), arm, way.q, 1e-2,
                "way from home to the start")
        arm.robot.forward(q0)
        T0 = arm.robot.frame_pose(arm.frame_id)
    p0 = _image_checked(rig, rig.view, T0, 0.0, "start", "the first image", margin,
                        measured=True)
    desired = vec[-1:].copy() if rig.regulation else np.array(vec)  # the run's own
    frames = vec[np.minimum(idx, held)]
    info: dict = {"q_teach_end": q_end}
    if rig.regulation and n_move >= 3:  # views along the taught motion (the normal n*)
        info["views"] = [_image_checked(rig, rig.teacher, pose(k), k * dt, "teaching",
                                        "a taught image", margin)
                         for k in (n_move // 3, 2 * n_move // 3)]
    return Teaching(rig, times, images, p_star, p0, desired, frames, q0, dt, info)
