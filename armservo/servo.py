"""The servo with no simulator inside: pixels in, joint velocity commands out.

:class:`Servo` is what a user's own loop calls, on a real arm or on any plant: each
``step(q, pixels, t)`` runs the law (the compiled Section 3.3 law, Hu's camera-in-hand
tracking, the same as ``armservo run``; his Section 3.4 tracking with a fixed camera
and Chapter 5 tracking through a catadioptric camera; his Chapter 6 and 7 regulation
with a wrong or no calibration; or one of the baselines IBVS, PBVS and 2.5-D visual servoing that
``armservo compare`` sets beside it) on the measured pixels, then
the QP resolver
(joint position, velocity, acceleration and jerk limits) at the measured ``q``, and
returns a :class:`Command`. Every fault (features lost, a measurement rejected, a stale
measurement, a resolver failure, :meth:`Servo.stop`) turns the servo into a controlled
stop: the following commands bring every joint to rest within its acceleration and jerk
limits, with the reason in ``status``. ``step`` never returns NaN; a rejected sample
leaves the law's state as it was.

The loop runs on the robot's clock: ``t`` is the robot's time, read from the driver.
"""

from __future__ import annotations

import math

import numpy as np

from armservo.errors import (
    ArmservoError,
    ConfigError,
    DecompositionError,
    InvalidMeasurementError,
)
from armservo.robot.inputs import check_vector
from armservo.servo_command import Command
from armservo.servo_desired import (
    VIDEO_SUFFIXES,
    check_general_position,
    check_regulation,
    measured_pixels,
    read_desired,
    vanishing_count,
)
from armservo.servo_laws import LAWS, build_law, law_camera, law_gains, pbvs_target
from armservo.servo_options import check_timing, robot_time, unit_normal
from armservo.servo_setups import check_chain, hand_frame
from armservo.sim.servo_tick import servo_tick

__all__ = ["Command", "LAWS", "Servo", "VIDEO_SUFFIXES", "WATCHDOG_PERIODS"]

WATCHDOG_PERIODS = 5
"""Frame periods without a new measurement before the servo stops (the watchdog)."""


class Servo:
    """Hu's tracking law (Section 3.3 camera in hand, Section 3.4 camera to hand, Chapter
    4's daisy chain with a moving camera, or Chapter 5 through a catadioptric camera),
    his Chapter 6 or 7 regulation, or a baseline, and the QP resolver, for a user's loop.

    Parameters
    ----------
    robot : str, pathlib.Path or Robot
        A shipped robot name, a robot TOML file, or a loaded :class:`~armservo.robot.Robot`;
        its camera frame is the controlled frame (Section 3.4: the patch's, ``hand``;
        Chapter 4: the patch's, ``chain``).
    desired : array_like or str or pathlib.Path
        The desired image: ``(N, 2)`` pixels of the N features (regulation), or
        ``(K, N, 2)`` with ``times`` (a recorded desired image sequence, tracked), a
        ``.npz`` file with ``images`` (and ``times``), or a video file or folder of PNG
        frames (its frames at the file's rate from t = 0, measured by ``detector``).
        Chapter 4: the images of pi recorded by the reference camera I_R.
    times : array_like, optional
        ``(K,)`` increasing sample times of a desired sequence, s (robot time).
    reference : array_like, optional
        ``(N, 2)`` pixels of the reference image ``p*`` the law's homographies are taken
        against (any view of the target); default the last desired image. Chapter 4
        (required): ``p_r*``, the stationary patch pi* seen by I_R.
    normal : array_like, optional
        The target plane's unit normal ``n*`` in the reference camera frame (Section 3.3
        takes it as known). Default: estimated from the first measurement, the desired
        images and ``views`` (at least two views with translation).
    views : sequence of array_like
        Other ``(N, 2)`` views of the target (e.g. recorded while teaching), for that
        estimate.
    law : str
        ``"hu"`` (Section 3.3, (3-19), (3-21), (3-22)); ``"camera-to-hand"`` (Section
        3.4, a fixed camera, with ``hand``); ``"daisy-chain"`` (Chapter 4, a moving
        camera, with ``chain``); ``"catadioptric"`` (Chapter 5,
        (5-35), (5-37), (5-38): the same tracking through a central catadioptric
        camera); ``"calibration-error"``
        (Chapter 6, (6-33), (6-36): ``camera`` is the best-guess ``A_hat``) or
        ``"uncalibrated"`` (Chapter 7, (7-25), (7-35), (7-36): ``camera`` is only the
        nominal ``A`` its bounds and initial estimates come from), both regulating to
        one desired image with ``vanishing_points``; or a baseline on the same signals
        (:mod:`armservo.scenarios.baselines`): ``"ibvs"`` and ``"2.5d"`` with the fixed
        depth prior ``z_star_hat0``, ``"pbvs"`` with the known ``target``.
    chain : DaisyChain, optional
        ``law="daisy-chain"`` (Chapter 4, (4-52), (4-54), (4-55)): the servo's camera I
        moves on its own path and films pi on the hand, then pi*; a
        :class:`~armservo.servo_setups.DaisyChain` names pi's robot frame (the one
        controlled), the reference camera I_R, the a-priori ``R_r*`` and the patches'
        shape. ``step`` takes ``2N`` rows: pi, then pi*.
    hand : FixedCamera, optional
        ``law="camera-to-hand"`` (Section 3.4, (3-37)-(3-40)): the camera is fixed and
        watches a patch on the hand; a :class:`~armservo.servo_setups.FixedCamera` names the
        patch's robot frame (the one controlled), the a-priori orientation ``R*`` of the
        reference patch frame relative to the camera, and the estimate ``s_hat0``.
    vanishing_points : int
        M, the last rows of the desired image and of every measurement that are
        vanishing points (Chapters 6 and 7 need M >= 4; the other laws none). They are
        pinhole pixels (found on undistorted lines), may lie outside the image and are
        not undistorted.
    target : array_like, optional
        ``(N, 3)`` positions of the features on the target plane, m, in any frame (PBVS
        needs the patch; its pose is measured against them).
    camera : array_like or camera, optional
        The intrinsic matrix ``A`` (3x3), or a camera: a
        :class:`~armservo.geometry.camera.PinholeCamera` or, for ``law="catadioptric"``,
        a :class:`~armservo.geometry.catadioptric.CatadioptricCamera`. Default the robot
        config's camera (pinhole or catadioptric).
    resolution : (int, int), optional
        Image width and height, px; default the robot config's. A feature outside the
        image is lost (a controlled stop).
    distortion : sequence of float, optional
        The lens, OpenCV's ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``; default the robot
        config's ``distortion`` when ``camera`` is None, else none.
    undistort : bool
        Undo the lens on every pixel the servo is handed (the desired images, ``step``'s
        pixels and the features found in its frames) before the law, which assumes a
        pinhole. False: they are already undistorted.
    detector : CornerDetector, optional
        Measures the features in a frame (``step`` given an image, a desired video); any
        object with ``detect(frame) -> (N, 2)`` pixels.
    dt : float
        Control period, s (the resolver's step).
    gains : TrackingGains, CalibrationErrorGains or dict, optional
        Hu's law: a :class:`~armservo.control.base.TrackingGains`, default those of
        ``armservo run arm-regulation``. Chapter 6: a
        :class:`~armservo.control.calibration_error.CalibrationErrorGains`, Chapter 7 a
        dict over :data:`~armservo.servo_laws.ARM_CH7_GAINS` (defaults: those of
        ``arm-calibration-error`` and ``arm-uncalibrated``). A baseline: a dict over its defaults
        (:data:`~armservo.scenarios.baselines.GAINS`), e.g. ``{"lam": 1.5}``
        (IBVS, PBVS), ``{"lam_v": 1.5, "lam_w": 1.5}`` (2.5-D), ``interaction``
        (IBVS) or ``translation`` (PBVS).
    z_star_hat0 : float, optional
        Initial estimate of the feature's depth ``z*``, m (the baselines' fixed one;
        Chapter 7's ``phi_hat(0)`` is the parameters (7-34) of ``camera`` and it);
        default 0.3. Chapter 4's is that of pi* in I_R, by default from ``p_r*`` and the
        patches' shape.
    dynamics_limits : bool
        Bound every command by the robot's joint acceleration and jerk limits (default).
    resolver : str, optional
        The resolver's backend, ``"pinocchio"`` or ``"mink"``; default the robot config's
        (as ``armservo run --resolver``).
    secondary : str, optional
        The null-space objective on arms with more than 6 joints, ``"posture"``,
        ``"margin"`` or ``"none"``; default the robot config's (as ``armservo run
        --secondary``: the same resolver, so the same commands).
    frame_period : float, optional
        The camera's frame period, s; default ``dt`` (a measurement every tick).
    watchdog_periods : int
        Frame periods without a new measurement (``pixels=None``) before a controlled stop.

    Making a Servo compiles its law's kernels, or loads them from the disk cache (the
    first time, tens of seconds), so that no step on the robot's clock waits for one.

    Raises
    ------
    ConfigError
        An unknown law, a bad option or robot config.
    InvalidMeasurementError
        Malformed desired pixels or times.
    """

    def __init__(self, robot, desired, *, times=None, reference=None, normal=None,
                 views=(), law: str = "hu", target=None, vanishing_points: int = 0, hand=None,
                 chain=None, camera=None, resolution=None, distortion=None,
                 undistort: bool = True, detector=None,
                 dt: float = 1e-3, gains=None, z_star_hat0: float | None = None,
                 dynamics_limits: bool = True, resolver: str | None = None,
                 secondary: str | None = None, frame_period: float | None = None,
                 watchdog_periods: int = WATCHDOG_PERIODS):
        from armservo.robot import Robot, load_robot
        from armservo.robot.backends import make_resolver

        self.gains = law_gains(law, gains)  # ConfigError: an unknown law, bad gains
        self.law_name = law
        timing = check_timing(dt, frame_period, watchdog_periods)  # ConfigError if bad
        self.robot = robot if isinstance(robot, Robot) else load_robot(robot)
        self.robot.require_full_twist()
        self.dt, self.frame_period, self.watchdog_periods = timing
        # ConfigError, CameraParameterError if bad
        self.camera = law_camera(law, self.robot.config.camera, camera, resolution, distortion)
        self.A = self.camera.A
        self.undistort = bool(undistort)
        self.lens = getattr(self.camera, "lens", None) if undistort else None
        self.chain = chain
        self._views_per_row = 2 if law == "daisy-chain" else 1  # Chapter 4: pi, then pi*
        if detector is not None and not callable(getattr(detector, "detect", None)):
            raise ConfigError(f"detector must have detect(frame), got {detector!r}")
        self.detector = detector
        M = vanishing_count(law, vanishing_points)
        times, images = read_desired(desired, times, detector, M)
        self.n_vanishing = M
        if M:
            check_regulation(law, len(images), reference, normal, views)
        if law == "daisy-chain":
            check_chain(chain, reference, normal, views, images.shape[1])
        self.times, self.images = times, np.array([self._desired_pinhole(p) for p in images])
        p_star = self.images[-1] if reference is None else \
            self._desired_pinhole(read_desired(reference, None, name="reference")[1][0])
        if p_star.shape != self.images.shape[1:]:
            raise InvalidMeasurementError(f"reference must be {self.images.shape[1:]} pixels,"
                                          f" got {p_star.shape}")
        self.p_star = p_star
        self.views = [read_desired(v, None, name=f"views[{i}]")[1][0]
                      for i, v in enumerate(views)]
        if law != "catadioptric":  # a pinhole's images: no 3 features collinear
            n = self.images.shape[1] - M
            check_general_position(self.images, n)
            if reference is not None:
                check_general_position(p_star[None], n, "reference")
            for i, v in enumerate(self.views):
                check_general_position(v[None], n, f"views[{i}]")
        self.normal = None
        if normal is not None:
            self.normal = unit_normal(normal)
        elif len(self.images) + len(self.views) < 2 and law not in ("pbvs", "daisy-chain") \
                and not M:
            raise ConfigError("regulation to one desired image needs the target plane's "
                              "normal n* (normal=) or other views of the target (views=)")
        self.z_star_hat0 = 0.3 if z_star_hat0 is None and law != "daisy-chain" else \
            None if z_star_hat0 is None else float(z_star_hat0)
        self.target = pbvs_target(law, target, self.n_features)
        self.hand = hand
        frame = hand_frame(law, hand, self.robot, chain)  # ConfigError, UnknownFrameError
        # armservo run's resolver: the config's backend and null-space objective
        self.resolver = make_resolver(self.robot, frame, self.dt, backend=resolver,
                                      secondary=secondary,
                                      dynamics_limits=bool(dynamics_limits))
        self._load_kernels()  # no compile on the robot's clock, at the first step
        self.law = None  # built from the first measurement (the normal n* needs it)
        self._p = None  # the last measurement
        self._t_meas = -math.inf  # the robot time of the last new measurement
        self._t_prev: float | None = None
        self._stop_reason: str | None = None
        self.stops: list[dict] = []

    @property
    def n_features(self) -> int:
        """Feature points in each image (the vanishing points follow them)."""
        return self.images.shape[1] - self.n_vanishing

    @property
    def n_rows(self) -> int:
        """Rows of a measurement: the features (Chapter 4: pi's, then pi*'s), then the
        vanishing points."""
        return self._views_per_row * self.n_features + self.n_vanishing

    @property
    def stopping(self) -> bool:
        """Whether a controlled stop is under way (or done)."""
        return self._stop_reason is not None

    def step(self, q: np.ndarray, pixels: np.ndarray | None, t: float) -> Command:
        """One tick: the law on ``pixels`` (``None``: no new frame, the last one held up
        to the watchdog's limit), the resolver at ``q``.

        Parameters
        ----------
        q : numpy.ndarray
            Measured configuration, length nq.
        pixels : array_like or None
            ``(N + M, 2)`` measured pixels of the features, in the desired image's order,
            then of the M ``vanishing_points`` (Chapter 4: ``(2N, 2)``, pi then pi*), or
            a ``uint8`` frame (measured by the ``detector``; M = 0).
        t : float
            Robot time, s (from the driver: never wall time).

        Returns
        -------
        Command
            While a stop is under way, the stop's command (the law is not run).

        Raises
        ------
        InvalidRobotInputError
            ``q`` not nq finite numbers, or ``t`` not finite or going back (nothing
            changes: the servo's state is as before).
        """
        q, t = check_vector(q, self.robot.nq, "q"), robot_time(t, self._t_prev)
        if self.stopping:
            return self._stop_tick(q, t)
        if pixels is not None:
            try:
                return self._servo(q, pixels, t, new=True)
            except ArmservoError as err:  # features lost, rejected, a resolver failure
                return self._begin_stop(q, t, f"{type(err).__name__}: {err}")
        if self._p is None or t - self._t_meas > self.watchdog_periods * self.frame_period:
            waited = "no measurement yet" if self._p is None else (
                f"no new measurement for {t - self._t_meas:.3g} s (the watchdog's "
                f"{self.watchdog_periods} frame periods)")
            return self._begin_stop(q, t, f"StaleMeasurement: {waited}")
        try:  # the held measurement
            return self._servo(q, self._p, t, new=False)
        except ArmservoError as err:
            return self._begin_stop(q, t, f"{type(err).__name__}: {err}")

    def stop(self, q: np.ndarray, t: float, reason: str = "stop requested") -> Command:
        """Begin a controlled stop (a signal, the user's own fault) and return its first
        command; the next :meth:`step` calls continue it until ``Command.stopped``.

        Raises
        ------
        InvalidRobotInputError
            As :meth:`step` (nothing changes).
        """
        q, t = check_vector(q, self.robot.nq, "q"), robot_time(t, self._t_prev)
        if self.stopping:
            return self._stop_tick(q, t)
        return self._begin_stop(q, t, reason)

    def halt(self, driver, reason: str = "stop requested", max_time: float = 10.0
             ) -> Command:
        """Bring ``driver`` to rest: this servo's controlled stop, tick by tick on the
        driver's clock, then ``driver.stop()``. For a loop's ``except``/``finally``.

        Parameters
        ----------
        driver : Driver
            The plant the commands went to.
        reason : str
            Why (in ``status`` and :attr:`stops`), if no stop is under way yet.
        max_time : float
            Robot time, s, after which ``driver.stop()`` is called regardless.

        Returns
        -------
        Command
            The last command sent (``stopped`` unless ``max_time`` ran out).
        """
        try:
            t, q, _ = driver.read_state()
            cmd = self.stop(q, t, reason)
            t_end = t + float(max_time)
            while not cmd.stopped and t < t_end:
                driver.command(cmd.qd)
                t, q, _ = driver.read_state()
                cmd = self.step(q, None, t)
        finally:
            driver.stop()
        return cmd

    # --- internals -------------------------------------------------------------------------
    def _pinhole(self, p: np.ndarray) -> np.ndarray:
        """Pixels of the camera as the pinhole sees them: the features undistorted through
        the lens (the vanishing points are already the pinhole's)."""
        if self.lens is None:
            return p
        n = p.shape[0] - self.n_vanishing
        return np.concatenate((self.lens.undistort(p[:n], self.A), p[n:]))

    def _desired_pinhole(self, p: np.ndarray) -> np.ndarray:
        """A desired (or reference) image as the pinhole sees it: Chapter 4's come from
        I_R, through its own lens."""
        if self.chain is None:
            return self._pinhole(p)
        lens = self.chain.lens if self.undistort else None
        return p if lens is None else lens.undistort(p, self.chain.A2)

    def _load_kernels(self) -> None:
        """Compile, or load from the disk cache, the kernels of the law and of the stop
        before the first step: a first compile takes seconds, which a robot's clock does
        not wait for. The law built for it (with a stand-in normal) is dropped."""
        from armservo._jit import preload
        from armservo.robot.qp_kernels import ramp_in, stop_command

        res = self.resolver
        preload(ramp_in, res.P)
        preload(stop_command, np.zeros(self.robot.nq), res.wd, res.P, np.zeros(self.robot.nv))
        p = np.ascontiguousarray(np.resize(self.images[0], (self.n_rows, 2)), dtype=float)
        try:
            law = build_law(self.law_name, self.A, self.p_star, self.times, self.images, p,
                            views=self.views, gains=self.gains, z_star_hat0=self.z_star_hat0,
                            normal=np.array([0.0, 0.0, 1.0]) if self.normal is None
                            else self.normal, target=self.target,
                            n_features=self.n_features, resolution=self.camera.resolution,
                            camera=self.camera, hand=self.hand, chain=self.chain)
        except ArmservoError:  # the first step says why
            return
        if hasattr(law, "kernel") and hasattr(law, "kernel_args"):
            preload(law.kernel, p, 0.0, self.dt, *law.kernel_args)

    def _build_law(self, p: np.ndarray):
        """The law, from the first measurement ``p`` (one more view of the target)."""
        try:
            return build_law(self.law_name, self.A, self.p_star, self.times, self.images,
                             p, views=self.views, normal=self.normal, gains=self.gains,
                             z_star_hat0=self.z_star_hat0, target=self.target,
                             n_features=self.n_features, resolution=self.camera.resolution,
                             camera=self.camera, hand=self.hand, chain=self.chain)
        except DecompositionError as err:
            if self.normal is not None or "normal prior" not in str(err):
                raise
            raise DecompositionError(f"{err}: the Servo's normal= n* (armservo servo "
                                     f"--normal NX,NY,NZ) or views=") from None

    def _servo(self, q: np.ndarray, pixels, t: float, new: bool) -> Command:
        p = measured_pixels(pixels, self.n_rows, self.detector)
        self.camera.check_in_image(p[:self.n_rows - self.n_vanishing])  # lost: out of view
        p = self._pinhole(p)
        if self.law is None:  # built from the first measurement (a view for n*)
            self.law = self._build_law(p)
        step = self._hold(t)
        # rejected: raises, the law's state unchanged
        out, res = servo_tick(self.law, self.resolver, q, p, t, step)
        if new:
            self._p, self._t_meas = p, t
        self._t_prev = t
        n = self.n_features
        err = float(np.max(np.linalg.norm(p[:n] - out.p_d[:n], axis=1)))
        return Command(res.qd.copy(), "servoing", np.array(out.twist), np.array(out.e),
                       np.array(out.q_tilde), err, t, np.array(out.p_d[:self.n_features]))

    def _begin_stop(self, q: np.ndarray, t: float, reason: str) -> Command:
        self._stop_reason = reason
        self.stops.append({"reason": reason, "t": t, "at_rest_t": None})
        return self._stop_tick(q, t)

    def _hold(self, t: float) -> float:
        """The robot time since the last command (``dt`` at the first): the law's step,
        and the time the resolver's acceleration and jerk limits count over (a late tick:
        the robot held the last command longer)."""
        h = self.dt if self._t_prev is None or t <= self._t_prev else t - self._t_prev
        self.resolver.hold = h
        return h

    def _stop_tick(self, q: np.ndarray, t: float) -> Command:
        self._hold(t)
        qd = self.resolver.stop_step(q)
        self._t_prev = t
        if not qd.any():
            if self.stops[-1]["at_rest_t"] is None:
                self.stops[-1]["at_rest_t"] = t
            return Command(qd, f"stopped: {self._stop_reason}", t=t)
        return Command(qd, f"stopping: {self._stop_reason}", t=t)
