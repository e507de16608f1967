"""Connects a built scenario to the Meshcat scene: live redraws and the replay export."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from armservo.viewer import ServoScene

__all__ = ["ViewerSession"]

_CAMERA_COLOR = 0xD62728
_DESIRED_COLOR = 0x2CA02C
_REFERENCE_COLOR = 0x7F7F7F
IMAGE_RATE_HZ = 4.0  # the live camera image in the frustum


class ViewerSession:
    """Draws a scenario: the arm (if any), the target, the camera(s), the desired and the
    reference poses, and the paths.

    Parameters
    ----------
    built : BuiltScenario
    live : bool
        Serve a live viewer on 127.0.0.1 (its address is :attr:`url`).
    server : tuple, optional
        A loopback server started beforehand (see :class:`~armservo.viewer.ServoScene`).
    """

    def __init__(self, built, live: bool, server: tuple | None = None):
        sc = built.scene
        self.robot = sc.robot
        if sc.robot is not None:
            model, vmodel = sc.robot.model, sc.robot.visual_model
        else:  # free-flying: an empty kinematic tree
            model, vmodel = pin.Model(), pin.GeometryModel()
        self.scene = ServoScene(model, vmodel, live=live, server=server)
        self.url = self.scene.url
        cam = sc.camera
        self.patch = sc.controlled == "patch"
        T_target = sc.target_pose
        if self.patch:  # the patch's own points s_i ride on the controlled frame
            pts = sc.body_points
            world_pts = pts @ T_target.rotation.T + T_target.translation
            dist = float(np.linalg.norm(sc.fixed_camera_pose.translation - world_pts.mean(0)))
        else:
            pts = world_pts = sc.world_points
            dist = float(np.linalg.norm(sc.reference_pose.translation - pts.mean(axis=0)))
        depth = min(0.15, 0.25 * dist) if sc.robot is not None else 0.12 * dist
        size = max(0.005, 0.04 * np.ptp(world_pts, axis=0).max())
        self.scene.add_target("target", world_pts, pose=T_target, point_radius=size)
        self.scene.add_camera("camera", cam.A, cam.resolution, _CAMERA_COLOR, depth=depth)
        for obstacle in getattr(sc, "obstacles", ()):
            self.scene.add_obstacle(obstacle)
        self.sphere = getattr(cam, "model", "pinhole") == "catadioptric"
        if self.sphere:  # the unit viewing sphere of the mirror model, at the camera
            self.scene.add_sphere_camera("viewing_sphere", radius=0.5 * depth)
        self._dtimes = np.asarray(sc.desired_times)
        self._dposes = [pin.XYZQUATToSE3(v) for v in sc.desired_poses]
        if self.patch:
            self.scene.update(None, {"camera": sc.fixed_camera_pose})
            if sc.teaching_camera is not None:  # Chapter 4's fixed reference camera I_R
                ref_cam, ref_pose = sc.teaching_camera
                self.scene.add_camera("reference_camera", ref_cam.A, ref_cam.resolution,
                                      _REFERENCE_COLOR, depth=depth)
                self.scene.update(None, {"reference_camera": ref_pose})
            if sc.world_points is not None:  # Chapter 4's reference patch pi*
                self.scene.add_target("static", sc.world_points, color=_REFERENCE_COLOR,
                                      point_radius=0.8 * size)
            T0 = self._dposes[0]
            self.scene.add_target("desired", pts @ T0.rotation.T + T0.translation, pose=T0,
                                  color=_DESIRED_COLOR, opacity=0.2, point_radius=0.6 * size)
            Tr = sc.reference_pose
            self.scene.add_target("reference", pts @ Tr.rotation.T + Tr.translation, pose=Tr,
                                  color=_REFERENCE_COLOR, opacity=0.15, point_radius=0.5 * size)
            centre = world_pts.mean(axis=0)
        else:
            self.scene.add_frame_marker("desired", _DESIRED_COLOR, size=depth, A=cam.A,
                                        resolution=cam.resolution)
            self.scene.add_frame_marker("reference", _REFERENCE_COLOR, size=depth, A=cam.A,
                                        resolution=cam.resolution, pose=sc.reference_pose)
            centre = np.mean([T.translation for T in [*self._dposes, sc.reference_pose]],
                             axis=0)
        if len(self._dposes) > 1:
            self.scene.set_path("desired", np.array([T.translation for T in self._dposes]),
                                color=_DESIRED_COLOR)
        if sc.robot is None:
            self.scene.set_view(centre * 1.8 + np.array([0.0, 0.0, 1.0]))
        self._next_t = 0.0
        self._period = 1.0 / self.scene.replay_rate_hz
        # with rendered frames: the camera's current image in its frustum, at a few Hz
        self.sensor = getattr(built, "sensor", None)
        self._cam = (cam.A, 0.8 * depth)
        self._next_image = 0.0

    def _poses(self, t: float, plant) -> dict[str, pin.SE3]:
        k = int(np.clip(np.searchsorted(self._dtimes, t), 0, len(self._dposes) - 1))
        poses = {"camera": plant.camera_pose(), "desired": self._dposes[k]}
        if self.patch:
            poses["target"] = plant.body_pose()
        if self.sphere:
            poses["viewing_sphere"] = poses["camera"]
        return poses

    def on_tick(self, t: float, plant) -> None:
        """Record a replay frame (and redraw live) at the replay rate."""
        if t + 1e-12 < self._next_t:
            return
        self._next_t = t + self._period
        poses = self._poses(t, plant)
        self.scene.record(t, plant.q, poses)
        if self.scene.live:
            self.scene.update(plant.q, poses)
            self.show_camera_image(t)  # live only: the replay keeps poses, not images

    def show_camera_image(self, t: float) -> None:
        """The sensor's last rendered frame on the image plane (``IMAGE_RATE_HZ``)."""
        frame = getattr(self.sensor, "last_frame", None)
        if frame is None or t + 1e-12 < self._next_image:
            return
        self._next_image = t + 1.0 / IMAGE_RATE_HZ
        self.scene.set_camera_image("camera", frame, *self._cam)

    def export(self, path: Path, log) -> Path:
        """Write the self-contained replay HTML with the controlled frame's path, and the
        camera's rendered frames beside the scene (``camera.mp4``, if written)."""
        xyz = log["body_pose" if self.patch else "camera_pose"][:, :3]
        paths = {"camera": xyz[:: max(1, len(xyz) // 2000)]} if len(xyz) > 1 else {}
        video = getattr(self.sensor, "video_path", None)  # the rendered frames, if any
        video = video if video is not None and Path(video).suffix == ".mp4" \
            and Path(video).is_file() else None
        return self.scene.export_replay(path, paths, camera_video=video)

    def show_recording(self) -> None:
        """After a live run: the final state, with the recorded animation attached."""
        if self.scene.live:
            self.scene.show_recording()

    def close(self) -> None:
        """Stop the viewer's server."""
        self.scene.close()
