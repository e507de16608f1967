"""Section 3.6, the experiment, in simulation: the tracking controller of Section 3.3 on
a model of the virtual-reality test bed.

What is printed, and used as printed
------------------------------------
- ``A`` of the virtual camera and the screen-camera homography ``G_cs`` (3.6.1);
- tracking gains ``K_w = diag(0.1, 0.1, 1.5)``, ``K_v = 0.5 I``, ``gamma = 0.005`` (3.6.2),
  regulation gains ``K_w = diag(0.4, 0.4, 0.9)``, ``K_v = diag(0.5, 0.25, 0.25)``,
  ``gamma = 0.005`` (3.6.3); :class:`TrackingGains` takes the diagonals as printed;
- about 20 frames/s; the desired trajectory is a prerecorded video whose first image is
  the reference image (3.6.2); in regulation one desired set image, which is also the
  reference ("only one homography", 3.6.2);
- the physical camera's 1280 x 768 pixels (3.6.1).

What is ours (the dissertation prints no poses, no scene and no noise figures)
-------------------------------------------------------------------------------
- the scene: a planar target (four X-corners at a square of half side 0.125 m and an
  ArUco marker, :class:`~armservo.vision.target.Target`) on the renderer's textured
  background, 1.5 m in front of the virtual camera (``z_1* = 1.49 m``); the reference,
  the start (1-2.5 cm and 3 deg away) and the desired motion (:func:`twist_3_6`);
- the test bed (:class:`~armservo.sim.screen.TestBed`): the virtual frame is rendered
  (1280 x 1024, principal point at its centre), shown by a screen (black level 16,
  contrast 0.85, 8 bits) and filmed through ``p_c = G_cs p_s`` (camera <- screen,
  ``cv2.warpPerspective``; the dark room beyond the screen's edge) with a lens blur of
  0.6 px and Gaussian camera noise of 1.5 grey levels; the vision software knows
  ``G_cs`` exactly (no calibration error, unless ``TestBed(G_cal=...)``) and maps the
  tracked camera pixels back to screen pixels with ``G_cs^-1``;
- the features: detected once (marker, then ``cornerSubPix``) and tracked by KLT in the
  camera image, in the run and in the desired video alike;
- the latency: 50 ms from exposure to command (the frame transfer, the processing and
  the TCP link to the simulator lumped at the sensor), on top of the up to 50 ms hold
  of a 20 frames/s camera;
- the desired video smoothed offline (cubic Savitzky-Golay, 21 frames, about 1 s)
  before the spline fit, see :func:`track_desired_video`;
- ``z_hat(0) = 1.0 m``; in regulation the normal ``n*`` from the one informative view
  and the prior "the target faces the camera" (:func:`reference_normal`).

The desired trajectory from a video
-----------------------------------
The teaching phase of the builder gives the desired poses at 20 frames/s. The
controller factory (:func:`track_desired_video`) renders each desired frame on the test
bed, writes them to a lossless FFV1 ``.avi`` (:mod:`armservo.vision.video`), reads the
video back and tracks the features through it: those screen pixels replace the exact
projections in the :class:`~armservo.scenarios.model.Teaching` (``images``, ``p_star`` =
the first one), and the first measurement ``p0`` is detected in a rendered frame of the
start; the exact ones stay in ``teaching.info["exact"]`` (checks only). Noise in the video
thus reaches ``p_d``, its spline and the feedforward ``p_ed_dot``, ``w_cd``, as in 3.6.2.

Steady state
------------
The summary's ``steady_state`` holds the errors of the last :data:`WINDOW` seconds
(mean and largest absolute values): pixel errors per axis over the four points, the
translation error ``e`` of (3-6) and the rotation error ``|q~_v|``, both as the
controller measured them (what the test bed could plot) and true (from the poses). The
printed ``[15 px, 10 px, 0.01]`` has the units of ``e = [u - u_d, v - v_d, ln(z/z_d)]``.
It is filled by the law's truth after the run (the summary dict is the controller's
``steady_state``, written with the summary at the end).
"""

from __future__ import annotations

import math
from functools import partial
from pathlib import Path

import numpy as np
import pinocchio as pin

from armservo.control.base import TrackingGains
from armservo.control.desired import DesiredImageTrajectory, sample_views
from armservo.control.quaternion_tracking import CameraInHandTracker
from armservo.errors import ArmservoError, DecompositionError, FeasibilityError
from armservo.geometry.camera import PinholeCamera
from armservo.geometry.homography import (
    EuclideanReconstructor,
    check_features,
    decompose_homography,
    estimate_reference_normal,
)
from armservo.geometry.rotations import rot_x, rot_y, rot_z
from armservo.scenarios import laws
from armservo.scenarios.desired_video import smooth_desired
from armservo.scenarios.model import Law, Rig, View
from armservo.sim.motion import Motion
from armservo.sim.plants import CameraMount
from armservo.sim.scene import look_at, square_patch
from armservo.sim.screen import G_CS_PRINTED, ScreenSensor, TestBed
from armservo.sim.sensor import SensorOptions
from armservo.sim.truth import Poses, project_pinhole

__all__ = ["A_3_6", "G_CS", "GAINS_TRACKING", "GAINS_REGULATION", "FRAME_RATE", "LATENCY",
           "IMAGE_NOISE", "TESTBED", "SENSOR", "WINDOW", "PRINTED_STEADY_STATE",
           "DURATION_TRACKING", "DURATION_REGULATION", "twist_3_6", "rig_3_6",
           "track_desired_video", "reference_normal", "NORMAL_PRIOR", "experiment_law",
           "LAW_TRACKING", "LAW_REGULATION"]

A_3_6 = np.array([[1545.1, 0.0, 640.0], [0.0, 1545.1, 512.0], [0.0, 0.0, 1.0]])  # 3.6.1
G_CS = G_CS_PRINTED  # 3.6.1: camera <- screen
GAINS_TRACKING = TrackingGains((0.1, 0.1, 1.5), (0.5, 0.5, 0.5), 0.005)  # 3.6.2
GAINS_REGULATION = TrackingGains((0.4, 0.4, 0.9), (0.5, 0.25, 0.25), 0.005)  # 3.6.3
FRAME_RATE = 20.0  # 3.6.2: "approximately 20 frames/second"
LATENCY = 0.05  # ours: exposure to command, s
IMAGE_NOISE = 1.5  # ours: camera noise, grey levels
HALF_SIDE = 0.125  # ours: the target's square, m
Z_HAT0 = 1.0  # ours: z_1* estimate at t = 0 (true 1.49), m
WINDOW = 5.0  # the steady-state window: the last seconds of a run
PRINTED_STEADY_STATE = [15.0, 10.0, 0.01]  # 3.6.2, "approximately", units of e (3-6)
DURATION_TRACKING = 30.0
DURATION_REGULATION = 30.0
VISIBLE_MARGIN = 30.0  # screen px the desired features keep from what the camera films
SMOOTHING_FRAMES = 21  # ours: Savitzky-Golay window of the desired video (cubic), frames

TESTBED = TestBed(A_3_6, G_cs=G_CS, image_noise=IMAGE_NOISE)
SENSOR = SensorOptions("klt", FRAME_RATE, LATENCY, 0.0, IMAGE_NOISE, seed=36)
_VIDEO_SEED = 3602  # the desired video's camera noise
_START_SEED = 3603  # the frame of the start (p0)


def twist_3_6(t: float) -> np.ndarray:
    """Our desired body twist of the virtual camera (3.6.2 only says "some chosen
    velocity functions"): sways of +-2.5, 1.25 and 2.5 cm, tilts of up to +-0.5 deg and a
    turn of +-9 deg about the optical axis; the desired pixels move at up to 25 px/s."""
    return np.array([0.01 * math.cos(0.4 * t), 0.0075 * math.cos(0.6 * t),
                     0.0075 * math.cos(0.3 * t), 0.003 * math.cos(0.5 * t),
                     0.003 * math.cos(0.35 * t), 0.04 * math.cos(0.25 * t)])


def _reference() -> pin.SE3:
    """F*: the first desired image is the reference image (3.6.2)."""
    return look_at([0.05, -0.04, 1.5], [0.0, -0.1, 0.0], up=(0.0, 1.0, 0.0), roll=0.1)


def _start(reference: pin.SE3) -> pin.SE3:
    """F(0): 1, -0.75, -2.5 cm and 0.5, -0.25, 3 deg from F* (camera axes)."""
    R = rot_x(math.radians(0.5)) @ rot_y(math.radians(-0.25)) @ rot_z(math.radians(3.0))
    return reference * pin.SE3(R, np.array([0.01, -0.0075, -0.025]))


def _sensor(rig: Rig, options, dt: float, bed: TestBed, sensor: SensorOptions) -> ScreenSensor:
    """The test bed's sensor of a run (the patch is the world frame)."""
    return ScreenSensor(bed, sensor, dt, rig.world_points, lambda t, T_body: pin.SE3.Identity())


def rig_3_6(regulation: bool, bed: TestBed = TESTBED, sensor: SensorOptions = SENSOR
            ) -> tuple[Rig, dict]:
    """The experiment's rig: the free-flying virtual camera, the target at the world
    origin, the printed ``A`` and frame rate; ``bed`` and ``sensor`` (the test bed and
    its frames, latency and tracking) go to the run's sensor and the desired video.

    ``regulation``: one desired set image at F*, which is also the reference.
    """
    ref = _reference()
    motion = Motion(span=0.0) if regulation else Motion(twist=twist_3_6)
    rig = Rig(reference=ref, desired_start=ref, start=_start(ref), motion=motion,
              view=View(PinholeCamera(bed.A, bed.screen_resolution),
                        CameraMount(on_body=pin.SE3.Identity())),
              world_points=square_patch(HALF_SIDE).points, frame_rate=FRAME_RATE,
              regulation=regulation, converge_px=0.5 if regulation else 3.0)
    info = {"target_pose": pin.SE3.Identity(),
            "sensor": partial(_sensor, bed=bed, sensor=sensor),
            "summary": {"experiment": {
                "section": "3.6.3 regulation" if regulation else "3.6.2 tracking",
                "frame_rate": FRAME_RATE, "latency_s": sensor.latency,
                "features": sensor.features, "camera_noise_grey": bed.image_noise,
                "calibration_error": bool(bed.G_cal is not None
                                          and not np.allclose(bed.G_cal, bed.G_cs))}}}
    return rig, info


# --- the desired trajectory from a video -----------------------------------------------------
def _track_frames(frames, bed: TestBed, target, what: str, times) -> tuple[np.ndarray, int]:
    """Screen pixels (K, N, 2) of the target tracked through camera frames, and the
    number of full detections."""
    from armservo.vision.features import CornerDetector, KLTTracker

    tracker = KLTTracker(CornerDetector(target, bed.detector_camera()))
    out = []
    for k, frame in enumerate(frames):
        try:
            out.append(bed.to_screen(tracker.track(frame)))
        except ArmservoError as err:
            t = float(times[min(k, len(times) - 1)])
            raise FeasibilityError("teaching", t, f"{what}, frame {k}: {type(err).__name__}: "
                                   f"{err}", "another start or desired motion") from err
    return np.array(out), tracker.detections


def track_desired_video(teaching, bed: TestBed = TESTBED, folder: str | Path | None = None,
                        smoothing: int = SMOOTHING_FRAMES) -> dict:
    """Replace the teaching's exact desired pixels by those tracked (KLT) in a video of
    the test bed.

    Renders the desired frames on the test bed (the simulator's side, from the desired
    poses), encodes them as ``desired.avi`` (FFV1, lossless) in memory (written into
    ``folder`` when given), decodes it and tracks the features. The tracked pixels are
    smoothed offline (a cubic Savitzky-Golay filter of ``smoothing`` frames; 0 or 1:
    none; :func:`~armservo.scenarios.desired_video.smooth_desired`) and become
    ``teaching.images``; ``teaching.p_star`` is the first tracked image
    (the reference, 3.6.2) and ``teaching.p0`` is detected in a rendered frame of the
    start. The exact ones go to ``teaching.info["exact"]``.

    Without the smoothing, the noise of the tracked corners (0.05-0.1 px rms) gives the
    desired rotation of the homographies errors of order 0.1 rad/s rms in its rate
    ``w_cd`` (3-14) (the spline interpolates, then is differentiated): far more than the
    desired rate about x and y itself (0.003 rad/s), and enough to destabilize the
    printed gains (the tracking run diverges after about 15 s).

    Returns
    -------
    dict
        What the video gave: frames, detections, the error of the tracked (and of the
        smoothed) pixels against the exact ones (rms and largest, px).

    Raises
    ------
    FeasibilityError
        A desired feature outside what the camera films of the screen, or features lost
        in the video or the start frame.
    """
    from armservo.vision.target import Target
    from armservo.vision.video import decode_video, encode_video, write_bytes_atomic

    rig = teaching.rig
    for k, p in enumerate(teaching.images):  # the camera films only part of the screen
        m = bed.visible_margin(p)
        if m < VISIBLE_MARGIN:
            raise FeasibilityError("teaching", float(teaching.times[k]),
                                   f"a desired feature {m:.1f} px from the border of what "
                                   f"the camera films of the screen (margin "
                                   f"{VISIBLE_MARGIN:g} px)", "a smaller desired motion")
    target = Target(rig.world_points)  # the patch frame is the world
    mount = rig.view.mount.on_body
    poses = [pin.XYZQUATToSE3(v) * mount for v in teaching.frame_poses]
    rng = np.random.default_rng(_VIDEO_SEED)
    frames = (bed.frame(T.inverse(), target, rng) for T in poses)
    data = encode_video(frames, fps=rig.frame_rate)  # lossless, in memory
    if folder is not None:
        write_bytes_atomic(Path(folder) / "desired.avi", data)
    images, detections = _track_frames(decode_video(data), bed, target,
                                       "the desired video", teaching.times)
    if len(images) != len(poses):
        raise FeasibilityError("teaching", None, f"the desired video gave {len(images)} of "
                               f"{len(poses)} frames", "another codec or a PNG folder")
    start = bed.frame(rig.start.inverse() * pin.SE3.Identity(), target,
                      np.random.default_rng(_START_SEED))
    p0, _ = _track_frames([start], bed, target, "the start frame", [0.0])
    smoothed = smooth_desired(images, smoothing)
    err = np.linalg.norm(images - teaching.images, axis=2)
    err_s = np.linalg.norm(smoothed - teaching.images, axis=2)
    teaching.info["exact"] = {"images": teaching.images, "p_star": teaching.p_star,
                              "p0": teaching.p0}
    teaching.info["tracked"] = images
    teaching.images, teaching.p_star, teaching.p0 = smoothed, images[0].copy(), p0[0]
    return {"frames": len(images), "container": ".avi",
            "detections": detections, "rms_px": float(np.sqrt(np.mean(err ** 2))),
            "max_px": float(err.max()),
            "smoothing_frames": int(smoothing) if smoothed is not images else 0,
            "smoothed_rms_px": float(np.sqrt(np.mean(err_s ** 2))),
            "smoothed_max_px": float(err_s.max()),
            "p0_error_px": float(np.linalg.norm(p0[0] - teaching.info["exact"]["p0"],
                                                axis=1).max())}


# --- the law ----------------------------------------------------------------------------------
NORMAL_PRIOR = np.array([0.0, 0.0, 1.0])  # ours: the target roughly faces the camera at F*


def reference_normal(A: np.ndarray, p_star: np.ndarray, p0: np.ndarray, images: np.ndarray
                     ) -> tuple[np.ndarray, str]:
    """``n*`` from measurable images, and how it was chosen: the normal shared by the
    first image and the desired images (:func:`estimate_reference_normal`), or, with one
    informative view only (regulation to the reference image), the visible candidate of
    the first image's decomposition closest to :data:`NORMAL_PRIOR`.

    Raises
    ------
    DecompositionError
        No visible candidate (the first image is the reference image).
    """
    try:
        return estimate_reference_normal(A, p_star, [p0, *sample_views(images)]), "shared"
    except DecompositionError:
        rec = EuclideanReconstructor(A, p_star)
        H = rec.homography(rec.normalize(check_features(p0, "first image")))
        cands = [s.n for s in decompose_homography(H, rec.m_ref)
                 if s.visible and np.all(np.isfinite(s.n))]
        if not cands:
            raise
        n = max(cands, key=lambda c: float(c @ NORMAL_PRIOR))
        return n / np.linalg.norm(n), "prior"


def _controller(teaching, options, gains: TrackingGains, z_hat0: float, bed: TestBed,
                smoothing: int):
    video = track_desired_video(teaching, bed, smoothing=smoothing)
    A = teaching.rig.view.camera.A
    normal, how = reference_normal(A, teaching.p_star, teaching.p0, teaching.images)
    desired = DesiredImageTrajectory(teaching.times, teaching.images,
                                     EuclideanReconstructor(A, teaching.p_star, normal))
    # (3-19), (3-21), (3-22) on the video's pixels
    ctrl = CameraInHandTracker(EuclideanReconstructor(A, teaching.p_star, normal), desired,
                               gains, z_hat0)
    rig = teaching.rig
    n_true = -(rig.reference.rotation.T @ np.array([0.0, 0.0, 1.0]))  # the patch's +z, in F*
    video["normal"] = {"choice": how, "n_star": normal.tolist(),
                       "error_deg": float(np.degrees(np.arccos(min(1.0, normal @ n_true))))}
    ctrl.desired_video = video
    ctrl.steady_state = {}  # filled by the truth after the run (it is in the summary)
    ctrl.window_rows = None
    return ctrl


def _abs_stats(x: np.ndarray) -> dict:
    """Mean and largest ``|x|`` per component over the leading axes."""
    a = np.abs(x.reshape(-1, x.shape[-1]))
    return {"mean_abs": a.mean(axis=0).tolist(), "max_abs": a.max(axis=0).tolist()}


def _rotation_stats(q: np.ndarray) -> dict:
    n = np.linalg.norm(q[:, 1:], axis=1)
    deg = np.degrees(2.0 * np.arcsin(np.minimum(n, 1.0)))
    return {"mean": float(n.mean()), "max": float(n.max()), "max_angle_deg": float(deg.max())}


def _truth(teach, ctrl, log, base: Law, window: float) -> dict:
    """The base truth (V, ``q_tilde_true``, ``e_true``), and the steady-state errors of
    the last ``window`` seconds seen so far (chunk by chunk) into ``ctrl.steady_state``."""
    out = base.truth(teach, ctrl, log)  # V (3-26), q~ (3-5) and e (3-6) from the poses
    rig = teach.rig
    n = log.n
    if n == 0:
        return out
    k = np.minimum(log.base + np.arange(n), len(teach.desired_poses) - 1)
    des = Poses(teach.desired_poses[k]).compose(rig.view.mount.on_body)
    cam = Poses(log["camera_pose"])
    A = rig.view.camera.A
    p_true = np.stack([project_pinhole(A, cam.points(P)) for P in rig.world_points], axis=1)
    p_d_true = np.stack([project_pinhole(A, des.points(P)) for P in rig.world_points], axis=1)
    rows = {"t": log["t"], "px_true": p_true - p_d_true, "px_meas": log["p"] - log["p_d"],
            "e_meas": log["e"], "e_true": out["e_true"],  # (3-6)
            "q_meas": log["q_tilde"], "q_true": out["q_tilde_true"]}  # (3-5)
    kept = ctrl.window_rows
    if kept is not None and len(kept["t"]) and rows["t"][0] > kept["t"][-1]:
        rows = {name: np.concatenate((kept[name], v)) for name, v in rows.items()}
    keep = rows["t"] >= rows["t"][-1] - window - 1e-9
    ctrl.window_rows = {name: v[keep] for name, v in rows.items()}
    w = ctrl.window_rows
    ctrl.steady_state.clear()
    ctrl.steady_state.update({
        "window_s": [float(w["t"][0]), float(w["t"][-1])],
        "true": {"pixel_error_px": _abs_stats(w["px_true"]), "e": _abs_stats(w["e_true"]),
                 "rotation_error": _rotation_stats(w["q_true"])},
        "measured": {"pixel_error_px": _abs_stats(w["px_meas"]), "e": _abs_stats(w["e_meas"]),
                     "rotation_error": _rotation_stats(w["q_meas"])},
        "printed_e": PRINTED_STEADY_STATE})
    return out


def _summary(teaching, ctrl, base: Law) -> dict:
    return {**base.summary(teaching, ctrl), "desired_video": ctrl.desired_video,
            "steady_state": ctrl.steady_state}


def experiment_law(gains: TrackingGains, z_hat0: float = Z_HAT0, bed: TestBed = TESTBED,
                   window: float = WINDOW, smoothing: int = SMOOTHING_FRAMES) -> Law:
    """Section 3.3's law on the test bed: the controller from the desired video
    (:func:`track_desired_video`, ``smoothing`` frames), V of (3-26), and the steady-state
    errors of the last ``window`` seconds in the summary (filled after the run). ``bed``
    must be the rig's (:func:`rig_3_6`)."""
    base = laws.camera_in_hand(gains, z_hat0)
    return Law(partial(_controller, gains=gains, z_hat0=z_hat0, bed=bed, smoothing=smoothing),
               partial(_truth, base=base, window=window), partial(_summary, base=base))


LAW_TRACKING = experiment_law(GAINS_TRACKING)
LAW_REGULATION = experiment_law(GAINS_REGULATION)
