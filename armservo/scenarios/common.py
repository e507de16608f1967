"""Pieces shared by scenarios: recording desired images and building the Ch. 3 servo."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from armservo.control.desired import DesiredImageTrajectory
from armservo.control.quaternion_tracking import CameraInHandTracker, TrackingGains
from armservo.geometry.homography import EuclideanReconstructor, estimate_reference_normal
from armservo.geometry.rotations import error_quaternion, quaternion_from_rotation
from armservo.sim.scene import points_in_frame

__all__ = ["camera_pose_from_printed", "integrate_body_path", "record_images", "build_tracker",
           "ch3_lyapunov"]


def camera_pose_from_printed(R: np.ndarray, x_f) -> pin.SE3:
    """``T_world_camera`` of a camera that sees the patch frame at ``m_bar = R O + x_f`` (2-2)."""
    return pin.SE3(np.asarray(R, float), np.asarray(x_f, float)).inverse()


def integrate_body_path(T0: pin.SE3, twist_fn, duration: float, dt: float) -> list[pin.SE3]:
    """Poses of a frame moved by a scripted body twist ``twist_fn(t)``, exactly on SE(3)."""
    n = int(round(duration / dt))
    poses = [pin.SE3(T0)]
    T = pin.SE3(T0)
    for k in range(n):
        T = T * pin.exp6(pin.Motion(np.asarray(twist_fn(k * dt), float) * dt))
        poses.append(T)
    return poses


def record_images(camera, points_world: np.ndarray, camera_poses: list[pin.SE3]) -> np.ndarray:
    """Pixels of the points seen from each camera pose (``T_world_camera``), (K, N, 2).

    The images must be valid: points in front of the camera and inside the image.
    """
    return np.array([camera.project(points_in_frame(T.inverse(), points_world))
                     for T in camera_poses])


def build_tracker(A: np.ndarray, p_star: np.ndarray, times: np.ndarray, images: np.ndarray,
                  p_initial: np.ndarray, gains: TrackingGains, z_star_hat0: float,
                  feature: int = 0) -> CameraInHandTracker:
    """The camera-in-hand tracker of Section 3.3 from measurable signals only.

    The plane normal ``n*`` is the one shared by the desired images and the first
    current image (:func:`estimate_reference_normal`).
    """
    views = [images[k] for k in np.linspace(0, len(images) - 1, min(len(images), 12)).astype(int)]
    normal = estimate_reference_normal(A, p_star, [p_initial, *views])
    desired = DesiredImageTrajectory(times, images, EuclideanReconstructor(A, p_star, normal),
                                     feature)
    return CameraInHandTracker(EuclideanReconstructor(A, p_star, normal), desired, gains,
                               z_star_hat0)


def ch3_lyapunov(points_world: np.ndarray, T_wc_star: pin.SE3, desired_pose_fn, controller,
                 gamma: float, feature: int = 0):
    """Ground-truth signals of the camera-in-hand loop and V of (3-26).

    Returns ``truth(t, plant) -> dict`` with ``V``, ``q_tilde_true``, ``e_true``.
    """
    O = points_world
    T_sw = T_wc_star.inverse()
    m_star = points_in_frame(T_sw, O)
    z_star = float(m_star[feature, 2])
    A = controller.A
    i = feature

    def truth(t: float, plant) -> dict:
        T_wc = plant.camera_pose()  # the loop sensed this tick already
        T_wd = desired_pose_fn(t)
        R = (T_wc.inverse() * T_wc_star).rotation  # F* relative to F
        R_d = (T_wd.inverse() * T_wc_star).rotation
        qt = error_quaternion(quaternion_from_rotation(R), quaternion_from_rotation(R_d))
        if qt[0] < 0:
            qt = -qt
        mi = T_wc.inverse().act(O[i])
        mdi = T_wd.inverse().act(O[i])
        pi = A @ (mi / mi[2])
        pdi = A @ (mdi / mdi[2])
        e = np.array([pi[0] - pdi[0], pi[1] - pdi[1],
                      -np.log(z_star / mi[2]) + np.log(z_star / mdi[2])])
        zt = z_star - controller.z_hat
        qv = qt[1:]
        V = qv @ qv + (1 - qt[0]) ** 2 + 0.5 * z_star * e @ e + zt * zt / (2 * gamma)  # (3-26)
        return {"V": V}

    return truth, {"V": ()}
