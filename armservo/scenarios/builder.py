"""The one teaching step and the one build step of every scenario.

Teaching: the controlled frame moves along the desired motion (exactly when free-flying;
through the QP resolver when on an arm) while the teaching camera films the desired
image sequence; the reference image is taken at the reference pose; the start pose is
reached (by IK from home on an arm) and its image is the first measurement. Every step
is checked before anything runs: a :class:`~armservo.errors.FeasibilityError` names the
phase, the time, the quantity and a remedy.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from tqdm import tqdm

from armservo.errors import ArmservoError, ConfigError, FeasibilityError
from armservo.robot import VelocityResolver
from armservo.robot.backends import make_resolver
from armservo.robot.conditioning import with_path_sigma_min
from armservo.robot.ik import follow_poses, reach_pose_run
from armservo.robot.obstacles import Scene, load_scene
from armservo.scenarios.baselines import law_for
from armservo.scenarios.model import (
    BuiltScenario,
    Law,
    Rig,
    Scenario,
    ScenarioOptions,
    Teaching,
    View,
)
from armservo.sim.loop import measure
from armservo.sim.plants import ArmBody, FreeBody, ServoPlant
from armservo.sim.scene import SceneDescription

__all__ = ["teach", "build", "image_of", "IK_TOLERANCE", "MARGIN"]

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


_TAUGHT: dict[str, object] = {}  # per process: the arm's following of a taught path
_TAUGHT_KEEP = 8


def _follow_taught(arm, q_d0: np.ndarray, path: list, dt: float):
    """:func:`follow_poses` of the taught path, remembered per process: runs that differ
    only in their start, camera or gains (a sweep) teach the same path. The key is the
    robot's config, limits and frame, ``q_d0``, every pose of the path and ``dt``; the
    result is shared (read only)."""
    import hashlib

    robot = arm.robot
    h = hashlib.sha256()
    h.update(repr((robot.config, robot.nq, arm.frame_id, dt)).encode())
    for a in (robot.q_lim, robot.v_max, q_d0,
              robot.model.frames[arm.frame_id].placement.homogeneous,
              np.stack([T.homogeneous for T in path])):
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    key = h.hexdigest()
    if key not in _TAUGHT:
        if len(_TAUGHT) >= _TAUGHT_KEEP:
            _TAUGHT.pop(next(iter(_TAUGHT)))
        _TAUGHT[key] = follow_poses(robot, arm.frame_id, q_d0, path, dt,
                                    VelocityResolver(robot, arm.frame_id, dt))
    return _TAUGHT[key]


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
    rel = rig.motion.poses(n_move, dt)
    q_end, q0 = None, None
    if rig.arm is None:
        poses = [rig.desired_start * T for T in rel]
    else:
        arm = rig.arm
        q_d0, et, er, way = reach_pose_run(arm.robot, arm.frame_id, arm.q_home,
                                           rig.desired_start)
        if et > IK_TOLERANCE[0] or er > IK_TOLERANCE[1]:
            raise _with_sigma(FeasibilityError(
                "teaching", 0.0, f"the desired start is {1e3 * et:.2f} mm and "
                f"{math.degrees(er):.3f} deg out of reach", _REMEDY), arm, way.q, 1e-2,
                "way from home to the desired start")
        n_follow = min(n_path, n_move + 1)  # one held step after the motion
        path = [rig.desired_start * rel[min(k, n_move)] for k in range(n_follow + 1)]
        run = _follow_taught(arm, q_d0, path, dt)
        try:
            _check_following(run, "teaching", dt)
        except FeasibilityError as err:
            raise _with_sigma(err, arm, run.q, dt, "taught path") from None
        poses = run.poses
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
                                         disable=not progress or len(idx) < 300,
                                         mininterval=0.5)])
    except FeasibilityError as err:
        if rig.arm is None:
            raise
        raise _with_sigma(err, rig.arm, run.q, dt, "taught path") from None
    # the start
    T0 = rig.start
    if rig.arm is not None:
        arm = rig.arm
        q0, et, er, way = reach_pose_run(arm.robot, arm.frame_id, arm.q_home, rig.start)
        if et > IK_TOLERANCE[0] or er > IK_TOLERANCE[1]:
            raise _with_sigma(FeasibilityError(
                "start", None, f"the start pose is {1e3 * et:.2f} mm and "
                f"{math.degrees(er):.3f} deg out of reach", _REMEDY), arm, way.q, 1e-2,
                "way from home to the start")
        arm.robot.forward(q0)
        T0 = arm.robot.frame_pose(arm.frame_id)
    p0 = _image_checked(rig, rig.view, T0, 0.0, "start", "the first image", margin,
                        measured=True)
    vec = np.array([pin.SE3ToXYZQUAT(T) for T in poses])
    desired = vec[-1:] if rig.regulation else vec
    frames = vec[np.minimum(idx, held)]
    info: dict = {"q_teach_end": q_end}
    if rig.regulation and n_move >= 3:  # views along the taught motion (the normal n*)
        info["views"] = [_image_checked(rig, rig.teacher, pose(k), k * dt, "teaching",
                                        "a taught image", margin)
                         for k in (n_move // 3, 2 * n_move // 3)]
    return Teaching(rig, times, images, p_star, p0, desired, frames, q0, dt, info)


MAX_UNRESTING_DURATION = 3600.0
"""Longest run of a scenario whose desired motion never rests (the printed free-flying
ones): its desired images and per-tick poses are recorded before the run."""


def run_law(scenario: Scenario, options: ScenarioOptions) -> Law:
    """The law a run uses: the controller chosen (:func:`law_for`), retuned with the
    options' ``gains`` and ``calibration_error``.

    Raises
    ------
    ConfigError
        An unknown controller or gain name, a gain value the law refuses, or a
        calibration error on a law without one.
    """
    law = law_for(scenario, options.controller)
    over = dict(options.gains)
    if options.calibration_error is not None:
        if "calibration_error" not in law.tunable:
            raise ConfigError(f"{scenario.name} ({options.controller}): calibration_error "
                              "applies to the Chapter 6 scenarios")
        over["calibration_error"] = options.calibration_error
    return law.retuned(over)


def validate(options: ScenarioOptions, scenario: Scenario) -> tuple[float, float]:
    """The run's duration and dt, checked before anything runs.

    Raises
    ------
    ConfigError
        A duration or dt that is not finite and positive, dt above 0.1 s, less than one
        tick, a robot or a motion scale given to a free-flying scenario.
    """
    duration = scenario.default_duration if options.duration is None else options.duration
    try:
        duration, dt = float(duration), float(options.dt)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"duration and dt must be numbers, got {duration!r}, "
                          f"{options.dt!r}") from err
    if not (math.isfinite(duration) and duration > 0.0):
        raise ConfigError(f"duration must be a finite number > 0 s, got {duration}")
    if not (math.isfinite(dt) and 0.0 < dt <= 0.1):
        raise ConfigError(f"dt must be in (0, 0.1] s, got {dt}")
    if round(duration / dt) < 1:
        raise ConfigError(f"duration {duration} s is less than one tick of {dt} s")
    if scenario.kind == "free-flying" and duration > MAX_UNRESTING_DURATION \
            and not math.isfinite(scenario.rig(options)[0].motion.span):
        raise ConfigError(
            f"{scenario.name}: its desired motion never rests, and its desired images and "
            f"poses are recorded beforehand; at most {MAX_UNRESTING_DURATION:g} s, got "
            f"{duration:g} s")
    run_law(scenario, options)  # the controller, its gains and calibration error
    k = options.start_scale
    if not (isinstance(k, int | float) and math.isfinite(k) and k >= 0.0):
        raise ConfigError(f"start_scale must be a finite number >= 0, got {k!r}")
    if scenario.kind == "free-flying" and k != 1.0:
        raise ConfigError(f"{scenario.name} reproduces printed poses: start_scale applies to "
                          "the arm scenarios only")
    s = options.motion_scale
    if not (math.isfinite(s) and s > 0.0):
        raise ConfigError(f"motion_scale must be positive, got {s}")
    if scenario.kind == "free-flying":
        if options.robot is not None:
            raise ConfigError(f"{scenario.name} is free-flying: --robot does not apply")
        if s != 1.0:
            raise ConfigError(f"{scenario.name} reproduces printed poses: --motion-scale "
                              "applies to the arm scenarios only")
    return float(duration), float(dt)


def _sensor(rig, info: dict, options: ScenarioOptions, dt: float):
    """The run's :class:`~armservo.sim.sensor.Sensor`, or None for exact projections at
    every tick: the options' if they ask for anything but the ideal camera, else the
    scenario's ``info["sensor"]`` (SensorOptions, or ``sensor(rig, options, dt)``). A
    rendered patch: the world points about the target pose (camera in hand), or the body
    points on the controlled frame (eye-to-hand)."""
    from armservo.sim.sensor import Sensor

    o = options.sensor
    if o is None or o.ideal:  # the scenario's own camera, if it has one
        default = info.get("sensor")
        if callable(default):
            return default(rig, o, dt)
        o = default
    if o is None or o.ideal:
        return None
    return Sensor(rig.view.camera, o, dt, sensor_patch(rig, info))


def sensor_patch(rig, info: dict):
    """``(points_patch, patch_pose(t, T_body))`` of a rig whose features are one planar
    patch (world points about ``info["target_pose"]``, or body points on the controlled
    frame), else None."""
    if rig.directions is not None or (rig.world_points is None) == (rig.body_points is None):
        return None
    if rig.world_points is not None:
        T = info.get("target_pose", rig.start)
        return (rig.world_points - T.translation) @ T.rotation, lambda t, T_body, T=T: T
    return rig.body_points, lambda t, T_body: T_body


def _desired_from_video(rig, info: dict, teaching, options: ScenarioOptions) -> None:
    """Teach by showing: the desired images measured from ``options.desired_video``, or,
    with rendered features, from a video of the teaching phase (``desired.avi``)."""
    o = options.sensor
    filmed = o is not None and o.features != "exact" and not rig.regulation
    if options.desired_video is None and not filmed:
        return
    from armservo.scenarios.desired_video import desired_from_video, film_teaching

    patch = sensor_patch(rig, info)
    if options.desired_video is not None:
        times, images = desired_from_video(options.desired_video, rig, patch)
        teaching.times, teaching.images = times, images
        teaching.info["desired_video"] = str(options.desired_video)
        return
    if patch is None:
        return  # the Sensor refuses it with the reason
    video = film_teaching(rig, teaching, patch)  # in memory; the runner saves it
    times, images = desired_from_video(video, rig, patch)
    teaching.info["desired_video_file"] = video
    teaching.info["desired_video_residual_px"] = float(
        np.max(np.linalg.norm(images - video.exact, axis=2)))
    teaching.times, teaching.frame_poses = times, video.frame_poses  # frames at k / fps
    teaching.images = images  # measured from the video, not the exact projections


def _collision_model(robot, scene: Scene):
    from armservo.robot.collision import CollisionModel  # Coal, only with obstacles

    return CollisionModel(robot, scene)


def run_scene(rig_scene: Scene | None, options: ScenarioOptions) -> Scene | None:
    """The obstacles of a run: the rig's and those of ``options.scene`` (a TOML file;
    its ``[collision]`` settings win), constrained unless ``options.collision`` is False.

    Raises
    ------
    ConfigError
        The scene file is missing or invalid, or repeats an obstacle name.
    """
    scene = rig_scene
    if options.scene is not None:
        extra = load_scene(options.scene)
        obstacles = (() if scene is None else scene.obstacles) + extra.obstacles
        scene = Scene(obstacles, extra.settings)
    if scene is not None and not options.collision:
        scene = scene.with_settings(enabled=False)
    return scene


def build(scenario: Scenario, options: ScenarioOptions, progress: bool = False
          ) -> BuiltScenario:
    """Teach a scenario's rig and build its controller and plant.

    Raises
    ------
    ConfigError
        Invalid options.
    FeasibilityError
        See :func:`teach`.
    """
    duration, dt = validate(options, scenario)
    rig, info = scenario.rig(options)
    if options.sensor is not None and options.sensor.features != "exact":
        from armservo.vision.render import check_render_size

        check_render_size(rig.view.camera.resolution)  # before teaching allocates anything
    teaching = teach(rig, duration, dt, progress)
    _desired_from_video(rig, info, teaching, options)
    law = run_law(scenario, options)
    controller = law.controller(teaching, options)
    scene = None
    if rig.arm is None:
        body = FreeBody(rig.start)
        robot, robot_name = None, "free-flying"
    else:
        robot = rig.arm.robot
        scene = run_scene(rig.scene(teaching) if callable(rig.scene) else rig.scene, options)
        body = ArmBody(robot, rig.arm.frame_id, teaching.q0,
                       make_resolver(robot, rig.arm.frame_id, dt, backend=options.resolver,
                                     solver=options.solver, secondary=options.secondary,
                                     scene=scene))
        robot_name = robot.config.name
    plant = ServoPlant(body, rig.view.mount, rig.world_points, rig.body_points, rig.directions)
    nf = (0 if rig.body_points is None else len(rig.body_points)) + \
        (0 if rig.world_points is None else len(rig.world_points))
    if "initial_pixels" in info:
        initial = info["initial_pixels"](teaching)
    else:
        order = info.get("printed_order", slice(None))
        initial = {"p": teaching.p0[:nf][order].tolist(),
                   "p_star": teaching.p_star[:nf][order].tolist(),
                   "p_d": teaching.images[0][:nf][order].tolist()}
        if rig.directions is not None:
            initial.update(p_v=teaching.p0[nf:][order].tolist(),
                           p_v_star=teaching.images[0][nf:][order].tolist())
    extra = {**info.get("summary", {}), **law.summary(teaching, controller),
             "controller": options.controller, "gains": dict(options.gains),
             "calibration_error": options.calibration_error, "feature_rows": nf,
             "image_size": [int(x) for x in getattr(rig.view.camera, "resolution", (0, 0))]}
    if rig.camera_on_body and rig.world_points is not None:  # camera-to-target distance
        extra["target_points_world"] = np.asarray(rig.world_points).tolist()
    if "printed_pixels" in extra:  # largest distance per list to the printed pixels
        extra["printed_pixel_residual_px"] = {
            k: float(np.max(np.linalg.norm(np.array(initial[k]) - np.array(v), axis=1)))
            for k, v in extra["printed_pixels"].items() if k in initial}
    if rig.arm is not None:
        extra.update(solver=options.solver, motion_scale=options.motion_scale,
                     start_scale=options.start_scale)
        extra.update(resolver=body.resolver.backend,
                     secondary_objective=getattr(body.resolver.secondary, "kind", "none"))
        if scene is not None:
            extra.update(collision_avoidance=scene.settings.enabled,
                         d_min_m=scene.settings.d_min,
                         obstacles=[o.name for o in scene.obstacles])
    fixed = None if rig.camera_on_body else rig.view.mount.pose(0.0, rig.start)
    teacher = None if rig.teaching_view is None else \
        (rig.teaching_view.camera, rig.teaching_view.mount.pose(0.0, rig.start))
    description = SceneDescription(
        robot=robot, camera=rig.view.camera,
        controlled="camera" if rig.camera_on_body else "patch",
        world_points=rig.world_points, body_points=rig.body_points,
        target_pose=info.get("target_pose", rig.start),
        reference_pose=rig.reference, desired_poses=teaching.frame_poses,
        desired_times=teaching.times, fixed_camera_pose=fixed, teaching_camera=teacher,
        obstacles=() if scene is None else scene.obstacles)
    return BuiltScenario(scenario.name, plant, rig.view.camera, controller, duration, dt,
                         teaching, law, robot_name, rig.converge_px, initial, extra,
                         description, info.get("pixel_groups"), nf,
                         None if scene is None else _collision_model(robot, scene),
                         _sensor(rig, info, options, dt), info.get("outcome"))
