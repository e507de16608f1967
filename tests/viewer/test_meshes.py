"""Fast checks of the mesh conversion (no browser): parts, OBJ text, cache, fallbacks."""

from __future__ import annotations

from pathlib import Path

import example_robot_data
import numpy as np
import pinocchio as pin
import pytest

from armservo.viewer import ServoScene, read_replay_commands
from armservo.viewer.meshes import mesh_parts

Q_UR5 = np.array([0.0, -1.2, 1.6, -1.97, -1.57, 0.0])


@pytest.fixture(scope="module")
def ur5() -> pin.RobotWrapper:
    return example_robot_data.load("ur5")


def _geometry(robot: pin.RobotWrapper, name: str) -> pin.GeometryObject:
    return robot.visual_model.geometryObjects[robot.visual_model.getGeometryId(name)]


def _obj_arrays(text: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices, normals and (one-based) faces of our OBJ text; checks f v//vn."""
    lines = text.splitlines()
    v = np.array([ln.split()[1:] for ln in lines if ln.startswith("v ")], dtype=float)
    n = np.array([ln.split()[1:] for ln in lines if ln.startswith("vn ")], dtype=float)
    corners = [c.split("//") for ln in lines if ln.startswith("f ") for c in ln.split()[1:]]
    c = np.array(corners, dtype=int)
    assert np.array_equal(c[:, 0], c[:, 1])  # each corner's normal is its vertex's
    return v, n, c[:, 0].reshape(-1, 3)


def _set_objects(html: Path) -> dict[str, dict]:
    return {c["path"]: c for c in read_replay_commands(html) if c["type"] == "set_object"}


def test_parts_split_per_material_and_match_coal(ur5: pin.RobotWrapper) -> None:
    g = _geometry(ur5, "shoulder_link_0")  # a .dae with 3 materials
    parts = mesh_parts(g.meshPath)
    assert len(parts) == 3
    assert len({p.rgba for p in parts}) == 3 and all(p.rgba is not None for p in parts)
    arrays = [_obj_arrays(p.obj) for p in parts]
    for (v, n, f), p in zip(arrays, parts, strict=True):
        assert len(v) == len(n) == p.n_vertices and len(f) == p.n_faces
        assert f.min() == 1 and f.max() == len(v)
        assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=3e-3)
    # the same surface as coal's (assimp's) loading of the file
    vertices = np.vstack([v for v, _, _ in arrays])
    coal_vertices = np.asarray(g.geometry.vertices())
    assert np.allclose(vertices.min(axis=0), coal_vertices.min(axis=0), atol=1e-5)
    assert np.allclose(vertices.max(axis=0), coal_vertices.max(axis=0), atol=1e-5)
    assert abs(sum(p.n_faces for p in parts) - g.geometry.num_tris) <= 0.001 * g.geometry.num_tris


def test_parts_cached_per_file(ur5: pin.RobotWrapper) -> None:
    path = Path(_geometry(ur5, "wrist_3_link_0").meshPath)
    assert "/../" in str(path)  # example-robot-data's own spelling
    assert mesh_parts(path) is mesh_parts(path.resolve())


def test_collada_unit_is_applied(ur5: pin.RobotWrapper, tmp_path: Path) -> None:
    src = Path(_geometry(ur5, "wrist_3_link_0").meshPath)
    text = src.read_text(encoding="utf-8")
    assert '<unit name="meter" meter="1"/>' in text
    mm = tmp_path / "wrist3_mm.dae"
    mm.write_text(text.replace('meter="1"', 'meter="0.001"'), encoding="utf-8")
    box = [np.ptp(_obj_arrays(p.obj)[0], axis=0) for p in mesh_parts(src)]
    box_mm = [np.ptp(_obj_arrays(p.obj)[0], axis=0) for p in mesh_parts(mm)]
    assert np.allclose(np.array(box_mm), 1e-3 * np.array(box), rtol=1e-3)


def test_scene_sends_one_group_of_obj_meshes_per_dae(ur5: pin.RobotWrapper, tmp_path: Path) -> None:
    with ServoScene(ur5.model, ur5.visual_model, live=False) as scene:
        scene.record(0.0, Q_UR5)
        objects = _set_objects(scene.export_replay(tmp_path / "r.html", play=False))
    for g in ur5.visual_model.geometryObjects:
        obj = objects[f"/meshcat/robot/visuals/{g.name}"]["object"]
        parts = mesh_parts(g.meshPath)
        assert obj["object"]["type"] == "Group"
        assert [c["type"] for c in obj["object"]["children"]] == ["Mesh"] * len(parts)
        assert {x["type"] for x in obj["geometries"]} == {"_meshfile_geometry"}
        assert {x["format"] for x in obj["geometries"]} == {"obj"}
        colors = [m["color"] for m in obj["materials"]]
        expected = [int(round(p.rgba[0] * 255)) << 16 for p in parts]
        assert [c & 0xFF0000 for c in colors] == expected  # the file's colours


def test_stl_and_primitives_keep_pinocchio_path(ur5: pin.RobotWrapper, tmp_path: Path) -> None:
    """The collision model: STL files and a box."""
    with ServoScene(ur5.model, ur5.collision_model, live=False) as scene:
        scene.record(0.0, Q_UR5)
        objects = _set_objects(scene.export_replay(tmp_path / "r.html", play=False))
    stl = objects["/meshcat/robot/visuals/shoulder_link_0"]["object"]
    assert stl["object"]["type"] == "Mesh" and stl["geometries"][0]["format"] == "stl"
    box = objects["/meshcat/robot/visuals/ee_link_0"]["object"]
    assert box["geometries"][0]["type"] == "BoxGeometry"


def test_old_path_sends_the_dae(ur5: pin.RobotWrapper, tmp_path: Path) -> None:
    with ServoScene(ur5.model, ur5.visual_model, live=False, convert_meshes=False) as scene:
        scene.record(0.0, Q_UR5)
        objects = _set_objects(scene.export_replay(tmp_path / "r.html", play=False))
    obj = objects["/meshcat/robot/visuals/shoulder_link_0"]["object"]["object"]
    assert obj["type"] == "_meshfile_object" and obj["format"] == "dae"


def test_scale_placement_and_override_colour(ur5: pin.RobotWrapper, tmp_path: Path) -> None:
    g = _geometry(ur5, "forearm_link_0").copy()
    g.meshScale = np.array([1.5, 0.8, 1.2])
    g.placement = pin.SE3(pin.utils.rpyToMatrix(0.3, -0.2, 0.5), np.array([0.1, 0.0, 0.05]))
    g.overrideMaterial = True
    g.meshColor = np.array([1.0, 0.0, 0.0, 0.5])
    vmodel = pin.GeometryModel()
    vmodel.addGeometryObject(g)
    with ServoScene(ur5.model, vmodel, live=False) as scene:
        scene.record(0.0, Q_UR5)
        scene.record(1.0, Q_UR5 + 0.1)
        html = scene.export_replay(tmp_path / "r.html", play=False)
    cmds = read_replay_commands(html)
    path = "/meshcat/robot/visuals/forearm_link_0"
    obj = _set_objects(html)[path]["object"]
    assert {m["color"] for m in obj["materials"]} == {0xFF0000}
    assert all(m["transparent"] and m["opacity"] == 0.5 for m in obj["materials"])
    assert obj["object"]["matrix"] == list(np.eye(4).flatten())  # parts in the file frame
    # the node carries placement and scale, as pinocchio's display sets them
    data = ur5.model.createData()
    pin.forwardKinematics(ur5.model, data, Q_UR5)
    oMg = data.oMi[g.parentJoint] * g.placement
    (T,) = [c["matrix"] for c in cmds if c["type"] == "set_transform" and c["path"] == path]
    expected = oMg.homogeneous @ np.diag([1.5, 0.8, 1.2, 1.0])
    assert np.allclose(np.reshape(T, (4, 4)).T, expected, atol=1e-6)
    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    (clip,) = [a["clip"] for a in anim["animations"] if a["path"] == path]
    (scale,) = [t for t in clip["tracks"] if t["name"] == ".scale"]
    assert np.allclose(scale["keys"][0]["value"], [1.5, 0.8, 1.2])


def test_unreadable_mesh_falls_back_with_a_warning(ur5: pin.RobotWrapper, tmp_path: Path) -> None:
    bad = tmp_path / "broken.dae"
    bad.write_text("not a collada file", encoding="utf-8")
    g = _geometry(ur5, "wrist_3_link_0").copy()
    g.meshPath = str(bad)
    vmodel = pin.GeometryModel()
    vmodel.addGeometryObject(g)
    with pytest.warns(UserWarning) as record:
        ServoScene(ur5.model, vmodel, live=False).close()
    messages = [str(w.message) for w in record]
    assert any(m.startswith(f"cannot convert {bad}") for m in messages), messages
    # then pinocchio's own loader had its go (and fails on this file too)
    assert any("Error while loading geometry object" in m for m in messages), messages
