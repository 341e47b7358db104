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

Size limit: a world (its ``bounds``, given or taken from the static meshes) and every mesh may span
at most :data:`MAX_EXTENT_M` metres (2 km) along x and y, checked before any map is allocated (a
typo such as a 1e7 m bound would otherwise ask the occupancy grid for petabytes). The environment
variable ``DEARLLAVA_MAX_WORLD_EXTENT_M`` or the ``max_extent`` argument of :func:`load_world` /
:func:`load_mesh` sets another limit.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import trimesh

from dearllava.errors import ConfigError, WorldError, echo
from dearllava.safeio import contained_path, prepare_output_dir, unreadable
from dearllava.sim import primitives as prim
from dearllava.sim.world import Entity, WaypointLoop, World, color_rgb

FORMAT = "dearllava-world/1"
MESH_SUFFIXES = (".ply", ".obj", ".stl", ".glb", ".gltf", ".off")

MAX_EXTENT_M = 2000.0
"""Default largest x / y extent (m) of a world and of each mesh (2 km; at the evaluation's 5 cm cells
that is a 40000 x 40000 occupancy grid). ``DEARLLAVA_MAX_WORLD_EXTENT_M`` overrides it."""

MAX_EXTENT_ENV = "DEARLLAVA_MAX_WORLD_EXTENT_M"


def max_extent_m(value: float | None = None) -> float:
    """The world size limit in metres: ``value``, else ``$DEARLLAVA_MAX_WORLD_EXTENT_M``, else
    :data:`MAX_EXTENT_M`. Raises :class:`ConfigError` for a value that is not a positive number."""
    text = value if value is not None else os.environ.get(MAX_EXTENT_ENV, "").strip() or MAX_EXTENT_M
    try:
        limit = float(text)
    except (TypeError, ValueError):
        limit = math.nan
    if not (limit > 0 and math.isfinite(limit)):
        source = "max_extent_m" if value is not None else MAX_EXTENT_ENV
        raise ConfigError(f"{source} must be a positive number of metres, got {echo(text)}")
    return limit


def path_exists(path: Path) -> bool:
    """``path.exists()``, False (not an exception) for a name the OS refuses (too long, NUL byte):
    a world spec on the command line may be any text."""
    try:
        return path.exists()
    except (OSError, ValueError):
        return False


def _check_extent(lo, hi, where: str, what: str, limit: float) -> None:
    size = np.asarray(hi, dtype=float)[:2] - np.asarray(lo, dtype=float)[:2]
    if not (size <= limit).all():
        raise WorldError(f"{where}: {what} spans {size[0]:.4g} x {size[1]:.4g} m (x, y), more than the "
                         f"{limit:g} m limit (set {MAX_EXTENT_ENV} to allow larger worlds)")


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(float(v))


def _numbers_or_none(value, n: int) -> list[float] | None:
    """``value`` as ``n`` finite floats, or None if it is not a list of ``n`` finite numbers."""
    try:
        if isinstance(value, list) and len(value) == n and all(_is_number(v) for v in value):
            return [float(v) for v in value]
    except OverflowError:  # an integer too large for a float
        pass
    return None


def _parse_bounds(value, path: Path, limit: float) -> np.ndarray:
    """``bounds`` ``[[x0, y0], [x1, y1]]`` (finite metres, x0 < x1, y0 < y1, within the size limit)."""
    rows = [_numbers_or_none(r, 2) for r in value] if isinstance(value, list) and len(value) == 2 else None
    if rows is None or None in rows or not (rows[0][0] < rows[1][0] and rows[0][1] < rows[1][1]):
        raise WorldError(f"{path}: 'bounds' must be [[x0, y0], [x1, y1]] with finite x0 < x1 and y0 < y1 "
                         f"(metres), got {echo(value)}")
    bounds = np.array(rows, dtype=float)
    _check_extent(bounds[0], bounds[1], str(path), "'bounds'", limit)
    return bounds


def load_mesh(path: Path, max_extent: float | None = None) -> trimesh.Trimesh:
    """Load one mesh file as a single world-frame Trimesh (scenes are flattened); checks finiteness
    and that it spans at most ``max_extent`` m in x and y (default :func:`max_extent_m`)."""
    limit = max_extent_m(max_extent)
    path = Path(path)
    try:
        is_file, is_dir = path.is_file(), path.is_dir()
    except OSError as exc:  # e.g. a name longer than the file system allows
        raise WorldError(unreadable(path, "mesh file", exc)) from None
    if not is_file:  # missing and unreadable files read the same: "PATH: cannot read mesh file (why)"
        raise WorldError(unreadable(path, "mesh file", IsADirectoryError() if is_dir else None))
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types on corrupt files
        raise WorldError(unreadable(path, "mesh file", exc)) from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise WorldError(f"{path}: no triangles in mesh")
    if not np.isfinite(mesh.vertices).all():
        raise WorldError(f"{path}: mesh has non-finite vertices")
    _check_extent(mesh.vertices.min(axis=0), mesh.vertices.max(axis=0), str(path), "the mesh", limit)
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


def load_world(path, max_extent: float | None = None) -> World:
    """Load a world folder (with ``world.json``), a ``world.json`` path, or a bare mesh file.

    ``max_extent``: largest x / y span (m) of the world and of each mesh (default :func:`max_extent_m`:
    ``$DEARLLAVA_MAX_WORLD_EXTENT_M`` or 2 km).
    """
    limit = max_extent_m(max_extent)
    path = Path(path)
    if path_exists(path) and path.is_dir():
        path = path / "world.json"
    if not path_exists(path):
        raise WorldError(f"{echo(str(path))}: not found")
    if path.suffix.lower() in MESH_SUFFIXES:
        mesh = load_mesh(path, limit)
        e = Entity(1, "object", mesh, color_rgb("light grey"), "", {})
        bounds = np.array([mesh.bounds[0, :2], mesh.bounds[1, :2]])
        return World(path.stem, _with_floor([e], bounds), bounds=bounds, meta={"source": str(path)})
    try:
        spec = json.loads(path.read_text())
    except OSError as exc:
        raise WorldError(unreadable(path, "world file", exc)) from None
    except json.JSONDecodeError as exc:
        raise WorldError(f"{path}: invalid JSON (line {exc.lineno}: {exc.msg})") from exc
    except (UnicodeDecodeError, RecursionError) as exc:
        why = "not UTF-8 text" if isinstance(exc, UnicodeDecodeError) else "JSON nested too deeply"
        raise WorldError(f"{path}: invalid JSON ({why})") from None
    if not isinstance(spec, dict) or spec.get("format") != FORMAT:
        got = spec.get("format") if isinstance(spec, dict) else type(spec).__name__
        raise WorldError(f"{path}: unknown format {echo(got)}; expected {FORMAT!r}")
    objects = spec.get("objects")
    if not isinstance(objects, list) or not objects:
        raise WorldError(f"{path}: 'objects' must be a non-empty list")
    for key, kind in (("meta", dict), ("class_names", list)):
        if spec.get(key) is not None and not isinstance(spec[key], kind):
            raise WorldError(f"{path}: '{key}' must be a JSON {'object' if kind is dict else 'list'}, "
                             f"got {echo(spec[key])}")
    if spec.get("class_names") is not None and not all(isinstance(c, str) for c in spec["class_names"]):
        raise WorldError(f"{path}: 'class_names' must be a list of strings, got {echo(spec['class_names'])}")
    entities = []
    used_ids = {o["id"] for o in objects if isinstance(o, dict) and isinstance(o.get("id"), int)}
    next_id = 1
    for k, obj in enumerate(objects):
        where = f"{path}: objects[{k}]"
        if not isinstance(obj, dict) or "mesh" not in obj:
            raise WorldError(f"{where}: needs a 'mesh' entry")
        mesh_path = contained_path(path.parent, obj["mesh"], "mesh", where, WorldError)  # no ../ or /abs
        mesh = load_mesh(mesh_path, limit)
        try:
            color = color_rgb(obj.get("color", [160, 160, 160]))
        except WorldError as exc:
            raise WorldError(f"{where}: {exc}") from exc
        except (TypeError, ValueError):  # e.g. a JSON object: not a name or [r, g, b]
            raise WorldError(f"{where}: colour must be a name or [r, g, b], got {echo(obj.get('color'))}") from None
        eid = obj.get("id")
        if eid is not None and (not isinstance(eid, int) or isinstance(eid, bool) or not 1 <= eid < 2**31):
            raise WorldError(f"{where}: 'id' must be an integer 1..{2**31 - 1}, got {echo(eid)}")
        attributes = obj.get("attributes")
        if attributes is not None and not isinstance(attributes, dict):
            raise WorldError(f"{where}: 'attributes' must be a JSON object, got {echo(attributes)}")
        if eid is None:
            while next_id in used_ids:
                next_id += 1
            eid, next_id = next_id, next_id + 1
            used_ids.add(eid)
        motion = None
        if obj.get("motion"):
            m = obj["motion"]
            points = m.get("points") if isinstance(m, dict) else None
            points = [_numbers_or_none(p, 2) for p in points] if isinstance(points, list) and points else None
            values = [m.get(key, default) for key, default in (("speed", 1.0), ("phase_m", 0.0), ("yaw0", 0.0))] \
                if isinstance(m, dict) else []
            values = _numbers_or_none(values, 3)
            if points is None or None in points or values is None:
                raise WorldError(f"{where}: bad 'motion': needs \"points\" [[x, y], ...] and finite \"speed\", "
                                 f"\"phase_m\", \"yaw0\"; got {echo(m)}")
            motion = WaypointLoop(np.asarray(points, float), *values)
        entities.append(Entity(eid, str(obj.get("class", "object")), mesh, color,
                               str(obj.get("description", "")), dict(attributes or {}), motion))
    bounds = spec.get("bounds")
    if bounds is not None:
        bounds = _parse_bounds(bounds, path, limit)
    else:
        static = [e.mesh.bounds for e in entities if not e.dynamic]
        if not static:
            raise WorldError(f"{path}: no static objects")
        b = np.array(static)
        bounds = np.array([b[:, 0, :2].min(axis=0), b[:, 1, :2].max(axis=0)])
        _check_extent(bounds[0], bounds[1], str(path), "the world (its static meshes)", limit)
    return World(str(spec.get("name", path.parent.name)), _with_floor(entities, bounds), bounds=bounds,
                 class_names=spec.get("class_names"), meta={"source": str(path), **(spec.get("meta") or {})})


def export_world(world: World, out_dir) -> Path:
    """Write ``world`` as ``out_dir/world.json`` plus one binary PLY per entity; returns the json path."""
    out = prepare_output_dir(out_dir)  # a file in the way: one-line ConfigError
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

    if path_exists(Path(str(spec))):
        if seed is not None:
            raise WorldError(f"{spec}: a seed only applies to built-in worlds")
        return load_world(spec)
    return build_world(str(spec), seed)
