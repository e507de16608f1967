"""Connects a built scenario to the Meshcat scene: live redraws and the replay export."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from armservo.viewer.meshcat_scene import ServoScene

__all__ = ["ViewerSession"]

_CAMERA_COLOR = 0xD62728
_DESIRED_COLOR = 0x2CA02C
_REFERENCE_COLOR = 0x7F7F7F


def _pose_from_vec(v: np.ndarray) -> pin.SE3:
    return pin.XYZQUATToSE3(np.asarray(v, dtype=float))


class ViewerSession:
    """Draws a scenario: the arm (if any), the target, the camera, the desired pose, paths.

    Parameters
    ----------
    built : BuiltScenario
    live : bool
        Serve a live viewer on 127.0.0.1 (its address is :attr:`url`).
    """

    def __init__(self, built, live: bool):
        robot = built.scene.get("robot")
        if robot is not None:
            model, vmodel = robot.model, robot.visual_model
        else:  # a free-flying camera: an empty kinematic tree
            model, vmodel = pin.Model(), pin.GeometryModel()
        self.built = built
        self.robot = robot
        self.scene = ServoScene(model, vmodel, live=live)
        self.url = self.scene.url
        cam = built.camera
        pts = built.points_world
        sc = built.scene
        self.moving_target = bool(sc.get("moving_target", False))
        T_target = sc.get("target_pose", pin.SE3.Identity())
        ref = sc.get("reference_camera_pose")
        if self.moving_target:  # the patch's own points s_i (eye-to-hand, Chapter 4)
            pts = np.asarray(sc.get("patch_points", pts))
            cam_T = sc.get("fixed_camera_pose", pin.SE3.Identity())
            world_pts = np.array([T_target.act(x) for x in pts])
            dist = float(np.linalg.norm(cam_T.translation - world_pts.mean(axis=0)))
        else:
            world_pts = pts
            dist = float(np.linalg.norm(ref.translation - pts.mean(axis=0))) if ref else 1.0
        depth = min(0.15, 0.25 * dist) if robot is not None else 0.12 * dist
        size = max(0.005, 0.04 * np.ptp(world_pts, axis=0).max())
        self.scene.add_target("target", world_pts, pose=T_target, point_radius=size)
        self.scene.add_camera("camera", cam.A, cam.resolution, _CAMERA_COLOR, depth=depth)
        self.sphere = sc.get("camera_model") == "catadioptric"
        if self.sphere:  # the unit viewing sphere of the mirror model, at the camera
            self.scene.add_sphere_camera("viewing_sphere", radius=0.5 * depth)
        self._dtimes = np.asarray(sc.get("desired_times", [0.0]))
        if self.moving_target:
            self.scene.update(None, {"camera": cam_T})
            if ref is not None:  # a second camera (Chapter 4's fixed reference camera I_R)
                ref_cam = sc.get("reference_camera", cam)
                self.scene.add_camera("reference_camera", ref_cam.A, ref_cam.resolution,
                                      _REFERENCE_COLOR, depth=depth)
                self.scene.update(None, {"reference_camera": ref})
            ghost = sc.get("desired_target_poses")
            self._dposes = [_pose_from_vec(v) for v in ghost] if ghost is not None else []
            T0 = self._dposes[0] if self._dposes else T_target
            self.scene.add_target("desired", np.array([T0.act(x) for x in pts]), pose=T0,
                                  color=_DESIRED_COLOR, opacity=0.2, point_radius=0.6 * size)
            if "reference_target_pose" in sc:
                Tr = sc["reference_target_pose"]
                self.scene.add_target("reference", np.array([Tr.act(x) for x in pts]), pose=Tr,
                                      color=_REFERENCE_COLOR, opacity=0.15,
                                      point_radius=0.5 * size)
            centre = world_pts.mean(axis=0)
        else:
            self.scene.add_frame_marker("desired", _DESIRED_COLOR, size=depth, A=cam.A,
                                        resolution=cam.resolution)
            if ref is not None:
                self.scene.add_frame_marker("reference", _REFERENCE_COLOR, size=depth, A=cam.A,
                                            resolution=cam.resolution, pose=ref)
            dposes = sc.get("desired_camera_poses")
            self._dposes = [_pose_from_vec(v) for v in dposes] if dposes is not None else []
            centre = np.mean([T.translation for T in [*self._dposes, ref] if T is not None],
                             axis=0)
        if len(self._dposes) > 1:
            self.scene.set_path("desired", np.array([T.translation for T in self._dposes]),
                                color=_DESIRED_COLOR)
        if robot is None:
            self.scene.set_view(centre * 1.8 + np.array([0.0, 0.0, 1.0]))
        self._next_t = 0.0
        self._period = 1.0 / self.scene.replay_rate_hz

    def _poses(self, t: float, plant) -> dict[str, pin.SE3]:
        k = int(np.clip(np.searchsorted(self._dtimes, t), 0, max(len(self._dposes) - 1, 0)))
        if self.moving_target:  # the patch moves; the camera may move too (Chapter 4)
            poses = {"target": plant.patch_pose(), "camera": plant.camera_pose()}
            if self._dposes:
                poses["desired"] = self._dposes[k]
            return poses
        poses = {"camera": plant.camera_pose()}
        if self.sphere:
            poses["viewing_sphere"] = poses["camera"]
        if self._dposes:
            poses["desired"] = self._dposes[k]
        return poses

    def _q(self, plant) -> np.ndarray:
        return plant.q if hasattr(plant, "q") else np.zeros(0)

    def on_tick(self, t: float, plant) -> None:
        """Record a replay frame (and redraw live) at the replay rate."""
        if t + 1e-12 < self._next_t:
            return
        self._next_t = t + self._period
        poses = self._poses(t, plant)
        q = self._q(plant)
        self.scene.record(t, q, poses)
        if self.scene.live:
            self.scene.update(q, poses)

    def export(self, path: Path, log) -> Path:
        """Write the self-contained replay HTML with the camera's path."""
        if self.moving_target:
            xyz = log["patch_pose"][:-1, :3]
        else:
            xyz = log["camera_pose"][:, :3]
        paths = {"camera": xyz[:: max(1, len(xyz) // 2000)]} if len(xyz) > 1 else {}
        return self.scene.export_replay(path, paths)

    def close(self) -> None:
        """Stop the viewer's server."""
        self.scene.close()
