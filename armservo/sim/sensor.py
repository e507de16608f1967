"""The camera as a sensor: what the controller receives, when, and how exact.

``features = "exact"`` projects the feature points (today's default). ``"detect"``
renders each camera frame from the true poses (the simulator's side) and finds the
X-corners in it (:class:`~armservo.vision.features.CornerDetector`); ``"klt"`` detects
once and then tracks (:class:`~armservo.vision.features.KLTTracker`). Frames come at
``fps`` (None: every tick); the controller receives a frame ``latency`` seconds after its
exposure and holds it until the next one arrives. The plant rests before t = 0, so the
frame exposed at 0 stands for the ones before it. ``pixel_noise`` adds Gaussian noise (px)
to the measured features in every mode; ``image_noise`` (grey levels) to the frames.

Only the measured pixels reach the controller (logged as ``p``); the exact projection of
the same tick is logged beside them (``p_true``, ground truth: the summary's pixel errors
are true ones). ``measurement_rms_px`` compares each measurement with the exact
projection at its exposure.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from armservo.errors import ConfigError

__all__ = ["FEATURE_MODES", "CAMERA_MODELS", "SensorOptions", "Sensor", "checker_samples"]

FEATURE_MODES = ("exact", "detect", "klt")
CAMERA_MODELS = ("plane", "mujoco")
"""How rendered frames are drawn: the printed patch warped into the image (exact for the
plane, never hidden), or the whole scene in 3-D by MuJoCo (the arm, the obstacles, the
floor: occlusion; :class:`~armservo.vision.scene_camera.SceneCamera`)."""
SUPERSAMPLE = 4  # canvas pixels per frame pixel of the rendered frames


@dataclass(frozen=True)
class SensorOptions:
    """How the camera measures.

    Attributes
    ----------
    features : str
        One of :data:`FEATURE_MODES`.
    fps : float or None
        Frames per second (None: one per control tick).
    latency : float
        s from a frame's exposure to the controller, >= 0.
    pixel_noise : float
        Standard deviation of Gaussian noise on the measured features, px.
    image_noise : float
        Standard deviation of Gaussian noise on the rendered frames, grey levels.
    seed : int
        Seed of the noise.
    undistort : bool
        Undo the camera's lens on the measured features before the law (Hu's laws assume
        a pinhole); False hands the law the distorted pixels. No effect without a lens.
    camera_model : str
        One of :data:`CAMERA_MODELS`: how rendered frames are drawn.
    shadows : bool
        The 3-D camera's light casts shadows (``camera_model = "mujoco"`` only).
    """

    features: str = "exact"
    fps: float | None = None
    latency: float = 0.0
    pixel_noise: float = 0.0
    image_noise: float = 0.0
    seed: int = 0
    undistort: bool = True
    camera_model: str = "plane"
    shadows: bool = False

    def __post_init__(self) -> None:
        if self.features not in FEATURE_MODES:
            raise ConfigError(f"features must be one of {list(FEATURE_MODES)}, got "
                              f"{self.features!r}")
        if self.camera_model not in CAMERA_MODELS:
            raise ConfigError(f"camera_model must be one of {list(CAMERA_MODELS)}, got "
                              f"{self.camera_model!r}")
        if self.camera_model != "plane" and self.features == "exact":
            raise ConfigError(f"--camera-model {self.camera_model} renders camera frames: "
                              "use it with --features detect or klt")
        if not isinstance(self.shadows, bool):
            raise ConfigError(f"shadows must be a boolean, got {self.shadows!r}")
        if self.shadows and self.camera_model != "mujoco":
            raise ConfigError("--shadows are cast in the 3-D scene: use it with "
                              "--camera-model mujoco")
        if self.fps is not None and not (math.isfinite(self.fps) and self.fps > 0):
            raise ConfigError(f"fps must be a finite number > 0, got {self.fps!r}")
        for name in ("latency", "pixel_noise", "image_noise"):
            x = getattr(self, name)
            if not (isinstance(x, int | float) and math.isfinite(x) and x >= 0):
                raise ConfigError(f"{name} must be a finite number >= 0, got {x!r}")

    @property
    def ideal(self) -> bool:
        """Exact features at every tick, no latency, no noise (the compiled fast path)."""
        return (self.features == "exact" and self.fps is None and self.latency == 0
                and self.pixel_noise == 0)


def checker_samples(detector) -> np.ndarray:
    """The patch-frame offsets (S, 3) from a feature point of the grey samples its
    X-corner check reads (:meth:`CornerDetector.check_contrast`): a feature is hidden
    when any of them, or the point itself, is."""
    return np.c_[detector._quadrants, np.zeros(len(detector._quadrants))]


class Sensor:
    """The measurements of one run (see the module docstring).

    Parameters
    ----------
    camera : PinholeCamera or CatadioptricCamera
    options : SensorOptions
    dt : float
        Control period, s.
    patch : tuple, optional
        ``(points_patch (N, 3), patch_pose)`` for rendered frames: the feature points in
        the patch frame (z = 0) and ``patch_pose(t, T_body) -> pinocchio.SE3``, the patch
        in the world.
    world : tuple, optional
        ``(robot, scene, floor_height)`` for ``camera_model = "mujoco"``: the arm (its
        configuration read from the plant given to :meth:`bind`), the obstacles (a Scene
        or None) and the floor's height, m.

    Raises
    ------
    ConfigError
        Rendered features without a planar patch (e.g. vanishing points); the 3-D
        camera without an arm.
    WorkLimitError
        Rendered features of an image above the renderer's limit (4096 x 4096 px,
        :func:`~armservo.vision.render.check_render_size`).
    """

    def __init__(self, camera, options: SensorOptions, dt: float, patch=None, world=None):
        self.camera, self.options, self.dt = camera, options, float(dt)
        self.scene_camera = None  # the 3-D renderer (camera_model "mujoco")
        self.plant = None  # whose q the 3-D renderer shows (bind)
        self.occluded_frames, self.first_occlusion_t = 0, None
        self.occluders: dict[str, int] = {}
        self.lens = getattr(camera, "lens", None)
        self.rng = np.random.default_rng(options.seed)
        self.period = 0.0 if options.fps is None else 1.0 / options.fps
        self.next_exposure = 0.0
        self.queue: deque = deque()
        self.current: tuple | None = None  # (t_exposure, measured, true)
        self.frames, self.sq, self.n_px, self.max_err = 0, 0.0, 0, 0.0
        self.detector = self.tracker = None
        self.last_frame: np.ndarray | None = None
        self._desired: np.ndarray | None = None  # the controller's last p_d (for the video)
        self._pending: tuple | None = None  # (frame, measured, t): waits for its p_d
        self.video = None
        self.video_path = None
        if options.features != "exact":
            if patch is None:
                raise ConfigError(
                    f"--features {options.features} renders a planar patch of feature "
                    "points; this scenario's features are not one (vanishing points, or "
                    "no patch): use --features exact")
            from armservo.vision.features import CornerDetector, KLTTracker
            from armservo.vision.render import check_render_size
            from armservo.vision.target import Target

            check_render_size(camera.resolution, SUPERSAMPLE)  # before any allocation

            points, self.patch_pose = patch
            self.target = Target(points)
            if options.camera_model == "mujoco":
                if world is None or world[0] is None:
                    raise ConfigError("--camera-model mujoco renders the arm and its scene:"
                                      " an arm scenario only")
                if getattr(camera, "model", "pinhole") != "pinhole":
                    raise ConfigError("--camera-model mujoco renders a pinhole camera (the "
                                      "catadioptric one is drawn by the plane model)")
                from armservo.vision.scene_camera import SceneCamera

                robot, scene, floor = world
                self.scene_camera = SceneCamera(robot, camera, self.target, scene=scene,
                                                floor_height=floor, shadows=options.shadows)
            self.detector = CornerDetector(self.target, camera)
            if options.features == "klt":
                self.tracker = KLTTracker(self.detector)

    def bind(self, plant) -> None:
        """The plant whose configuration the 3-D camera renders (``plant.body.q``)."""
        self.plant = plant

    def log_shapes(self, n: int) -> dict[str, tuple[int, ...]]:
        """The signals this sensor adds: the exact pixels now (ground truth) and the age
        of the measurement the controller used."""
        return {"p_true": (n, 2), "measurement_age": ()}

    def frame(self, t: float, T_wc: pin.SE3, T_body: pin.SE3) -> np.ndarray:
        """The camera frame exposed at ``t`` (the simulator's side: true poses)."""
        if self.scene_camera is not None:
            return self._scene_frame(t, T_wc, T_body)
        from armservo.vision.render import render

        T_cp = T_wc.inverse() * self.patch_pose(t, T_body)
        return render(self.camera, T_cp, self.target, supersample=SUPERSAMPLE,
                      noise_sigma=self.options.image_noise, rng=self.rng)

    def _q(self):
        if self.plant is None:
            raise ConfigError("the 3-D camera renders the arm: Sensor.bind(plant) first")
        return self.plant.body.q

    def _scene_frame(self, t: float, T_wc: pin.SE3, T_body: pin.SE3) -> np.ndarray:
        """The 3-D frame; what hides a feature is counted (ground truth, for the summary
        and the message of a lost feature only)."""
        T_wp = self.patch_pose(t, T_body)
        q = self._q()
        img = self.scene_camera.render(q, T_wc, T_wp)
        hidden = self._hidden(q, T_wc, T_wp)
        if hidden:
            self.occluded_frames += 1
            if self.first_occlusion_t is None:
                self.first_occlusion_t = float(t)
            for name in set(hidden.values()):
                self.occluders[name] = self.occluders.get(name, 0) + 1
        self._last_hidden = hidden
        if self.options.image_noise:
            noisy = img + self.rng.normal(0.0, self.options.image_noise, img.shape)
            img = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
        return img

    def _hidden(self, q, T_wc: pin.SE3, T_wp: pin.SE3) -> dict[int, str]:
        """Feature number (from 1) -> what hides it: the point or one of the samples of
        its checker quadrants that the detector reads (its X-corner, partly hidden)."""
        X = self.target.points @ T_wp.rotation.T + T_wp.translation
        samples = checker_samples(self.detector)  # (S, 3) in the patch frame
        n = len(X)
        pts = (self.target.points[:, None, :] + samples[None]).reshape(-1, 3)
        who = self.scene_camera.occluders(q, T_wc, np.vstack(
            [X, pts @ T_wp.rotation.T + T_wp.translation]))
        out = {}
        for i in range(n):
            names = [who[i]] + who[n + i * len(samples):n + (i + 1) * len(samples)]
            hit = next((w for w in names if w is not None), None)
            if hit is not None:
                out[i + 1] = hit
        return out

    def measured(self, uv: np.ndarray) -> np.ndarray:
        """The controller's pixels from the features found in a frame: undistorted
        through the lens (``cv2.undistortPoints`` in pixel units), if any."""
        if self.lens is None or not self.options.undistort:
            return uv
        return self.lens.undistort(uv, self.camera.A)

    def _expose(self, t: float, T_wc: pin.SE3, T_body: pin.SE3, p_true: np.ndarray):
        o = self.options
        if o.features == "exact":  # through the lens, and back if undistorted
            m = p_true.copy() if self.lens is None or o.undistort else \
                self.lens.distort(p_true, self.camera.A)
        else:
            frame = self.frame(t, T_wc, T_body)
            self.last_frame = frame
            self._flush()
            try:
                uv = self.tracker.track(frame) if self.tracker is not None \
                    else self.detector.detect(frame)
            except Exception as err:
                self._pending = (frame, None, t)  # the frame that lost them, in the video
                from armservo.vision.errors import FeatureLostError

                hidden = getattr(self, "_last_hidden", None)
                if hidden and isinstance(err, FeatureLostError):
                    what = ", ".join(f"{i} by {w}" for i, w in sorted(hidden.items()))
                    raise FeatureLostError(f"{err} (occluded at t = {t:.3f} s: feature "
                                           f"{what})") from err
                raise
            if self.video is not None:  # written once this tick's p_d is known
                self._pending = (frame, uv, t)
            m = self.measured(uv)
        if o.pixel_noise:
            m = m + self.rng.normal(scale=o.pixel_noise, size=m.shape)
        self.frames += 1
        err = np.linalg.norm(m - p_true, axis=1)
        self.sq += float(np.sum(err ** 2))
        self.n_px += err.size
        self.max_err = max(self.max_err, float(err.max()))
        return t, m, p_true.copy()

    def record(self, path) -> None:
        """Write every rendered frame, with the measured (green) and desired (red)
        features overlaid, to the video ``path`` (``camera.mp4``)."""
        if self.options.features != "exact":
            from armservo.vision.video import VideoWriter

            self.video = VideoWriter(path, fps=self.options.fps or 30.0)

    @property
    def desired(self) -> np.ndarray | None:
        """The controller's last desired pixels: set by the loop after each controller
        tick, it completes the video frame exposed at that tick (frame 0 included)."""
        return self._desired

    @desired.setter
    def desired(self, p_d: np.ndarray | None) -> None:
        self._desired = p_d
        self._flush()

    def _flush(self) -> None:
        """Write the pending frame with the desired pixels known now."""
        if self._pending is None:
            return
        frame, measured, t = self._pending
        self._pending = None
        if self.video is None:
            return
        from armservo.vision.video import overlay

        desired = self._desired  # drawn where the lens shows it
        if desired is not None and self.lens is not None:
            desired = self.lens.distort(desired, self.camera.A)
        self.video.write(overlay(frame, measured, desired, text=f"t = {t:.3f} s"))

    def close(self) -> None:
        """Finish the video, if any (the last frame with the last desired pixels), and
        rename it into place (:class:`~armservo.vision.video.VideoWriter`); free the 3-D
        renderer."""
        if self.scene_camera is not None:
            self.scene_camera.close()
        if self.video is not None:
            try:
                self._flush()
            finally:
                video, self.video = self.video, None
                video.close()
                # after a codec fallback, where it went; None when no frame was written
                self.video_path = video.path if video.count else None

    def __call__(self, t: float, T_wc: pin.SE3, T_body: pin.SE3, p_true: np.ndarray
                 ) -> tuple[np.ndarray, dict]:
        """The measurement the controller receives at ``t`` and the signals to log.

        Parameters
        ----------
        t : float
        T_wc, T_body : pinocchio.SE3
            True camera and controlled-frame poses now (they make the frame).
        p_true : numpy.ndarray
            The exact projection now.

        Raises
        ------
        FeatureLostError, FeaturesOutOfViewError
            The frame no longer yields the features.
        """
        if t + 1e-12 >= self.next_exposure:
            self.queue.append(self._expose(t, T_wc, T_body, p_true))
            # exposures at multiples of the period (the first tick at or after each)
            self.next_exposure = self.frames * self.period if self.period else \
                t + 0.5 * self.dt
        lat = self.options.latency
        while self.queue and (self.current is None or self.queue[0][0] + lat <= t + 1e-12):
            self.current = self.queue.popleft()
        t_exp, m, _ = self.current
        return m, {"p_true": p_true, "measurement_age": t - t_exp}

    def summary(self) -> dict:
        """``measurement_rms_px`` and ``measurement_max_px`` (measured against the exact
        projection at each exposure), ``frames``, and the options."""
        o = self.options
        occl = {} if self.scene_camera is None else {
            "occluded_frames": self.occluded_frames,
            "first_occlusion_t_s": self.first_occlusion_t,
            "occluders": dict(self.occluders)}
        return {"features": o.features, "camera_model": o.camera_model, **occl,
                **({"shadows": o.shadows} if self.scene_camera is not None else {}),
                "fps": o.fps, "latency_s": o.latency,
                "lens": None if self.lens is None else list(self.lens.coefficients),
                "undistort": bool(o.undistort and self.lens is not None),
                "pixel_noise_px": o.pixel_noise, "image_noise": o.image_noise,
                "frames": self.frames,
                "measurement_rms_px": math.sqrt(self.sq / self.n_px) if self.n_px else None,
                "measurement_max_px": self.max_err if self.frames else None,
                "detections": getattr(self.tracker, "detections", self.frames)
                if o.features != "exact" else 0}
