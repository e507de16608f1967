"""Robot visual meshes for Meshcat, converted to one OBJ mesh per material.

meshcat's viewer loads a ``.dae`` by merging all its mesh nodes into one geometry; a
node with more than one material then gets a nested material list, which three.js
never draws. The example-robot-data UR5 renders disassembled that way (shoulder,
upper arm and wrists; example-robot-data issue #177, pinocchio's MeshcatVisualizer
shows the same). Here each ``.dae`` or ``.obj`` file is loaded with trimesh (pycollada
for COLLADA), split per material colour, its duplicate vertices merged and smooth
normals computed (sharp edges kept), and sent as one three.js ``Group`` holding one
OBJ mesh (``meshcat.geometry.MeshGeometry(text, "obj")``) with a Phong material per
colour. (meshcat 0.3.2's ``ObjMeshGeometry`` is broken and its viewer has no GLB
loader.) The OBJ faces must name their normals (``f v//vn``): without them the
viewer's OBJ loader computes flat normals and tubes render faceted.

The node transform that pinocchio sets (placement times ``meshScale``) is unchanged,
so the parts are in the file's own frame and units (COLLADA ``<unit>`` applied).
STL files and primitives (boxes, cylinders, spheres, ...) keep pinocchio's own path.
"""

from __future__ import annotations

import functools
import math
import uuid
import warnings
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
from pinocchio.visualize import MeshcatVisualizer

try:  # primitives (even with a mesh path) stay with pinocchio, as it checks them first
    import coal

    _PRIMITIVES: tuple[type, ...] = (coal.ShapeBase,)
except ImportError:  # pragma: no cover - pinocchio 3+ ships coal
    _PRIMITIVES = ()

__all__ = [
    "CONVERTED_SUFFIXES",
    "MeshGroup",
    "MeshPart",
    "ServoVisualizer",
    "mesh_group",
    "mesh_parts",
    "obj_text",
]

#: Mesh files sent as converted OBJ parts (others go through pinocchio's loader).
CONVERTED_SUFFIXES = (".dae", ".obj")
# Coordinates are written to 1e-4 of the mesh size (0.05 mm on a 0.5 m link).
_RELATIVE_PRECISION = 1e-4
# Edges between faces at a larger angle render sharp (Blender's auto-smooth default).
_CREASE_ANGLE = math.radians(30.0)
_IDENTITY = [float(v) for v in np.eye(4).flatten()]


@dataclass(frozen=True)
class MeshPart:
    """The faces of one material of a mesh file, as OBJ text.

    Attributes
    ----------
    rgba : tuple of 4 floats or None
        The material's colour in [0, 1] (None: the file gives none).
    obj : str
        OBJ text with ``v``, ``vn`` and ``f v//vn`` lines.
    n_vertices, n_faces : int
        Sizes of the part.
    """

    rgba: tuple[float, float, float, float] | None
    obj: str
    n_vertices: int
    n_faces: int


def obj_text(vertices: np.ndarray, normals: np.ndarray, faces: np.ndarray) -> str:
    """Write a triangle mesh with per-vertex normals as OBJ text.

    Parameters
    ----------
    vertices, normals : (V, 3) arrays
        Positions and unit normals.
    faces : (F, 3) int array
        Zero-based vertex indices of the triangles.

    Returns
    -------
    str
    """
    extent = float(np.ptp(vertices, axis=0).max()) if len(vertices) else 1.0
    digits = max(0, math.ceil(-math.log10(max(extent, 1e-12) * _RELATIVE_PRECISION)))
    v = f"v %.{digits}f %.{digits}f %.{digits}f\n"
    # One %-format over all rows (several times faster than numpy.savetxt).
    return "".join(
        (row * len(a)) % tuple(a.ravel().tolist())
        for row, a in (
            (v, np.asarray(vertices, dtype=float)),
            ("vn %.3f %.3f %.3f\n", np.asarray(normals, dtype=float)),
            ("f %d//%d %d//%d %d//%d\n", np.repeat(np.asarray(faces) + 1, 2, axis=1)),
        )
    )


def _material_rgba(mesh: Any) -> tuple[float, float, float, float] | None:
    """The main colour of a trimesh mesh's material, if it has one."""
    material = getattr(mesh.visual, "material", None)
    color = getattr(material, "main_color", None)
    if color is None:
        return None
    r, g, b, a = (float(c) / 255.0 for c in np.asarray(color, dtype=float)[:4])
    return (r, g, b, a)


def mesh_parts(path: str | Path) -> tuple[MeshPart, ...]:
    """Load a mesh file as OBJ parts, one per material colour (cached per path).

    Parameters
    ----------
    path : str or Path
        A ``.dae`` or ``.obj`` file.

    Returns
    -------
    tuple of MeshPart
        In the file's frame, in metres for COLLADA files that give a ``<unit>``.
    """
    return _load_parts(str(Path(path).resolve()))


@functools.lru_cache(maxsize=512)
def _load_parts(path: str) -> tuple[MeshPart, ...]:
    import trimesh  # about 0.5 s to import: only robots with such meshes need it

    scene = trimesh.load(path, force="scene", process=False)  # merged below
    scale = trimesh.units.unit_conversion(scene.units, "meters") if scene.units else 1.0
    groups: dict[Any, list[Any]] = defaultdict(list)
    for mesh in scene.dump():  # node transforms applied
        if isinstance(mesh, trimesh.Trimesh) and len(mesh.faces):
            groups[_material_rgba(mesh)].append(mesh)
    parts = []
    for rgba, meshes in groups.items():
        mesh = trimesh.util.concatenate(meshes) if len(meshes) > 1 else meshes[0]
        mesh.merge_vertices(merge_tex=True, merge_norm=True)  # one vertex per position
        mesh.update_faces(mesh.nondegenerate_faces())  # they have no normal
        mesh.remove_unreferenced_vertices()
        vertices, normals, faces = _crease_normals(mesh, _CREASE_ANGLE)
        text = obj_text(vertices * scale, normals, faces)
        parts.append(MeshPart(rgba, text, len(vertices), len(faces)))
    return tuple(parts)


def _crease_normals(mesh: Any, angle: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smooth vertex normals, with the vertices split along edges sharper than ``angle``.

    Faces joined by edges below the angle form smooth patches (as trimesh's
    ``graph.smooth_shade``, vectorised); a vertex gets one copy per patch, whose
    normal is the corner-angle weighted mean of the patch's face normals there. The
    files' own normals are no help: the Panda's are per face (faceted, and 5x larger).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        A mesh with merged vertices.
    angle : float
        Crease angle (radians).

    Returns
    -------
    vertices, normals : (V, 3) arrays
    faces : (F, 3) int array
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n_faces = len(mesh.faces)
    pairs = mesh.face_adjacency[mesh.face_adjacency_angles < angle]
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), (n_faces, n_faces))
    n_patches, patch = connected_components(graph, directed=False)
    keys = mesh.faces.astype(np.int64).ravel() * n_patches + np.repeat(patch, 3)
    unique, corner_vertex = np.unique(keys, return_inverse=True)
    weights = np.asarray(mesh.face_angles).reshape(-1, 1)
    normals = np.zeros((len(unique), 3))
    np.add.at(normals, corner_vertex, weights * np.repeat(mesh.face_normals, 3, axis=0))
    norm = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, norm, out=np.zeros_like(normals), where=norm > 0)
    vertices = np.asarray(mesh.vertices)[unique // n_patches]
    return vertices, normals, corner_vertex.reshape(-1, 3)


def _hex_color(rgba: np.ndarray | tuple[float, ...]) -> int:
    r, g, b = (min(255, max(0, int(round(float(c) * 255)))) for c in rgba[:3])
    return (r << 16) | (g << 8) | b


class _ObjGeometry(mg.MeshGeometry):
    """``MeshGeometry(text, "obj")`` under the viewer's current type name.

    meshcat 0.3.2 lowers ``MeshGeometry`` as ``_meshfile``, which its viewer accepts
    with a deprecation warning on the console for every part.
    """

    def __init__(self, text: str) -> None:
        super().__init__(text, "obj")

    def lower(self, object_data: Any) -> dict[str, Any]:
        return {**super().lower(object_data), "type": "_meshfile_geometry"}


class MeshGroup(mg.Object):
    """A three.js ``Group`` of meshes, each with its own geometry and material.

    Parameters
    ----------
    parts : list of (meshcat.geometry.Geometry, meshcat.geometry.Material)
    """

    def __init__(self, parts: list[tuple[mg.Geometry, mg.Material]]) -> None:
        mg.SceneElement.__init__(self)
        self.parts = parts

    def lower(self) -> dict[str, Any]:
        """The three.js JSON of the group (meshcat's ``set_object`` payload)."""
        data: dict[str, Any] = {
            "metadata": {"version": 4.5, "type": "Object"},
            "geometries": [],
            "materials": [],
            "object": {"uuid": self.uuid, "type": "Group", "matrix": _IDENTITY, "children": []},
        }
        for k, (geometry, material) in enumerate(self.parts):
            geometry.lower_in_object(data)
            material.lower_in_object(data)
            data["object"]["children"].append(
                {
                    "uuid": str(uuid.uuid1()),
                    "type": "Mesh",
                    "name": f"part_{k}",
                    "geometry": geometry.uuid,
                    "material": material.uuid,
                    "matrix": _IDENTITY,
                }
            )
        return data


def mesh_group(geom: pin.GeometryObject, color: Any = None) -> MeshGroup | None:
    """The converted Meshcat object of a geometry object, or None if not converted.

    Parameters
    ----------
    geom : pinocchio.GeometryObject
        A visual (or collision) object; converted if its ``meshPath`` is a ``.dae`` or
        ``.obj`` file.
    color : (4,) array, optional
        RGBA colour for every part (as ``loadViewerModel(visual_color=...)``).
        Otherwise the file's colours, or ``meshColor`` when the URDF overrides the
        material or the file gives no colour.

    Returns
    -------
    MeshGroup or None
        None also for a file without triangles (pinocchio's loader then has its go).
    """
    if Path(geom.meshPath).suffix.lower() not in CONVERTED_SUFFIXES:
        return None
    if _PRIMITIVES and isinstance(geom.geometry, _PRIMITIVES):
        return None
    parts = []
    for part in mesh_parts(geom.meshPath):
        rgba = part.rgba
        if color is not None:
            rgba = tuple(float(c) for c in color)
        elif rgba is None or geom.overrideMaterial:
            rgba = tuple(float(c) for c in geom.meshColor)
        material = mg.MeshPhongMaterial(color=_hex_color(rgba))
        if rgba[3] < 1.0:
            material.transparent = True
            material.opacity = float(rgba[3])
        parts.append((_ObjGeometry(part.obj), material))
    return MeshGroup(parts) if parts else None


class ServoVisualizer(MeshcatVisualizer):
    """pinocchio's MeshcatVisualizer, sending ``.dae``/``.obj`` files as OBJ parts.

    Set ``convert_meshes = False`` before ``loadViewerModel`` for pinocchio's own
    loading (a ``.dae`` is then sent as is, and may render disassembled).
    """

    convert_meshes: bool = True

    def loadViewerGeometryObject(  # pinocchio's name
        self, geometry_object: pin.GeometryObject, geometry_type: Any, color: Any = None
    ) -> None:
        """Load one geometry object into the viewer (see the class)."""
        obj = None
        if self.convert_meshes:
            try:
                obj = mesh_group(geometry_object, color)
            except Exception as exc:  # a file trimesh cannot read: pinocchio's path
                warnings.warn(
                    f"cannot convert {geometry_object.meshPath} ({exc}); sending it as is",
                    stacklevel=2,
                )
        if obj is None:
            super().loadViewerGeometryObject(geometry_object, geometry_type, color)
            return
        self.viewer[self.getViewerNodeName(geometry_object, geometry_type)].set_object(obj)
