"""The MuJoCo model the 3-D camera renders (:class:`~armservo.vision.scene_camera.SceneCamera`).

- the robot: its visual meshes (Pinocchio's visual model, one mesh geom per geometry
  object, named like it, on the body of its link; vertices merged on a ``cell`` grid to
  keep the frame cheap), or an MJCF's own geoms, or the collision geometry when there
  is no visual model;
- the printed patch: a quad textured with :attr:`Target.texture` at
  :attr:`Target.extent`, backed by a plain thin board, on a mocap body;
- the floor (a random-grey texture), a grey skybox and the lights.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import pinocchio as pin

from armservo.errors import ConfigError
from armservo.robot.mjcf import _wxyz
from armservo.robot.model import Robot
from armservo.vision.target import Target

__all__ = ["PATCH_BODY", "PATCH_GEOM", "BOARD_GEOM", "FLOOR", "robot_spec", "add_patch",
           "add_background", "add_visual_geoms"]

PATCH_BODY = "armservo_patch"
PATCH_GEOM = "armservo_patch_print"
BOARD_GEOM = "armservo_patch_board"
FLOOR = "floor"
BOARD_THICKNESS = 0.002  # m, the plain board behind the print
_MESHES: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}  # per process: parsed meshes


def _geometry_mesh(go) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (scaled) and triangles of a Pinocchio mesh geometry (cached by path)."""
    g = go.geometry
    key = (str(getattr(go, "meshPath", "")), tuple(np.asarray(go.meshScale, float)),
           int(g.num_vertices), int(g.num_tris))
    if key[0] and key in _MESHES:
        return _MESHES[key]
    V = np.asarray(g.vertices(), float).reshape(-1, 3)
    F = np.array([[t[0], t[1], t[2]] for t in (g.tri_indices(i) for i in range(g.num_tris))],
                 dtype=np.int32).reshape(-1, 3)
    if key[0]:
        _MESHES[key] = (V, F)
    return V, F


def _cluster(V: np.ndarray, F: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """A coarser mesh by vertex clustering: the vertices in a cube of side ``cell`` merge
    to their mean; collapsed and repeated triangles go."""
    if cell <= 0.0 or len(F) == 0:
        return V, F
    _, inv, counts = np.unique(np.floor(V / cell).astype(np.int64), axis=0,
                               return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    W = np.zeros((len(counts), 3))
    np.add.at(W, inv, V)
    W /= counts[:, None]
    G = inv[F]
    G = G[(G[:, 0] != G[:, 1]) & (G[:, 1] != G[:, 2]) & (G[:, 0] != G[:, 2])]
    _, first = np.unique(np.sort(G, axis=1), axis=0, return_index=True)
    G = G[np.sort(first)]
    used, G = np.unique(G, return_inverse=True)  # drop the vertices no triangle uses
    return W[used], G.reshape(-1, 3).astype(np.int32)


def add_visual_geoms(spec, robot: Robot, mujoco, cell: float = 0.0) -> list[str]:
    """One visual geom per object of the robot's Pinocchio visual model; their names."""
    from armservo.robot.mjcf import _link_of, primitive_geom

    T = mujoco.mjtGeom
    model, names = robot.model, []
    for go in robot.visual_model.geometryObjects:
        link, _ = _link_of(model, go.parentFrame)
        body = spec.worldbody if link == "world" else spec.body(link)
        if body is None:
            raise ConfigError(f"{robot.config.name}: no MuJoCo body for the link {link!r} "
                              f"(visual geometry {go.name!r})")
        M = go.placement
        if link != "world":  # geometry and link BODY frame: both in the joint frame
            M = model.frames[model.getFrameId(link, pin.FrameType.BODY)].placement.inverse() * M
        g = go.geometry
        kw: dict[str, Any] | None = primitive_geom(g)
        if kw is not None:
            pass
        elif hasattr(g, "tri_indices") and getattr(g, "num_tris", 0) > 0:
            V, F = _cluster(*_geometry_mesh(go), cell)
            mesh = spec.add_mesh(name=f"{go.name}_visual")
            mesh.uservert = V.reshape(-1).tolist()
            mesh.userface = F.reshape(-1).tolist()
            mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
            kw = {"type": T.mjGEOM_MESH, "meshname": mesh.name}
        else:
            raise ConfigError(f"{robot.config.name}: visual geometry {go.name!r}: "
                              f"unsupported shape {type(g).__name__}")
        rgba = np.asarray(go.meshColor, float).reshape(-1)
        rgba = rgba if rgba.size == 4 and np.all(np.isfinite(rgba)) else np.r_[0.8, 0.8, 0.8, 1]
        body.add_geom(name=go.name, pos=M.translation, quat=_wxyz(M.rotation),
                      rgba=rgba.tolist(), contype=0, conaffinity=0, group=0, mass=0.0, **kw)
        names.append(go.name)
    return names


def _floor_texture(seed: int, n: int = 256) -> np.ndarray:
    """A tileable random-grey texture, uint8 ``(n, n)`` (two octaves of smooth noise)."""
    rng = np.random.default_rng(seed)
    img = np.zeros((n, n), np.float32)
    for cells, amp in ((8, 40.0), (32, 18.0), (128, 8.0)):
        g = rng.normal(0.0, 1.0, (cells, cells)).astype(np.float32)
        g = np.tile(g, (3, 3))  # periodic, so the floor tiles
        up = cv2.resize(g, (3 * n, 3 * n), interpolation=cv2.INTER_CUBIC)
        img += amp * up[n:2 * n, n:2 * n]
    return np.clip(img + 120.0, 0, 255).astype(np.uint8)


def robot_spec(robot: Robot, mujoco, cell: float):
    """The robot's MjSpec (joints pruned), whether visual meshes are used, its geoms."""
    from armservo.robot import mjcf

    mjcf_file = getattr(robot.config, "mjcf", None)
    if mjcf_file is not None:  # an MJCF of the robot: its own geoms, visual ones too
        try:
            spec = mujoco.MjSpec.from_file(str(mjcf_file))
        except Exception as exc:
            raise ConfigError(f"{robot.config.name}: MuJoCo cannot read {mjcf_file}: "
                              f"{exc}") from None
        mjcf._name_unnamed_geoms(spec)
        geoms = [g.name for b in spec.bodies if b.name != "world" for g in b.geoms]
        visual = True
    else:
        spec = mjcf._urdf_spec(robot)  # visual and collision elements dropped
        spec.compiler.discardvisual = False  # else it drops our contype-0 geoms
        if len(robot.visual_model.geometryObjects):
            geoms, visual = add_visual_geoms(spec, robot, mujoco, cell), True
        else:  # no visual model: the collision geometry stands in
            geoms, visual = mjcf._add_collision_geoms(spec, robot), False
    mjcf._prune_joints(spec, robot)
    return spec, visual, geoms

def add_patch(spec, target: Target, mujoco) -> None:
    """The print (a quad with the texture at ``target.extent``) and its board, on a
    mocap body."""
    tex = np.ascontiguousarray(np.repeat(target.texture[:, :, None], 3, axis=2))
    H, W = target.texture.shape
    t = spec.add_texture(name="armservo_patch_texture", type=mujoco.mjtTexture.mjTEXTURE_2D,
                         width=W, height=H, nchannel=3)
    t.data = tex.tobytes()
    t.colorspace = mujoco.mjtColorSpace.mjCOLORSPACE_LINEAR
    mat = spec.add_material(name="armservo_patch_material", specular=0.0, shininess=0.0,
                            reflectance=0.0, emission=0.35, rgba=[1, 1, 1, 1])
    textures = list(mat.textures)
    textures[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = t.name
    mat.textures = textures
    e = np.asarray(target.extent, float)  # TL, TR, BR, BL (front view), z = 0
    mesh = spec.add_mesh(name="armservo_patch_mesh")
    mesh.uservert = e.reshape(-1).tolist()
    mesh.usertexcoord = [0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0]  # (col, row) / size
    mesh.userface = [0, 3, 2, 0, 2, 1]  # counter-clockwise seen from +z
    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
    body = spec.worldbody.add_body(name=PATCH_BODY, mocap=True)
    body.add_geom(name=PATCH_GEOM, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name,
                  material=mat.name, contype=0, conaffinity=0, mass=0.0)
    c = 0.5 * (e.min(axis=0) + e.max(axis=0))
    half = 0.5 * (e.max(axis=0) - e.min(axis=0))
    body.add_geom(name=BOARD_GEOM, type=mujoco.mjtGeom.mjGEOM_BOX,
                  pos=[c[0], c[1], -BOARD_THICKNESS / 2 - 5e-4],
                  size=[half[0], half[1], BOARD_THICKNESS / 2], rgba=[0.35, 0.35, 0.35, 1],
                  contype=0, conaffinity=0, mass=0.0)

def add_background(spec, seed: int, floor_height, shadows: bool, mujoco) -> None:
    """Floor (random grey), skybox, lights."""
    if floor_height is not None:
        img = _floor_texture(seed)
        t = spec.add_texture(name="armservo_floor_texture",
                             type=mujoco.mjtTexture.mjTEXTURE_2D, width=img.shape[1],
                             height=img.shape[0], nchannel=3)
        t.data = np.ascontiguousarray(np.repeat(img[:, :, None], 3, axis=2)).tobytes()
        mat = spec.add_material(name="armservo_floor_material", texrepeat=[1.0, 1.0],
                                texuniform=True, specular=0.1, shininess=0.1,
                                reflectance=0.0)
        textures = list(mat.textures)
        textures[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = t.name
        mat.textures = textures
        spec.worldbody.add_geom(name=FLOOR, type=mujoco.mjtGeom.mjGEOM_PLANE,
                                pos=[0.0, 0.0, float(floor_height)], size=[8.0, 8.0, 4.0],
                                material=mat.name, contype=0, conaffinity=0)
    spec.add_texture(name="armservo_sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, width=64, height=64,
                     rgb1=[0.55, 0.55, 0.55], rgb2=[0.25, 0.25, 0.25])
    spec.worldbody.add_light(name="armservo_key", pos=[0.6, -0.8, 2.5],
                             dir=[-0.25, 0.3, -1.0], diffuse=[0.6, 0.6, 0.6],
                             specular=[0.1, 0.1, 0.1], castshadow=shadows)
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.35, 0.35, 0.35]
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]
