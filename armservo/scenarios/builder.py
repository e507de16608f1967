"""The one build step of every scenario: the options checked, the rig taught
(:mod:`armservo.scenarios.teaching`), then the law's controller, the plant, the sensor
and what the summary and the viewer need, in one :class:`BuiltScenario`.
"""

from __future__ import annotations

import inspect
import math

import numpy as np

from armservo.errors import ConfigError
from armservo.robot.backends import make_resolver
from armservo.robot.obstacles import Scene, load_scene
from armservo.scenarios.baselines import law_for
from armservo.scenarios.model import BuiltScenario, Law, Rig, ScenarioOptions, Teaching
from armservo.scenarios.teaching import _with_sigma as _with_sigma  # noqa: F401 (tests)
from armservo.scenarios.teaching import teach
from armservo.sim.plants import ArmBody, FreeBody, ServoPlant
from armservo.sim.scene import SceneDescription

__all__ = ["build", "validate", "run_law", "law_gains", "run_scene", "sensor_patch",
           "MAX_UNRESTING_DURATION"]

MAX_UNRESTING_DURATION = 3600.0
"""Longest run of a scenario whose desired motion never rests (the printed free-flying
ones): its desired images and per-tick poses are recorded before the run."""


def run_law(scenario, options: ScenarioOptions) -> Law:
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


def law_gains(scenario, law: Law, options: ScenarioOptions) -> dict:
    """Every gain the run's ``law`` uses, by its tunable name (the overrides applied):
    the defaults of its ``tune``, or of the chosen law's when retuned through a partial."""
    full = _defaults(law.tune) or _defaults(law_for(scenario, options.controller).tune)
    full.update(dict(options.gains))
    if "calibration_error" in full and options.calibration_error is not None:
        full["calibration_error"] = options.calibration_error
    return {k: p for k, v in full.items() if (p := _plain(v)) is not None}


def _defaults(fn) -> dict:
    if fn is None:
        return {}
    try:
        par = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):
        return {}
    return {p.name: p.default for p in par if p.default is not inspect.Parameter.empty}


def _plain(v):
    """``v`` as JSON can hold it (arrays as lists), or None."""
    if isinstance(v, np.ndarray | np.generic):
        return v.tolist()
    if isinstance(v, int | float | str | bool) or v is None:
        return v
    if isinstance(v, list | tuple) and all(isinstance(x, int | float) for x in v):
        return list(v)
    return None


def validate(options: ScenarioOptions, scenario) -> tuple[float, float]:
    """The run's duration and dt, checked before anything runs (``scenario``: a
    :class:`~armservo.scenarios.scenario.Scenario`, not imported: it calls this).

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


FLOOR_CLEARANCE = 0.05
"""The 3-D camera's floor lies this far below the robot's base or the patch, m."""


def _sensor(rig, info: dict, options: ScenarioOptions, dt: float, plant=None, scene=None):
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
    lens_shows = getattr(rig.view.camera, "lens", None) is not None and o is not None \
        and not o.undistort  # the distorted pixels reach the law
    if o is None or (o.ideal and not lens_shows):
        return None
    robot = None if rig.arm is None else rig.arm.robot
    patch = sensor_patch(rig, info)
    floor = 0.0
    if patch is not None:  # below the robot's base and the patch at the start
        T = patch[1](0.0, rig.start)
        floor = min(0.0, float(np.min(patch[0] @ T.rotation.T[:, 2] + T.translation[2])))
        floor -= FLOOR_CLEARANCE
    sensor = Sensor(rig.view.camera, o, dt, patch, (robot, scene, floor))
    if plant is not None:
        sensor.bind(plant)
    return sensor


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


def _teach_by_showing(rig, info: dict, teaching, options: ScenarioOptions) -> None:
    """Teach by showing: the desired images measured from ``options.desired_video``, or,
    with rendered features, from a video of the teaching phase (``desired.avi``)."""
    o = options.sensor
    filmed = o is not None and o.features != "exact" and not rig.regulation
    if options.desired_video is None and not filmed:
        return
    from armservo.scenarios.desired_video import detect_desired_images, film_teaching

    patch = sensor_patch(rig, info)
    if options.desired_video is not None:
        times, images = detect_desired_images(options.desired_video, rig, patch,
                                              undistort=o is None or o.undistort)
        teaching.times, teaching.images = times, images
        teaching.info["desired_video"] = str(options.desired_video)
        return
    if patch is None:
        return  # the Sensor refuses it with the reason
    video = film_teaching(rig, teaching, patch)  # in memory; the runner saves it
    times, images = detect_desired_images(video, rig, patch, undistort=o.undistort)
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


def build(scenario, options: ScenarioOptions, progress: bool = False
          ) -> BuiltScenario:
    """Teach a scenario's rig and build its controller and plant.

    Parameters
    ----------
    scenario : Scenario
        (:class:`armservo.scenarios.scenario.Scenario`, whose ``build`` calls this.)
    options : ScenarioOptions
    progress : bool
        A progress bar over the desired images.

    Raises
    ------
    ConfigError
        Invalid options.
    FeasibilityError
        See :func:`~armservo.scenarios.teaching.teach`.
    """
    duration, dt = validate(options, scenario)
    rig, info = scenario.rig(options)
    if options.sensor is not None and options.sensor.features != "exact":
        from armservo.vision.render import check_render_size

        check_render_size(rig.view.camera.resolution)  # before teaching allocates anything
    teaching = teach(rig, duration, dt, progress)
    _teach_by_showing(rig, info, teaching, options)
    law = run_law(scenario, options)
    controller = law.controller(teaching, options)
    body, scene = _body(rig, teaching, options, dt)
    robot = None if rig.arm is None else rig.arm.robot
    plant = ServoPlant(body, rig.view.mount, rig.world_points, rig.body_points, rig.directions)
    nf = (0 if rig.body_points is None else len(rig.body_points)) + \
        (0 if rig.world_points is None else len(rig.world_points))
    initial = _initial_pixels(rig, info, teaching, nf)
    extra = _summary_extras(rig, info, options, law.summary(teaching, controller), nf,
                            initial, body, scene)
    return BuiltScenario(scenario.name, plant, rig.view.camera, controller, duration, dt,
                         teaching, law, "free-flying" if robot is None else robot.config.name,
                         rig.converge_px, initial, extra,
                         _description(rig, info, teaching, robot, scene),
                         info.get("pixel_groups"), nf,
                         None if scene is None else _collision_model(robot, scene),
                         _sensor(rig, info, options, dt, plant, scene), info.get("outcome"),
                         law_gains(scenario, law, options))


def _body(rig: Rig, teaching: Teaching, options: ScenarioOptions, dt: float):
    """The controlled body (free-flying, or the arm through its resolver) and the run's
    obstacles (None when free-flying or none)."""
    if rig.arm is None:
        return FreeBody(rig.start), None
    robot = rig.arm.robot
    scene = run_scene(rig.scene(teaching) if callable(rig.scene) else rig.scene, options)
    resolver = make_resolver(robot, rig.arm.frame_id, dt, backend=options.resolver,
                             solver=options.solver, secondary=options.secondary,
                             scene=scene, dynamics_limits=options.dynamics_limits)
    if options.plant == "mujoco":  # a dynamic plant behind the driver protocol
        from armservo.drivers import DriverBody, MujocoDriver

        return DriverBody(MujocoDriver(robot, teaching.q0, dt, scene=scene),
                          rig.arm.frame_id, resolver), scene
    return ArmBody(robot, rig.arm.frame_id, teaching.q0, resolver), scene


def _initial_pixels(rig: Rig, info: dict, teaching: Teaching, nf: int) -> dict:
    """The first measured, reference and desired pixels (the printed order if any)."""
    if "initial_pixels" in info:
        return info["initial_pixels"](teaching)
    order = info.get("printed_order", slice(None))
    initial = {"p": teaching.p0[:nf][order].tolist(),
               "p_star": teaching.p_star[:nf][order].tolist(),
               "p_d": teaching.images[0][:nf][order].tolist()}
    if rig.directions is not None:
        initial.update(p_v=teaching.p0[nf:][order].tolist(),
                       p_v_star=teaching.images[0][nf:][order].tolist())
    return initial


def _summary_extras(rig: Rig, info: dict, options: ScenarioOptions, law_summary: dict,
                    nf: int, initial: dict, body, scene: Scene | None) -> dict:
    """What the summary says of the scenario, its law, its options and its arm."""
    extra = {**info.get("summary", {}), **law_summary,
             "controller": options.controller, "gains": dict(options.gains),
             "plant": options.plant, "dynamics_limits": bool(options.dynamics_limits),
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
    return extra


def _description(rig: Rig, info: dict, teaching: Teaching, robot,
                 scene: Scene | None) -> SceneDescription:
    """What the viewer draws."""
    fixed = None if rig.camera_on_body else rig.view.mount.pose(0.0, rig.start)
    teacher = None if rig.teaching_view is None else \
        (rig.teaching_view.camera, rig.teaching_view.mount.pose(0.0, rig.start))
    return SceneDescription(
        robot=robot, camera=rig.view.camera,
        controlled="camera" if rig.camera_on_body else "patch",
        world_points=rig.world_points, body_points=rig.body_points,
        target_pose=info.get("target_pose", rig.start),
        reference_pose=rig.reference, desired_poses=teaching.frame_poses,
        desired_times=teaching.times, fixed_camera_pose=fixed, teaching_camera=teacher,
        obstacles=() if scene is None else scene.obstacles)
