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


@pytest.mark.parametrize("mesh", ["../outside.ply", "sub/../../outside.ply", "ABS", "link.ply"])
def test_mesh_paths_outside_the_world_folder_are_refused(tmp_path, mesh):
    """A world.json may only name meshes inside its folder: ``..``, absolute paths and symlinks out
    are refused before anything is read, even when the file outside exists."""
    folder = tmp_path / "w"
    (folder / "sub").mkdir(parents=True)
    outside = tmp_path / "outside.ply"
    trimesh.creation.box((1, 1, 1)).export(outside)
    (folder / "link.ply").symlink_to(outside)
    name = str(outside) if mesh == "ABS" else mesh
    _write(folder, {"format": "dearllava-world/1", "objects": [{"mesh": name}]})
    with pytest.raises(WorldError) as err:
        load_world(folder)
    msg = str(err.value)
    assert "world.json: objects[0]: mesh path" in msg and "\n" not in msg
    assert ("outside" in msg) or ("relative" in msg)


def test_missing_and_unreadable_meshes_read_the_same(tmp_path):
    _write(tmp_path, {"format": "dearllava-world/1", "objects": [{"mesh": "gone.ply"}]})
    with pytest.raises(WorldError, match=r"gone\.ply: cannot read mesh file \(not found\)$"):
        load_world(tmp_path)
    (tmp_path / "bad.ply").write_bytes(b"ply\nformat nonsense\n")
    _write(tmp_path, {"format": "dearllava-world/1", "objects": [{"mesh": "bad.ply"}]})
    with pytest.raises(WorldError, match=r"bad\.ply: cannot read mesh file \("):
        load_world(tmp_path)


def test_world_export_to_a_file_is_one_line_error(tmp_path, capsys):
    from dearllava.cli.main import main

    target = tmp_path / "taken"
    target.write_text("not a folder")
    assert main(["world", "export", "indoor", "--seed", "1", "--out", str(target)]) == 2
    err = capsys.readouterr().err.strip()
    assert str(target) in err and "not a folder" in err and "\n" not in err
    assert target.read_text() == "not a folder"


def _box_world(tmp_path, **top):
    trimesh.creation.box((1, 1, 1)).apply_translation((1, 0, 0.5)).export(tmp_path / "ok.ply")
    spec = {"format": "dearllava-world/1", "objects": [{"mesh": "ok.ply", "class": "box"}], **top}
    return _write(tmp_path, spec)


@pytest.mark.parametrize(
    "top, message",
    [
        ({"bounds": [[0, 0], [10, 10], [20, 20]]}, r"'bounds' must be \[\[x0, y0\], \[x1, y1\]\]"),
        ({"bounds": [0, 0, 10]}, r"'bounds' must be \[\[x0, y0\], \[x1, y1\]\]"),
        ({"bounds": [[10, 0], [0, 10]]}, r"finite x0 < x1 and y0 < y1"),
        ({"bounds": [[0, 0], [1e7, 10]]}, r"'bounds' spans 1e\+07 x 10 m \(x, y\), more than the 2000 m limit"),
        ({"objects": [{"mesh": 5}]}, r"objects\[0\]: mesh path must be a non-empty string, got 5"),
        ({"objects": [{"mesh": "ok.ply", "attributes": [1, 2]}]}, r"objects\[0\]: 'attributes' must be a JSON object"),
        ({"objects": [{"mesh": "ok.ply", "id": "3"}]}, r"objects\[0\]: 'id' must be an integer"),
        ({"objects": [{"mesh": "ok.ply", "color": {"r": 1}}]}, r"objects\[0\]: colour must be a name or \[r, g, b\]"),
        ({"objects": [{"mesh": "ok.ply", "motion": {"points": [[0, 0]], "speed": float("nan")}}]},
         r"objects\[0\]: bad 'motion'"),
        ({"objects": [{"mesh": "ok.ply", "motion": {"points": [[0, 0, 1, 2]]}}]}, r"objects\[0\]: bad 'motion'"),
        ({"meta": 5}, r"'meta' must be a JSON object, got 5"),
        ({"class_names": "abc"}, r"'class_names' must be a JSON list"),
    ],
)
def test_malformed_world_json_is_a_world_error(tmp_path, top, message):
    d = _box_world(tmp_path, **top)
    with pytest.raises(WorldError, match=message) as info:
        load_world(d)
    assert "world.json" in str(info.value) and "\n" not in str(info.value)


def test_huge_mesh_or_world_is_refused_before_allocating(tmp_path, monkeypatch):
    far = trimesh.creation.box((1, 1, 1))
    far.vertices[0] = (1e8, 0.0, 0.0)  # one vertex 100,000 km away: the occupancy grid would need petabytes
    far.export(tmp_path / "far.ply")
    with pytest.raises(WorldError, match=r"far\.ply: the mesh spans 1e\+08 x 1 m \(x, y\), more than the 2000 m limit"):
        load_world(_write(tmp_path, {"format": "dearllava-world/1", "objects": [{"mesh": "far.ply"}]}))
    with pytest.raises(WorldError, match=r"far\.ply: the mesh spans"):
        load_world(tmp_path / "far.ply")  # a bare mesh file too
    # two small meshes 3 km apart: the world (bounds from the static meshes) is too large
    trimesh.creation.box((1, 1, 1)).export(tmp_path / "a.ply")
    trimesh.creation.box((1, 1, 1)).apply_translation((3000, 0, 0)).export(tmp_path / "b.ply")
    d = _write(tmp_path, {"format": "dearllava-world/1", "objects": [{"mesh": "a.ply"}, {"mesh": "b.ply"}]})
    with pytest.raises(WorldError, match=r"world\.json: the world \(its static meshes\) spans 3001 x 1 m"):
        load_world(d)
    # the limit is configurable: argument or environment variable
    assert load_world(d, max_extent=5000.0).bounds[1, 0] == pytest.approx(3000.5)
    monkeypatch.setenv("DEARLLAVA_MAX_WORLD_EXTENT_M", "4000")
    assert load_world(d).bounds[1, 0] == pytest.approx(3000.5)
    monkeypatch.setenv("DEARLLAVA_MAX_WORLD_EXTENT_M", "lots")
    from dearllava.errors import ConfigError

    with pytest.raises(ConfigError, match=r"DEARLLAVA_MAX_WORLD_EXTENT_M must be a positive number of metres, got 'lots'"):
        load_world(d)


def test_world_cli_shows_one_line_for_a_bad_bound(tmp_path, capsys):
    from dearllava.cli.main import main

    d = _box_world(tmp_path, bounds=[[0, 0], [10, 10], [1, 1]])
    assert main(["world", "show", str(d)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'bounds' must be" in err


def test_a_mesh_name_too_long_for_the_file_system_is_one_capped_line(tmp_path):
    import json as _json

    from dearllava.errors import DearLlavaError
    from dearllava.sim.worldio import load_world

    (tmp_path / "world.json").write_text(_json.dumps(
        {"format": "dearllava-world/1", "bounds": [[0, 0], [10, 10]], "objects": [{"mesh": "a" * 5000 + ".ply"}]}))
    with pytest.raises(DearLlavaError, match="cannot read mesh file") as info:
        load_world(tmp_path)
    assert len(str(info.value)) < 400 and "\n" not in str(info.value)
