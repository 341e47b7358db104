"""world.json loading / export round trip, bare meshes, and errors that name the file."""

import json

import numpy as np
import pytest
import trimesh

from dearllava.errors import WorldError
from dearllava.geometry.frames import se2_to_matrix
from dearllava.sim.camera import Renderer
from dearllava.sim.generators import build_world
from dearllava.sim.worldio import export_world, get_world, load_world


def test_export_round_trip_keeps_entities_occupancy_and_images(tmp_path):
    world = build_world("indoor:2")
    path = export_world(world, tmp_path / "w")
    assert json.loads(path.read_text())["format"] == "dearllava-world/1"
    back = load_world(tmp_path / "w")
    assert [(e.id, e.cls, e.description, e.color, e.dynamic) for e in back.entities] == \
        [(e.id, e.cls, e.description, e.color, e.dynamic) for e in world.entities]
    assert back.class_names == world.class_names and np.allclose(back.bounds, world.bounds)
    np.testing.assert_array_equal(back.occupancy(0.1).occupied, world.occupancy(0.1).occupied)
    T = se2_to_matrix(*(world.bounds.mean(axis=0)), 0.5)
    a, b = Renderer(world).render(T, time_s=2.0), Renderer(back).render(T, time_s=2.0)
    np.testing.assert_allclose(a.depth, b.depth, atol=1e-5)
    np.testing.assert_array_equal(a.instance, b.instance)


def test_user_world_json_with_floor_added(tmp_path):
    trimesh.creation.box((1, 1, 1)).apply_translation((2, 0, 0.5)).export(tmp_path / "crate.obj")
    trimesh.creation.box((0.2, 6, 2)).apply_translation((4, 0, 1)).export(tmp_path / "walls.stl")
    (tmp_path / "world.json").write_text(json.dumps({"format": "dearllava-world/1", "objects": [
        {"mesh": "crate.obj", "class": "box", "description": "the red crate", "color": [200, 30, 30]},
        {"mesh": "walls.stl", "class": "wall", "color": [0.9, 0.9, 0.9]}]}))
    w = load_world(tmp_path)
    assert [e.cls for e in w.entities] == ["box", "wall", "floor"]
    assert w.entities[1].color == (230, 230, 230)
    assert w.entities[1].mesh.is_watertight  # STL triangle soup gets its vertices merged
    f = Renderer(w).render(se2_to_matrix(0, 0, 0))
    assert abs(f.depth[150, 320] - 1.5) < 1e-4 and f.instance[150, 320] == w.entities[0].id
    assert f.class_id[300, 320] == w.class_id("floor")  # implicit floor at z = 0
    g = w.occupancy(0.1)
    assert g.is_occupied(np.array([[2.0, 0.0], [4.0, 2.0]])).all()


def test_bare_mesh_loads_as_unlabelled_world(tmp_path):
    scene = trimesh.util.concatenate([trimesh.creation.box((8, 0.2, 2)).apply_translation((0, 3, 1)),
                                      trimesh.creation.box((8, 0.2, 2)).apply_translation((0, -3, 1))])
    scene.export(tmp_path / "scan.ply")
    w = get_world(tmp_path / "scan.ply")
    assert w.entities[0].cls == "object" and w.entities[-1].cls == "floor"
    assert w.occupancy(0.1).occupied.any()


def _write(tmp_path, spec):
    (tmp_path / "world.json").write_text(spec if isinstance(spec, str) else json.dumps(spec))
    return tmp_path


@pytest.mark.parametrize("case", ["missing", "format", "nan", "json", "color", "nomesh"])
def test_errors_name_the_file(tmp_path, case):
    good = trimesh.creation.box((1, 1, 1))
    good.export(tmp_path / "ok.ply")
    if case == "missing":
        d, culprit = _write(tmp_path, {"format": "dearllava-world/1", "objects": [{"mesh": "gone.ply"}]}), "gone.ply"
    elif case == "format":
        d, culprit = _write(tmp_path, {"format": "other/2", "objects": [{"mesh": "ok.ply"}]}), "world.json"
    elif case == "nan":
        bad = trimesh.creation.box((1, 1, 1))
        v = bad.vertices.copy()
        v[0, 0] = np.nan
        trimesh.Trimesh(v, bad.faces, process=False).export(tmp_path / "bad.ply")
        d, culprit = _write(tmp_path, {"format": "dearllava-world/1", "objects": [{"mesh": "bad.ply"}]}), "bad.ply"
    elif case == "json":
        d, culprit = _write(tmp_path, '{"format": "dearllava-world/1", "objects": [\n'), "world.json"
    elif case == "color":
        d, culprit = _write(tmp_path, {"format": "dearllava-world/1",
                                       "objects": [{"mesh": "ok.ply", "color": "mauve-ish"}]}), "world.json"
    else:
        d, culprit = _write(tmp_path, {"format": "dearllava-world/1", "objects": [{"class": "box"}]}), "world.json"
    with pytest.raises(WorldError, match=culprit):
        load_world(d)
