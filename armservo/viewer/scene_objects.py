"""The objects of a :class:`~armservo.viewer.scene_graph.ServoScene`: targets, obstacles,
cameras, pose markers and paths, and the registry of their node paths.

Node-path scheme (below meshcat's root ``/meshcat``)::

    robot/visuals/<geometry name>          arm meshes (pinocchio's own naming)
    armservo/targets/<name>/patch          semi-transparent patch of a target
    armservo/targets/<name>/point_<i>      feature point i = 1..N (one colour each)
    armservo/obstacles/<name>              fixed obstacle
    armservo/cameras/<name>/frustum        camera frustum (line segments)
    armservo/cameras/<name>/triad          camera axes (x red, y green, z blue)
    armservo/cameras/<name>/sphere         catadioptric camera drawn as a sphere
    armservo/cameras/<name>/image          the camera's current frame
    armservo/markers/<name>/...            pose marker (triad, ghost frustum)
    armservo/paths/<name>                  polyline of a path
"""

from __future__ import annotations

import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin

from armservo.viewer.drawing import (
    as_matrix,
    check_name,
    fit_patch,
    frustum_corners,
    frustum_segments,
    point_colors,
    translation,
)

__all__ = ["ROOT", "SceneObjects"]

#: Root of every armservo node (targets, cameras, markers, paths).
ROOT = "armservo"


class SceneObjects:
    """Objects half of :class:`~armservo.viewer.scene_graph.ServoScene` (a mixin).

    The scene provides ``vis`` (the meshcat visualizer) and empty ``_nodes`` (movable
    object name -> node path) and ``_colors`` (name -> colour) dictionaries.
    """

    vis: meshcat.Visualizer
    _nodes: dict[str, str]
    _colors: dict[str, int]

    def _register(self, name: str, path: str, color: int | None = None) -> str:
        check_name(name)
        old = self._nodes.get(name)
        if old is not None and old != path:
            raise ValueError(f"name {name!r} is already used by {old}")
        self._nodes[name] = path
        if color is not None:
            self._colors[name] = color
        self.vis[path].delete()  # re-adding replaces
        return path

    def node_path(self, name: str) -> str:
        """Full meshcat path (e.g. ``/meshcat/armservo/cameras/cam``) of a named object."""
        return "/meshcat/" + self._nodes[name]

    def _path_of(self, name: str) -> str:
        try:
            return self._nodes[name]
        except KeyError:
            raise KeyError(f"no camera, marker or target named {name!r}") from None

    def add_target(
        self,
        name: str,
        points_world: np.ndarray,
        *,
        pose: pin.SE3 | np.ndarray | None = None,
        corners: np.ndarray | None = None,
        color: int = 0x6A8CC8,
        opacity: float = 0.35,
        point_radius: float = 0.008,
    ) -> None:
        """Draw a target: a semi-transparent patch and one coloured sphere per point.

        Parameters
        ----------
        name : str
            Target name; nodes go to ``armservo/targets/<name>``.
        points_world : (N, 3) array
            Feature points in the world frame, for the target at ``pose``.
        pose : pinocchio.SE3 or (4, 4) array, optional
            Pose of the target frame now (identity by default). ``update`` and
            ``record`` move the target by giving its later poses.
        corners : (M, 3) array, optional
            Corners of the patch in the world frame (a planar polygon, M >= 3).
            Without it a rectangle fitted to the points, with a margin, is drawn.
        color, opacity : int, float
            Colour (0xRRGGBB) and opacity of the patch.
        point_radius : float
            Radius of the point spheres (metres).
        """
        P = np.atleast_2d(np.asarray(points_world, dtype=float))
        if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0:
            raise ValueError("points_world must be an (N, 3) array with N >= 1")
        path = self._register(name, f"{ROOT}/targets/{name}", color)
        T = as_matrix(pose)
        Tinv = np.linalg.inv(T)
        local = P @ Tinv[:3, :3].T + Tinv[:3, 3]
        node = self.vis[path]

        if corners is not None:
            C = np.asarray(corners, dtype=float)
            if C.ndim != 2 or C.shape[1] != 3 or len(C) < 3:
                raise ValueError("corners must be an (M, 3) array with M >= 3")
            C = C @ Tinv[:3, :3].T + Tinv[:3, 3]
        else:
            C = fit_patch(local, margin=4 * point_radius)
        if C is not None:
            faces = np.array([[0, i, i + 1] for i in range(1, len(C) - 1)], dtype=np.uint32)
            material = mg.MeshLambertMaterial(
                color=color, opacity=opacity, transparent=True, depthWrite=False
            )
            node["patch"].set_object(mg.TriangularMeshGeometry(C, faces), material)

        for i, (p, c) in enumerate(zip(local, point_colors(len(local)), strict=True), start=1):
            point = node[f"point_{i}"]
            point.set_object(mg.Sphere(point_radius), mg.MeshLambertMaterial(color=c))
            point.set_transform(translation(p))
        node.set_transform(T)

    def add_obstacle(self, obstacle) -> None:
        """Draw a fixed obstacle (:class:`armservo.robot.obstacles.Obstacle`) at its pose:
        a box, a cylinder (meshcat's is along y: turned onto z), a sphere, or a plane as
        a 2 m x 2 m slab 1 cm thick just below it.

        Parameters
        ----------
        obstacle : armservo.robot.obstacles.Obstacle
        """
        path = self._register(f"obstacle_{obstacle.name}", f"{ROOT}/obstacles/{obstacle.name}")
        r, g, b, a = (float(c) for c in obstacle.color)  # plain floats: msgpack
        color = (int(255 * r) << 16) | (int(255 * g) << 8) | int(255 * b)
        material = mg.MeshLambertMaterial(color=color, opacity=a, transparent=bool(a < 1.0))
        T = as_matrix(obstacle.pose)
        local = np.eye(4)
        if obstacle.shape == "box":
            geom = mg.Box(list(obstacle.dims))
        elif obstacle.shape == "cylinder":
            geom = mg.Cylinder(obstacle.dims[1], obstacle.dims[0])
            local[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]  # y onto z
        elif obstacle.shape == "sphere":
            geom = mg.Sphere(obstacle.dims[0])
        else:
            geom = mg.Box([2.0, 2.0, 0.01])
            local[2, 3] = -0.005
        self.vis[path].set_object(geom, material)
        self.vis[path].set_transform(T @ local)

    def set_camera_image(self, name: str, image: np.ndarray, A: np.ndarray,
                         depth: float) -> None:
        """Show a camera's current frame on a plane in its frustum, ``depth`` along its
        optical axis (a child of the camera's node: it moves with it).

        Parameters
        ----------
        name : str
            A camera added with :meth:`add_camera`.
        image : numpy.ndarray
            ``uint8`` grey or BGR frame.
        A : numpy.ndarray
            The camera's intrinsics: the plane spans the image exactly at ``depth``.
        depth : float
            m.
        """
        import cv2

        h, w = image.shape[:2]
        # a thin box: the camera sees its -z face, whose texture three.js lays out turned
        # by pi (u along -x, v along -y), so the frame is sent turned by pi too
        ok, png = cv2.imencode(".png", np.ascontiguousarray(image[::-1, ::-1]))
        if not ok:
            return
        fx, fy, cx, cy = A[0, 0], A[1, 1], A[0, 2], A[1, 2]
        T = np.eye(4)
        T[:3, 3] = [depth * ((w - 1) / 2 - cx) / fx, depth * ((h - 1) / 2 - cy) / fy, depth]
        node = self.vis[self._nodes[name]]["image"]
        node.set_object(mg.Box([depth * w / fx, depth * h / fy, 1e-4]),
                        mg.MeshBasicMaterial(map=mg.ImageTexture(image=mg.PngImage(
                            png.tobytes()))))
        node.set_transform(T)

    def add_camera(
        self,
        name: str,
        A: np.ndarray,
        resolution: tuple[int, int],
        color: int,
        depth: float = 0.15,
    ) -> None:
        """Draw a pinhole camera as a frustum of line segments and a small triad.

        Parameters
        ----------
        name : str
            Camera name; node ``armservo/cameras/<name>`` (its pose is the camera frame:
            z forward, x right, y down).
        A : (3, 3) array
            Intrinsic matrix.
        resolution : (w, h)
            Image size in pixels.
        color : int
            Colour 0xRRGGBB of the frustum.
        depth : float
            Depth of the drawn far rectangle (metres).
        """
        path = self._register(name, f"{ROOT}/cameras/{name}", color)
        corners = frustum_corners(A, resolution, depth)
        node = self.vis[path]
        node["frustum"].set_object(
            mg.LineSegments(
                mg.PointsGeometry(frustum_segments(corners)), mg.LineBasicMaterial(color=color)
            )
        )
        node["triad"].set_object(mg.triad(0.4 * depth))

    def add_sphere_camera(self, name: str, radius: float = 0.03, color: int = 0x8E44AD) -> None:
        """Draw a (catadioptric) camera as a semi-transparent sphere with a triad.

        Parameters
        ----------
        name : str
            Camera name; node ``armservo/cameras/<name>``.
        radius : float
            Sphere radius (metres).
        color : int
            Colour 0xRRGGBB.
        """
        path = self._register(name, f"{ROOT}/cameras/{name}", color)
        node = self.vis[path]
        node["sphere"].set_object(
            mg.Sphere(radius), mg.MeshLambertMaterial(color=color, opacity=0.5)
        )
        node["triad"].set_object(mg.triad(2.0 * radius))

    def add_frame_marker(
        self,
        name: str,
        color: int,
        *,
        size: float = 0.08,
        A: np.ndarray | None = None,
        resolution: tuple[int, int] | None = None,
        pose: pin.SE3 | np.ndarray | None = None,
    ) -> None:
        """Draw a pose marker (e.g. the desired camera pose): a triad and a ghost.

        Parameters
        ----------
        name : str
            Marker name; node ``armservo/markers/<name>``.
        color : int
            Colour 0xRRGGBB of the ghost.
        size : float
            Length of the triad axes (metres); also the ghost frustum depth.
        A, resolution : optional
            Intrinsics and image size: the ghost is then a frustum, else a small sphere.
        pose : pinocchio.SE3 or (4, 4) array, optional
            Initial pose (identity by default).
        """
        path = self._register(name, f"{ROOT}/markers/{name}", color)
        node = self.vis[path]
        node["triad"].set_object(mg.triad(size))
        if A is not None and resolution is not None:
            seg = frustum_segments(frustum_corners(A, resolution, size))
            node["ghost"].set_object(
                mg.LineSegments(
                    mg.PointsGeometry(seg), mg.LineBasicMaterial(color=color, opacity=0.5)
                )
            )
        else:
            node["ghost"].set_object(
                mg.Sphere(0.15 * size), mg.MeshLambertMaterial(color=color, opacity=0.4)
            )
        node.set_transform(as_matrix(pose))

    def set_path(self, name: str, points_world: np.ndarray, color: int | None = None) -> None:
        """Draw (or replace) a polyline, e.g. the path of a camera.

        Parameters
        ----------
        name : str
            Path name; node ``armservo/paths/<name>``.
        points_world : (K, 3) array
            Vertices in the world frame, K >= 2 (fewer draws nothing).
        color : int, optional
            Colour 0xRRGGBB; by default that of the camera/marker of the same name.
        """
        check_name(name)
        P = np.asarray(points_world, dtype=float).reshape(-1, 3)
        node = self.vis[f"{ROOT}/paths/{name}"]
        if len(P) < 2:
            node.delete()
            return
        if color is None:
            color = self._colors.get(name, 0x333333)
        node.set_object(
            mg.Line(mg.PointsGeometry(P.T.astype(np.float32)), mg.LineBasicMaterial(color=color))
        )
