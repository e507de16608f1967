"""A camera that renders the whole scene in 3-D (MuJoCo offscreen), occlusions included.

:func:`armservo.vision.render.render` warps a flat patch into the frame: exact for the
plane, but nothing ever hides it. :class:`SceneCamera` builds one MuJoCo model of the
robot, the printed patch, the floor and lights (:mod:`armservo.vision.scene_model`), the
obstacles of an optional :class:`~armservo.robot.obstacles.Scene` and a camera on a
mocap body whose intrinsics are the :class:`PinholeCamera`'s; it renders grey frames
at any ``(q, T_world_camera, T_world_patch)``.

Intrinsics
----------
The MuJoCo camera gets ``sensor_size`` = its resolution in pixels, so its
``focal_length`` and ``principal_length`` are in pixels: ``(fx, fy)``, and the principal
point's offsets ``(w/2 - 1/2 - cx, h/2 - 1/2 - cy)``. OpenGL's pixel ``i`` spans
``[i, i + 1]`` of the ``w`` pixels across the frustum, OpenCV's ``[i - 1/2, i + 1/2]``:
hence the half pixels. (Both offsets count the same way in MuJoCo 4.2's rendered
frustum, measured: the renderer scene's camera has ``top = near (cy + 1/2) / fy``.)
:func:`mujoco_pixels` projects world points with the renderer's own OpenGL camera (pose
and frustum), which the tests compare with :meth:`PinholeCamera.project`. A
``supersample`` ``k`` renders a canvas camera ``u_k = k u + (k - 1) / 2`` and averages
``k x k`` blocks. MuJoCo cannot skew: a camera with ``A[0, 1] != 0`` is rendered
without skew on a wider view, then warped (an affine ``cv2.remap``), as a lens is (the
pinhole view of :meth:`Lens.ideal_view`, then its maps).

The MuJoCo camera looks along its ``-z`` with ``y`` up; the project's camera frame looks
along ``+z`` with ``y`` down: the MuJoCo camera's orientation is ``R diag(1, -1, -1)``.
"""

from __future__ import annotations

import math
import os
import sys
from typing import Any

# mujoco picks its OpenGL backend when first imported: EGL renders without a display
_GL_UNSET = "mujoco" in sys.modules and not os.environ.get("MUJOCO_GL")
os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from armservo.errors import (  # noqa: E402
    CameraParameterError,
    ConfigError,
    InvalidMeasurementError,
    InvalidRobotInputError,
)
from armservo.geometry.camera.pinhole import PinholeCamera  # noqa: E402
from armservo.robot.mjcf import _wxyz  # noqa: E402
from armservo.robot.model import Robot  # noqa: E402
from armservo.robot.obstacles import Scene  # noqa: E402
from armservo.vision.render import pose_matrix  # noqa: E402
from armservo.vision.scene_model import (  # noqa: E402
    BOARD_GEOM,
    PATCH_BODY,
    PATCH_GEOM,
    add_background,
    add_patch,
    robot_spec,
)
from armservo.vision.target import Target  # noqa: E402

__all__ = ["SceneCamera", "mujoco_pixels", "camera_quaternion"]

_CAMERA_BODY = "armservo_view_body"
_CAMERA = "armservo_view"
_FLIP = np.diag([1.0, -1.0, -1.0])  # project camera frame <-> MuJoCo camera frame


def camera_quaternion(R_world_camera: np.ndarray) -> np.ndarray:
    """MuJoCo ``(w, x, y, z)`` orientation of a camera whose project frame (``z``
    forward, ``y`` down) has rotation ``R_world_camera``: ``R diag(1, -1, -1)``."""
    return _wxyz(np.asarray(R_world_camera, float) @ _FLIP)


def mujoco_pixels(renderer: Any, X_world: np.ndarray) -> np.ndarray:
    """OpenCV pixels (centres at integers) of world points, by MuJoCo's own camera.

    From the OpenGL camera of the renderer's scene after ``update_scene`` (the mean of
    its two eyes, what ``mjr_render`` draws a mono view with: position, forward and up
    directions, and the frustum ``[center -+ width] x [bottom, top]`` at ``near``),
    mapped to the image's pixels: OpenGL's pixel ``i`` spans ``[i, i + 1]`` of the
    ``w`` pixels across the frustum, OpenCV's ``[i - 1/2, i + 1/2]``; rows from the top.

    Parameters
    ----------
    renderer : mujoco.Renderer
    X_world : numpy.ndarray, shape (N, 3)

    Returns
    -------
    numpy.ndarray, shape (N, 2)
    """
    import mujoco

    sc = renderer.scene
    c = mujoco.mjv_averageCamera(sc.camera[0], sc.camera[1])
    fwd, up = np.asarray(c.forward, float), np.asarray(c.up, float)
    right = np.cross(fwd, up)
    D = np.asarray(X_world, float).reshape(-1, 3) - np.asarray(c.pos, float)
    z = D @ fwd
    xn, yn = c.frustum_near * (D @ right) / z, c.frustum_near * (D @ up) / z
    left, width = c.frustum_center - c.frustum_width, 2.0 * c.frustum_width
    u = (xn - left) / width * renderer.width - 0.5
    v = (c.frustum_top - yn) / (c.frustum_top - c.frustum_bottom) * renderer.height - 0.5
    return np.column_stack([u, v])


def _view(camera: PinholeCamera):
    """The zero-skew pinhole view MuJoCo renders, and the maps to the camera's frame.

    Returns
    -------
    A_view : numpy.ndarray (3, 3), zero skew
    resolution : (int, int)
    maps : (map_u, map_v) float32 of the camera's frame, or None (no warp)
    """
    A = np.asarray(camera.A, float)
    w, h = camera.resolution
    if camera.lens is not None:
        A_p, res, mu, mv = camera.lens.ideal_view(A, (w, h))  # pixels of A_p (with skew)
        mu, mv = np.asarray(mu, np.float64), np.asarray(mv, np.float64)
    else:
        A_p, res, mu, mv = A.copy(), (int(w), int(h)), None, None
    s = float(A_p[0, 1])
    if s == 0.0:
        return A_p, (int(res[0]), int(res[1])), None if mu is None else (
            mu.astype(np.float32), mv.astype(np.float32))
    if mu is None:
        mu, mv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    # a pixel of A_p (with skew) in the zero-skew view: u0 = u - s (v - cy) / fy
    u0 = mu - s * (mv - A_p[1, 2]) / A_p[1, 1]
    pad = max(0, math.ceil(-float(u0.min()))) + 2
    W = max(int(res[0]), math.ceil(float(u0.max()))) + pad + 3
    A0 = A_p.copy()
    A0[0, 1] = 0.0
    A0[0, 2] += pad
    return A0, (W, int(res[1])), ((u0 + pad).astype(np.float32), mv.astype(np.float32))


class SceneCamera:
    """Frames of the robot, the printed patch and the obstacles, rendered by MuJoCo.

    Parameters
    ----------
    robot : Robot
    camera : PinholeCamera
        Its ``A`` (skew included), resolution and lens shape the frames.
    target : Target
        The printed patch (its texture and extent).
    scene : Scene, optional
        Its obstacles become world geoms named by obstacle name.
    shadows : bool
        Whether the light casts shadows (4-5 times slower).
    background_seed : int
        Seed of the floor's random-grey texture.
    floor_height : float or None
        Height of the floor plane in the world frame, m (None: no floor).
    samples : int
        Multisamples of the offscreen buffer (anti-aliasing of edges), 0-16.
    supersample : int
        Canvas pixels per frame pixel along each axis (1-4): the frame is the mean of
        ``k x k`` canvas pixels (``cv2.INTER_AREA``), which antialiases the print's
        texture too (MSAA does not); the canvas camera is ``u_k = k u + (k - 1) / 2``.
    mesh_cell : float
        Visual meshes are simplified by vertex clustering in cubes of this side, m (0:
        kept as loaded); the software renderer's cost grows with the triangles.

    Raises
    ------
    CameraParameterError
        A camera that is not a :class:`PinholeCamera`.
    ConfigError
        A robot that is not a :class:`Robot`, a target that is not a :class:`Target`,
        a bad option, or a model MuJoCo cannot build.

    Attributes
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
    visual_meshes : bool
        Whether the robot is drawn with its visual meshes (else its collision geometry).
    robot_geoms, obstacle_geoms : tuple of str
    view_A, view_resolution :
        The zero-skew pinhole view MuJoCo renders (the camera's own unless it has a lens
        or a skew).
    """

    def __init__(self, robot: Robot, camera: PinholeCamera, target: Target, *,
                 scene: Scene | None = None, shadows: bool = False,
                 background_seed: int = 7, floor_height: float | None = 0.0,
                 samples: int = 4, supersample: int = 2, mesh_cell: float = 0.003) -> None:
        if not isinstance(camera, PinholeCamera):
            raise CameraParameterError(f"SceneCamera: camera must be a PinholeCamera, got "
                                       f"{type(camera).__name__}")
        if not isinstance(robot, Robot):
            raise ConfigError(f"SceneCamera: robot must be a Robot, got {type(robot).__name__}")
        if not isinstance(target, Target):
            raise ConfigError(f"SceneCamera: target must be a Target, got "
                              f"{type(target).__name__}")
        if scene is not None and not isinstance(scene, Scene):
            raise ConfigError(f"SceneCamera: scene must be a Scene, got {type(scene).__name__}")
        if isinstance(samples, bool) or not isinstance(samples, int) or not 0 <= samples <= 16:
            raise ConfigError(f"SceneCamera: samples must be an integer in [0, 16], got "
                              f"{samples!r}")
        if isinstance(supersample, bool) or not isinstance(supersample, int) \
                or not 1 <= supersample <= 4:
            raise ConfigError(f"SceneCamera: supersample must be an integer in [1, 4], got "
                              f"{supersample!r}")
        self.supersample = int(supersample)
        if isinstance(mesh_cell, bool) or not isinstance(mesh_cell, int | float) \
                or not 0.0 <= mesh_cell <= 0.05:
            raise ConfigError(f"SceneCamera: mesh_cell must be a number in [0, 0.05] m, got "
                              f"{mesh_cell!r}")
        if floor_height is not None and not (isinstance(floor_height, int | float)
                                             and math.isfinite(floor_height)):
            raise ConfigError(f"SceneCamera: floor_height must be a finite number or None, "
                              f"got {floor_height!r}")
        import mujoco

        self._mj = mujoco
        self.robot, self.camera, self.target = robot, camera, target
        self.view_A, self.view_resolution, self._maps = _view(camera)
        self._renderer = None
        spec, self.visual_meshes, robot_geoms = robot_spec(robot, mujoco, float(mesh_cell))
        from armservo.robot.mjcf import _add_obstacle

        self.obstacle_geoms = tuple(_add_obstacle(spec, o)
                                    for o in (scene.obstacles if scene else ()))
        add_patch(spec, target, mujoco)
        add_background(spec, int(background_seed), floor_height, bool(shadows), mujoco)
        self._add_camera(spec, mujoco, samples)
        try:
            self.model = spec.compile()
        except Exception as exc:  # mujoco raises ValueError with its own message
            raise ConfigError(f"SceneCamera: MuJoCo cannot compile the scene: {exc}") from None
        from armservo.robot.joint_map import JointMap

        self.joint_map = JointMap(robot, self.model)
        self.data = mujoco.MjData(self.model)
        self.robot_geoms = tuple(robot_geoms)
        m = self.model
        self.cam_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, _CAMERA)
        self._patch_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, PATCH_BODY)
        self._patch_mocap = int(m.body_mocapid[self._patch_body])
        cam_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, _CAMERA_BODY)
        self._cam_mocap = int(m.body_mocapid[cam_body])
        # who each geom belongs to: the link (body) for the robot, else the geom's name
        robot_set = set(robot_geoms)
        self._owner = []
        for g in range(m.ngeom):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom_{g}"
            if name in robot_set or (int(m.geom_bodyid[g]) != 0 and name not in
                                     (PATCH_GEOM, BOARD_GEOM)):
                name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY,
                                         int(m.geom_bodyid[g])) or name
            self._owner.append(name)
        k = self.supersample
        wk, hk = k * self.view_resolution[0], k * self.view_resolution[1]
        self._renderer = self._make_renderer(mujoco, m, hk, wk)
        self._rgb = np.empty((hk, wk, 3), np.uint8)
        self._qpos = self.joint_map.qpos0.copy()

    @staticmethod
    def _make_renderer(mujoco, model, h: int, w: int):
        """A ``mujoco.Renderer``, refused (instead of aborting in GLFW) when mujoco was
        imported before ``MUJOCO_GL`` was set and there is no display."""
        if _GL_UNSET and not os.environ.get("DISPLAY"):
            raise ConfigError("SceneCamera: mujoco was imported before MUJOCO_GL was set, so "
                              "it renders through GLFW, which needs a display; set "
                              "MUJOCO_GL=egl (or import armservo.vision.scene_camera) "
                              "before importing mujoco")
        try:
            return mujoco.Renderer(model, h, w)
        except Exception as exc:  # no OpenGL context
            raise ConfigError(f"SceneCamera: cannot render offscreen: {exc}") from None

    def _add_camera(self, spec, mujoco, samples: int) -> None:
        """The camera on a mocap body, its intrinsics the view's (see the module doc)."""
        k = self.supersample  # the canvas: u_k = k u + (k - 1) / 2
        A = self.view_A * np.array([[k, k, k], [1, k, k], [1, 1, 1]], float)
        A[:2, 2] += (k - 1) / 2
        w, h = k * self.view_resolution[0], k * self.view_resolution[1]
        body = spec.worldbody.add_body(name=_CAMERA_BODY, mocap=True)
        cam = body.add_camera(name=_CAMERA)
        cam.resolution = [w, h]
        cam.sensor_size = [float(w), float(h)]  # length units = pixels
        cam.focal_length = [float(A[0, 0]), float(A[1, 1])]  # compiled to cam_intrinsic
        # the principal point's offsets (measured: MuJoCo 4.2's frustum takes both this way)
        cam.principal_length = [w / 2 - 0.5 - float(A[0, 2]), h / 2 - 0.5 - float(A[1, 2])]
        cam.ipd = 0.0  # one eye: no stereo offset of the rendered view
        g = spec.visual.global_
        g.offwidth, g.offheight = max(int(g.offwidth), w), max(int(g.offheight), h)
        spec.visual.quality.offsamples = samples
        spec.visual.quality.shadowsize = 4096
        spec.stat.extent = 2.0  # near and far planes: 2 cm and 100 m
        spec.visual.map.znear = 0.01
        spec.visual.map.zfar = 50.0

    # -- state ------------------------------------------------------------------------
    def _set_q(self, q) -> None:
        try:
            qa = np.asarray(q, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise InvalidRobotInputError(f"SceneCamera: q must be {self.robot.nq} numbers: "
                                         f"{exc}") from None
        if qa.shape != (self.robot.nq,) or not np.all(np.isfinite(qa)):
            raise InvalidRobotInputError(f"SceneCamera: q must be {self.robot.nq} finite "
                                         f"numbers, got shape {np.shape(q)}")
        self.data.qpos[:] = self.joint_map.qpos(qa, self._qpos)

    def _set_pose(self, mocap: int, T, what: str, camera: bool) -> np.ndarray:
        try:
            R, t = pose_matrix(T)
        except InvalidMeasurementError as exc:
            raise InvalidMeasurementError(f"SceneCamera: {what}: {exc}") from None
        self.data.mocap_pos[mocap] = t
        self.data.mocap_quat[mocap] = camera_quaternion(R) if camera else _wxyz(R)
        return t

    def _forward(self) -> None:
        self._mj.mj_kinematics(self.model, self.data)
        self._mj.mj_camlight(self.model, self.data)  # else the cameras sit at the origin

    def set_state(self, q, T_world_camera, T_world_patch=None) -> None:
        """Place the robot (Pinocchio ``q``), the camera and optionally the patch.

        Raises
        ------
        InvalidRobotInputError
            ``q`` is not nq finite numbers.
        InvalidMeasurementError
            A malformed pose (:func:`~armservo.vision.render.pose_matrix`).
        """
        self._set_q(q)
        self._set_pose(self._cam_mocap, T_world_camera, "T_world_camera", True)
        if T_world_patch is not None:
            self._set_pose(self._patch_mocap, T_world_patch, "T_world_patch", False)
        self._forward()

    # -- frames -----------------------------------------------------------------------
    def render(self, q, T_world_camera, T_world_patch) -> np.ndarray:
        """A grey frame of the scene.

        Parameters
        ----------
        q : array_like
            The robot's Pinocchio configuration, length nq.
        T_world_camera : pinocchio.SE3 or array_like (4, 4)
            Pose of the camera frame (``z`` forward, ``x`` right, ``y`` down).
        T_world_patch : pinocchio.SE3 or array_like (4, 4)
            Pose of the patch frame (the target's points at ``z = 0``).

        Returns
        -------
        numpy.ndarray, shape (h, w), uint8

        Raises
        ------
        InvalidRobotInputError, InvalidMeasurementError
            See :meth:`set_state`.
        RuntimeError
            After :meth:`close`.
        """
        if self._renderer is None:
            raise RuntimeError("SceneCamera: render after close")
        self.set_state(q, T_world_camera, T_world_patch)
        r = self._renderer
        r.update_scene(self.data, camera=self.cam_id)
        rgb = r.render(out=self._rgb)
        grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        if self.supersample > 1:  # k x k canvas pixels per view pixel: their mean
            grey = cv2.resize(grey, self.view_resolution, interpolation=cv2.INTER_AREA)
        if self._maps is not None:  # the lens and/or the skew
            grey = cv2.remap(grey, self._maps[0], self._maps[1], cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_REPLICATE)
        return grey

    def occluders(self, q, T_world_camera, points_world) -> list[str | None]:
        """What hides each point from the camera: None if nothing.

        Each point's segment from the camera centre is cast (``mujoco.mj_ray``) against
        every geom but the patch's own; the first one hit before the point names it: the
        robot's link (its body name, ``"forearm_link"``), the obstacle's name, or
        ``"floor"``.

        Parameters
        ----------
        q : array_like, length nq
        T_world_camera : pinocchio.SE3 or array_like (4, 4)
        points_world : array_like, shape (N, 3)

        Returns
        -------
        list of (str or None), length N

        Raises
        ------
        InvalidRobotInputError, InvalidMeasurementError
            Bad ``q``, pose or points.
        """
        P = np.asarray(points_world, dtype=float) if not isinstance(points_world, str) \
            else np.zeros(0)
        if P.ndim != 2 or P.shape[1] != 3 or not np.all(np.isfinite(P)):
            raise InvalidMeasurementError(f"SceneCamera: points_world must be (N, 3) finite "
                                          f"numbers, got shape {P.shape}")
        self._set_q(q)
        origin = self._set_pose(self._cam_mocap, T_world_camera, "T_world_camera", True)
        self._forward()
        gid = np.zeros(1, np.int32)
        out: list[str | None] = []
        for p in P:
            vec = p - origin
            x = self._mj.mj_ray(self.model, self.data, origin, vec, None, 1,
                                self._patch_body, gid)
            hit = x >= 0.0 and x < 1.0 - 1e-6 and gid[0] >= 0
            out.append(self._owner[int(gid[0])] if hit else None)
        return out

    def pixels(self, points_world) -> np.ndarray:
        """Pixels of world points by MuJoCo's camera as last rendered
        (:func:`mujoco_pixels`), in the rendered view (:attr:`view_A`: the camera's own
        pixels without a lens or skew): the canvas pixels ``u_k``, back to the view's
        ``(u_k - (k - 1) / 2) / k``."""
        if self._renderer is None:
            raise RuntimeError("SceneCamera: pixels after close")
        k = self.supersample
        return (mujoco_pixels(self._renderer, np.asarray(points_world, float)) - (k - 1) / 2) / k

    # -- resources --------------------------------------------------------------------
    def close(self) -> None:
        """Free the renderer (its OpenGL context); idempotent."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> SceneCamera:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown
            pass
