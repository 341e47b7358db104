"""World folders (``world.json``, format ``dearllava-world/1``) and bare mesh files.

Layout::

    world.json  {"format": "dearllava-world/1", "name": "...", "bounds": [[x0, y0], [x1, y1]] (optional),
                 "objects": [{"mesh": "walls.ply", "class": "wall", "description": "...",
                              "color": [r, g, b], "attributes": {...}, "id": 3 (optional),
                              "motion": {"points": [[x, y], ...], "speed": 1.0, "phase_m": 0.0} (optional)}]}
    *.ply / *.obj / *.stl / *.glb   meshes (z up, metres, world frame; a walking object's mesh is in its
                                    own frame, feet at the origin, facing +x)

The floor is at z = 0: when no object has class ``floor``, a floor slab covering the bounds is added.
Every error raises :class:`~dearllava.errors.WorldError` naming the file.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import trimesh

from dearllava.errors import WorldError
from dearllava.sim import primitives as prim
from dearllava.sim.world import Entity, WaypointLoop, World, color_rgb

FORMAT = "dearllava-world/1"
MESH_SUFFIXES = (".ply", ".obj", ".stl", ".glb", ".gltf", ".off")


def load_mesh(path: Path) -> trimesh.Trimesh:
    """Load one mesh file as a single world-frame Trimesh (scenes are flattened); checks finiteness."""
    path = Path(path)
    if not path.is_file():
        raise WorldError(f"{path}: mesh file not found")
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types on corrupt files
        raise WorldError(f"{path}: cannot read mesh ({exc})") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise WorldError(f"{path}: no triangles in mesh")
    if not np.isfinite(mesh.vertices).all():
        raise WorldError(f"{path}: mesh has non-finite vertices")
    if np.unique(mesh.faces).size == mesh.faces.size:  # triangle soup (e.g. STL): share the vertices
        mesh.merge_vertices()
    return mesh


def _with_floor(entities: list[Entity], bounds: np.ndarray) -> list[Entity]:
    if any(e.cls == "floor" for e in entities):
        return entities
    (x0, y0), (x1, y1) = bounds
    floor = prim.box(((x0 + x1) / 2, (y0 + y1) / 2, -0.05), (x1 - x0 + 2.0, y1 - y0 + 2.0, 0.1))
    next_id = max((e.id for e in entities), default=0) + 1
    return entities + [Entity(next_id, "floor", floor, color_rgb("light grey"), "the floor", {})]


def load_world(path) -> World:
    """Load a world folder (with ``world.json``), a ``world.json`` path, or a bare mesh file."""
    path = Path(path)
    if path.is_dir():
        path = path / "world.json"
    if not path.exists():
        raise WorldError(f"{path}: not found")
    if path.suffix.lower() in MESH_SUFFIXES:
        mesh = load_mesh(path)
        e = Entity(1, "object", mesh, color_rgb("light grey"), "", {})
        bounds = np.array([mesh.bounds[0, :2], mesh.bounds[1, :2]])
        return World(path.stem, _with_floor([e], bounds), bounds=bounds, meta={"source": str(path)})
    try:
        spec = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise WorldError(f"{path}: invalid JSON (line {exc.lineno}: {exc.msg})") from exc
    if not isinstance(spec, dict) or spec.get("format") != FORMAT:
        got = spec.get("format") if isinstance(spec, dict) else type(spec).__name__
        raise WorldError(f"{path}: unknown format {got!r}; expected {FORMAT!r}")
    objects = spec.get("objects")
    if not isinstance(objects, list) or not objects:
        raise WorldError(f"{path}: 'objects' must be a non-empty list")
    entities = []
    used_ids = {o["id"] for o in objects if isinstance(o, dict) and isinstance(o.get("id"), int)}
    next_id = 1
    for k, obj in enumerate(objects):
        where = f"{path}: objects[{k}]"
        if not isinstance(obj, dict) or "mesh" not in obj:
            raise WorldError(f"{where}: needs a 'mesh' entry")
        mesh_path = path.parent / obj["mesh"]
        mesh = load_mesh(mesh_path)
        try:
            color = color_rgb(obj.get("color", [160, 160, 160]))
        except WorldError as exc:
            raise WorldError(f"{where}: {exc}") from exc
        eid = obj.get("id")
        if not isinstance(eid, int):
            while next_id in used_ids:
                next_id += 1
            eid, next_id = next_id, next_id + 1
            used_ids.add(eid)
        motion = None
        if obj.get("motion"):
            m = obj["motion"]
            try:
                motion = WaypointLoop(np.asarray(m["points"], float), float(m.get("speed", 1.0)),
                                      float(m.get("phase_m", 0.0)), float(m.get("yaw0", 0.0)))
            except (KeyError, TypeError, ValueError, WorldError) as exc:
                raise WorldError(f"{where}: bad 'motion' ({exc})") from exc
        entities.append(Entity(eid, str(obj.get("class", "object")), mesh, color,
                               str(obj.get("description", "")), dict(obj.get("attributes", {})), motion))
    bounds = spec.get("bounds")
    if bounds is not None:
        bounds = np.asarray(bounds, dtype=float).reshape(2, 2)
        if not np.isfinite(bounds).all():
            raise WorldError(f"{path}: non-finite bounds")
    else:
        static = [e.mesh.bounds for e in entities if not e.dynamic]
        if not static:
            raise WorldError(f"{path}: no static objects")
        b = np.array(static)
        bounds = np.array([b[:, 0, :2].min(axis=0), b[:, 1, :2].max(axis=0)])
    return World(str(spec.get("name", path.parent.name)), _with_floor(entities, bounds), bounds=bounds,
                 class_names=spec.get("class_names"), meta={"source": str(path), **spec.get("meta", {})})


def export_world(world: World, out_dir) -> Path:
    """Write ``world`` as ``out_dir/world.json`` plus one binary PLY per entity; returns the json path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    objects = []
    for e in world.entities:
        fname = f"{e.id:04d}_{e.cls.replace(' ', '_')}.ply"
        e.mesh.export(out / fname, file_type="ply")
        obj = {"id": e.id, "mesh": fname, "class": e.cls, "description": e.description,
               "color": list(e.color), "attributes": _jsonable(e.attributes)}
        if e.motion is not None:
            obj["motion"] = {"points": e.motion.points.tolist(), "speed": e.motion.speed,
                             "phase_m": e.motion.phase_m, "yaw0": e.motion.yaw0}
        objects.append(obj)
    spec = {"format": FORMAT, "name": world.name, "bounds": world.bounds.tolist(),
            "class_names": list(world.class_names), "meta": _jsonable(world.meta), "objects": objects}
    path = out / "world.json"
    path.write_text(json.dumps(spec, indent=1))
    return path


def _jsonable(d):
    return json.loads(json.dumps(d, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


def get_world(spec, seed: int | None = None) -> World:
    """A built-in world (``"indoor:3"`` or ``"indoor"`` + ``seed``) or, if ``spec`` is an existing path,
    a world folder / ``world.json`` / bare mesh file."""
    from dearllava.sim.generators import build_world

    if Path(str(spec)).exists():
        if seed is not None:
            raise WorldError(f"{spec}: a seed only applies to built-in worlds")
        return load_world(spec)
    return build_world(str(spec), seed)
