"""World model of the built-in simulator: semantic entities with triangle meshes, static or walking.

Frames and units: the ``world`` frame (z up, metres, floor at z = 0). Static entity meshes are stored in
the world frame. A dynamic entity (a pedestrian) stores its mesh in its own frame (feet at the origin,
facing +x) together with a :class:`WaypointLoop`; ``entity.mesh_at(t)`` gives the world-frame mesh at
time ``t`` seconds.

Quick use::

    b = WorldBuilder("boxes", bounds=((0, 0), (10, 10)))
    b.add_box("box", (5, 5), (1, 1, 1), color="red", description="the red box")
    world = b.build()
    grid = world.occupancy(resolution=0.1)          # OccupancyGrid(occupied[nx, ny], origin, resolution)
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import trimesh

from dearllava.errors import WorldError, echo
from dearllava.sim import primitives as prim

# Class ids are stable across worlds: index into CLASS_NAMES (0 = background / no hit). Classes a
# user world introduces are appended per world (see World.class_names).
CLASS_NAMES: tuple[str, ...] = (
    "background", "floor", "wall", "door", "window", "pillar", "desk", "table", "chair", "shelf", "box",
    "cabinet", "rack", "pallet", "tree", "bush", "rock", "building", "tower", "bench", "lamp", "car",
    "barrier", "person", "ceiling", "object",
)

# Named colours (sRGB 0..255) used for attributes and grounding ("the red box").
COLORS: dict[str, tuple[int, int, int]] = {
    "red": (200, 40, 40), "green": (50, 160, 60), "blue": (40, 80, 200), "yellow": (230, 200, 40),
    "orange": (235, 130, 30), "purple": (130, 60, 170), "white": (235, 235, 235), "black": (35, 35, 35),
    "grey": (128, 128, 128), "brown": (120, 80, 45), "beige": (210, 195, 160), "pink": (230, 130, 170),
    "cyan": (60, 190, 200), "dark green": (30, 90, 40), "light grey": (190, 190, 190),
}


def color_rgb(color) -> tuple[int, int, int]:
    """A colour name from :data:`COLORS` or an (r, g, b) triple (0..255, or 0..1 floats) -> ints 0..255."""
    if isinstance(color, str):
        if color not in COLORS:
            raise WorldError(f"unknown colour name {echo(color)}; known: {sorted(COLORS)}")
        return COLORS[color]
    c = np.asarray(color, dtype=float).reshape(-1)
    if c.shape[0] < 3 or not np.isfinite(c[:3]).all():
        raise WorldError(f"colour must be a name or [r, g, b], got {echo(color)}")
    c = c[:3]
    if c.max() <= 1.0:
        c = c * 255.0
    return tuple(int(v) for v in np.clip(np.round(c), 0, 255))


def color_name(rgb) -> str:
    """Nearest named colour of an RGB triple (for descriptions of user objects)."""
    c = np.asarray(rgb, dtype=float)
    return min(COLORS, key=lambda k: float(((np.asarray(COLORS[k]) - c) ** 2).sum()))


@dataclass
class WaypointLoop:
    """A pedestrian's walk: constant ``speed`` (m/s) along the closed polyline ``points`` [N, 2] (world xy).

    ``phase_m`` offsets the start along the loop (metres). Heading follows the current segment.
    With one point (or speed 0) the person stands still at ``points[0]`` facing ``yaw0``.
    """

    points: np.ndarray
    speed: float = 1.0
    phase_m: float = 0.0
    yaw0: float = 0.0

    def __post_init__(self) -> None:
        self.points = np.asarray(self.points, dtype=float).reshape(-1, 2)
        if len(self.points) == 0 or not np.isfinite(self.points).all():
            raise WorldError("WaypointLoop needs at least one finite waypoint")
        closed = np.vstack([self.points, self.points[:1]])
        self._seg = np.diff(closed, axis=0)
        self._len = np.linalg.norm(self._seg, axis=1)
        self._cum = np.concatenate([[0.0], np.cumsum(self._len)])

    @property
    def length(self) -> float:
        """Loop length in metres."""
        return float(self._cum[-1])

    def pose_at(self, time_s: float) -> tuple[float, float, float]:
        """World ``(x, y, yaw)`` (metres, radians) at ``time_s`` seconds."""
        if self.length <= 1e-9 or self.speed == 0.0:
            return float(self.points[0, 0]), float(self.points[0, 1]), float(self.yaw0)
        s = (self.phase_m + self.speed * float(time_s)) % self.length
        k = int(np.searchsorted(self._cum, s, side="right") - 1)
        k = min(max(k, 0), len(self._len) - 1)
        while self._len[k] <= 1e-9:
            k = (k + 1) % len(self._len)
        f = (s - self._cum[k]) / self._len[k]
        p = self.points[k] + f * self._seg[k]
        return float(p[0]), float(p[1]), float(np.arctan2(self._seg[k, 1], self._seg[k, 0]))

    def transform_at(self, time_s: float) -> np.ndarray:
        """``T_world_person`` 4x4 at ``time_s``."""
        x, y, yaw = self.pose_at(time_s)
        c, s = np.cos(yaw), np.sin(yaw)
        T = np.eye(4)
        T[:2, :2] = [[c, -s], [s, c]]
        T[0, 3], T[1, 3] = x, y
        return T


@dataclass
class Entity:
    """One semantic object of a world.

    Attributes:
        id: instance id >= 1 (0 is "no hit" in instance images); unique within a world.
        cls: class name (see :data:`CLASS_NAMES`; other names allowed for user worlds).
        mesh: trimesh, world frame for static entities; the entity's own frame if ``motion`` is set.
        color: (r, g, b) 0..255.
        description: natural-language description ("the person sitting at the desk").
        attributes: free-form dict, e.g. ``{"color": "red", "pose": "sitting", "relation": "at the desk"}``.
        motion: :class:`WaypointLoop` for a walking pedestrian; None for static entities.
    """

    id: int
    cls: str
    mesh: trimesh.Trimesh
    color: tuple[int, int, int] = (128, 128, 128)
    description: str = ""
    attributes: dict = field(default_factory=dict)
    motion: WaypointLoop | None = None

    @property
    def dynamic(self) -> bool:
        return self.motion is not None

    def transform_at(self, time_s: float = 0.0) -> np.ndarray:
        """``T_world_entity`` at ``time_s`` (identity for static entities)."""
        return np.eye(4) if self.motion is None else self.motion.transform_at(time_s)

    def mesh_at(self, time_s: float = 0.0) -> trimesh.Trimesh:
        """World-frame mesh at ``time_s`` seconds (the stored mesh itself for static entities)."""
        if self.motion is None:
            return self.mesh
        return self.mesh.copy().apply_transform(self.motion.transform_at(time_s))

    def position_at(self, time_s: float = 0.0) -> np.ndarray:
        """World-frame ``[x, y, z]`` of the entity's reference point: mesh bbox centre (dynamic: at t)."""
        if self.motion is None:
            return np.asarray(self.mesh.bounds.mean(axis=0), dtype=float)
        local = self.mesh.bounds.mean(axis=0)
        T = self.motion.transform_at(time_s)
        return T[:3, :3] @ local + T[:3, 3]


@dataclass
class OccupancyGrid:
    """Boolean obstacle grid in the CostMap convention.

    ``occupied[i, j]`` (x index first) covers world ``origin + [i, j] * resolution`` to
    ``origin + [i + 1, j + 1] * resolution``; ``origin`` is the world xy of the corner of cell (0, 0).
    """

    occupied: np.ndarray
    origin: np.ndarray
    resolution: float

    def world_to_index(self, xy) -> np.ndarray:
        """World xy ``[..., 2]`` metres -> integer cell indices ``[..., 2]`` (may be out of range)."""
        return np.floor((np.asarray(xy, dtype=float) - self.origin) / self.resolution).astype(np.int64)

    def index_to_world(self, ij) -> np.ndarray:
        """Cell indices ``[..., 2]`` -> world xy of the cell centres."""
        return self.origin + (np.asarray(ij, dtype=float) + 0.5) * self.resolution

    def is_occupied(self, xy) -> np.ndarray:
        """True where ``xy`` [..., 2] lies in an occupied cell or outside the grid."""
        ij = self.world_to_index(xy)
        nx, ny = self.occupied.shape
        inside = (ij[..., 0] >= 0) & (ij[..., 0] < nx) & (ij[..., 1] >= 0) & (ij[..., 1] < ny)
        out = np.ones(ij.shape[:-1], dtype=bool)
        out[inside] = self.occupied[ij[..., 0][inside], ij[..., 1][inside]]
        return out


class World:
    """A set of entities plus the floor area ``bounds``.

    Args:
        name: e.g. ``"indoor:3"`` or a folder name.
        entities: list of :class:`Entity` (ids unique, >= 1).
        bounds: ``[[xmin, ymin], [xmax, ymax]]`` world metres of the navigable area; None -> xy extent
            of all static meshes.
        class_names: class-id table; defaults to :data:`CLASS_NAMES` plus any extra classes used.
        meta: free-form dict (generator name, seed, ...).
    """

    def __init__(self, name: str, entities: list[Entity], bounds=None, class_names=None, meta=None):
        self.name = name
        self.entities = list(entities)
        ids = [e.id for e in self.entities]
        if len(set(ids)) != len(ids) or any(i < 1 for i in ids):
            raise WorldError(f"world {name!r}: entity ids must be unique and >= 1")
        names = list(class_names) if class_names is not None else list(CLASS_NAMES)
        for e in self.entities:
            if e.cls not in names:
                names.append(e.cls)
        self.class_names: tuple[str, ...] = tuple(names)
        self.meta = dict(meta or {})
        if bounds is None:
            static = [e.mesh for e in self.entities if not e.dynamic]
            if not static:
                raise WorldError(f"world {name!r} has no static geometry to take bounds from")
            b = np.array([m.bounds for m in static])
            bounds = [b[:, 0, :2].min(axis=0), b[:, 1, :2].max(axis=0)]
        self.bounds = np.asarray(bounds, dtype=float).reshape(2, 2)
        self._occ_cache: dict = {}

    # --- queries ---------------------------------------------------------------------------------
    def __repr__(self) -> str:
        return f"World({self.name!r}, {len(self.entities)} entities, bounds={self.bounds.tolist()})"

    @property
    def static_entities(self) -> list[Entity]:
        return [e for e in self.entities if not e.dynamic]

    @property
    def dynamic_entities(self) -> list[Entity]:
        return [e for e in self.entities if e.dynamic]

    def class_id(self, cls: str) -> int:
        """Integer id of a class name in this world's class table."""
        return self.class_names.index(cls)

    def entity(self, entity_id: int) -> Entity:
        for e in self.entities:
            if e.id == entity_id:
                return e
        raise KeyError(entity_id)

    def of_class(self, cls: str) -> list[Entity]:
        return [e for e in self.entities if e.cls == cls]

    def at_time(self, time_s: float) -> list[tuple[Entity, trimesh.Trimesh]]:
        """``[(entity, world-frame mesh at time_s)]`` for every entity (static ones unchanged)."""
        return [(e, e.mesh_at(time_s)) for e in self.entities]

    def pedestrian_discs(self, time_s: float) -> np.ndarray:
        """Walking people at ``time_s`` as discs ``[N, 3]`` = (x, y, radius) world metres (for collision)."""
        rows = []
        for e in self.dynamic_entities:
            x, y, _ = e.motion.pose_at(time_s)
            ext = e.mesh.bounds
            r = float(np.linalg.norm(np.maximum(np.abs(ext[0, :2]), np.abs(ext[1, :2]))))
            rows.append((x, y, r))
        return np.asarray(rows, dtype=float).reshape(-1, 3)

    # --- maps ------------------------------------------------------------------------------------
    def occupancy(
        self,
        resolution: float = 0.1,
        z_min: float = 0.1,
        z_max: float = 1.5,
        time_s: float | None = None,
        ignore_classes: Iterable[str] = ("floor", "ceiling"),
        padding: float = 0.0,
    ) -> OccupancyGrid:
        """Rasterise the obstacles between heights ``z_min`` and ``z_max`` (m) onto an xy grid.

        The grid spans ``bounds`` grown by ``padding`` metres, ``resolution`` m per cell. A cell is
        occupied when any mesh surface in the height band lies over it, or its centre is inside a
        closed mesh in the band. Dynamic entities are included only when ``time_s`` is given (their
        pose at that time). Static-only grids are cached.
        """
        from dearllava.sim.occupancy import rasterize_meshes

        if resolution <= 0 or z_max <= z_min:
            raise WorldError(f"bad occupancy parameters: resolution={resolution}, z band [{z_min}, {z_max}]")
        ignore = tuple(ignore_classes)
        key = (float(resolution), float(z_min), float(z_max), ignore, float(padding))
        if time_s is None and key in self._occ_cache:
            g = self._occ_cache[key]
            return OccupancyGrid(g.occupied.copy(), g.origin.copy(), g.resolution)
        origin = self.bounds[0] - padding
        size = self.bounds[1] - self.bounds[0] + 2 * padding
        shape = tuple(int(v) for v in np.maximum(np.ceil(size / resolution - 1e-9), 1))
        meshes = [e.mesh for e in self.static_entities if e.cls not in ignore]
        occ = rasterize_meshes(meshes, origin, resolution, shape, z_min, z_max)
        grid = OccupancyGrid(occ, np.asarray(origin, dtype=float), float(resolution))
        if time_s is None:
            self._occ_cache[key] = OccupancyGrid(occ.copy(), grid.origin.copy(), grid.resolution)
            return grid
        dyn = [e.mesh_at(time_s) for e in self.dynamic_entities if e.cls not in ignore]
        if dyn:
            grid.occupied |= rasterize_meshes(dyn, origin, resolution, shape, z_min, z_max)
        return grid

    def costmap(self, config=None, padding: float = 1.0):
        """Static ESDF cost map (world frame) via ``dearllava.costmap.costmap_from_occupancy``.

        Obstacles are the static meshes between ``config.ground_z + config.obstacle_z_min`` and
        ``ground_z + obstacle_z_max`` (iPlanner's band), at ``config.resolution``; the grid spans
        ``bounds`` grown by ``padding`` m.
        """
        from dearllava.costmap import CostMapConfig, costmap_from_occupancy

        config = config or CostMapConfig()
        grid = self.occupancy(resolution=config.resolution, padding=padding,
                              z_min=config.ground_z + config.obstacle_z_min,
                              z_max=config.ground_z + config.obstacle_z_max)
        return costmap_from_occupancy(grid.occupied, tuple(grid.origin), grid.resolution, config)


class WorldBuilder:
    """Incremental construction of a :class:`World` (used by the generators; handy in tests).

    Every ``add_*`` takes world-frame positions in metres and returns the new :class:`Entity`.
    ``color`` is a name from :data:`COLORS` or an RGB triple; a colour name is stored in
    ``attributes["color"]``.
    """

    def __init__(self, name: str, bounds, floor: bool = True, floor_color="light grey", meta=None):
        self.name = name
        self.bounds = np.asarray(bounds, dtype=float).reshape(2, 2)
        self.entities: list[Entity] = []
        self.meta = dict(meta or {})
        if floor:
            (x0, y0), (x1, y1) = self.bounds
            m = 1.0
            self.add_mesh("floor", prim.box(((x0 + x1) / 2, (y0 + y1) / 2, -0.05),
                                            (x1 - x0 + 2 * m, y1 - y0 + 2 * m, 0.1)),
                          color=floor_color, description="the floor")

    def add_mesh(self, cls: str, mesh: trimesh.Trimesh, color="grey", description: str = "",
                 attributes: dict | None = None, motion: WaypointLoop | None = None) -> Entity:
        attrs = dict(attributes or {})
        if isinstance(color, str):
            attrs.setdefault("color", color)
        e = Entity(id=len(self.entities) + 1, cls=cls, mesh=mesh, color=color_rgb(color),
                   description=description, attributes=attrs, motion=motion)
        self.entities.append(e)
        return e

    def add_box(self, cls: str, xy, size, yaw: float = 0.0, z0: float = 0.0, **kw) -> Entity:
        """Box of ``size`` = (sx, sy, sz) m standing at height ``z0`` centred on ``xy``."""
        return self.add_mesh(cls, prim.box_on_floor(xy, size, yaw, z0), **kw)

    def add_cylinder(self, cls: str, xy, radius: float, height: float, **kw) -> Entity:
        return self.add_mesh(cls, prim.cylinder(xy, radius, height, sections=24), **kw)

    def add_wall(self, p0, p1, thickness: float = 0.15, height: float = 2.5, cls: str = "wall", **kw) -> Entity:
        """Straight wall segment from xy ``p0`` to ``p1`` (centre line)."""
        p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
        d = p1 - p0
        L = float(np.linalg.norm(d))
        kw.setdefault("color", "beige")
        kw.setdefault("description", "a wall")
        return self.add_box(cls, (p0 + p1) / 2, (L + thickness, thickness, height),
                            yaw=float(np.arctan2(d[1], d[0])), **kw)

    def add_person(self, xy, yaw: float = 0.0, pose: str = "standing", motion: WaypointLoop | None = None,
                   color="blue", description: str = "", attributes: dict | None = None,
                   height: float = 1.75, skin=None) -> Entity:
        """A person (``pose`` standing / sitting / lying). With ``motion`` the person walks (dynamic).

        ``color`` (a name or RGB) is the shirt's, the colour a query names ("person in blue"). The head and
        bare forearms are in ``skin`` (a name or RGB; default one of :data:`~dearllava.sim.primitives.SKIN_TONES`),
        the legs in one of :data:`~dearllava.sim.primitives.TROUSER_COLOURS`; the defaults are picked by the
        person's entity id, so a world looks the same every time it is built. These colours are the mesh's face
        colours, drawn only by ``Renderer(mesh_colours=True)``."""
        attrs = {"pose": pose, **(attributes or {})}
        eid = len(self.entities) + 1  # the id add_mesh gives it
        tone = prim.SKIN_TONES[eid % len(prim.SKIN_TONES)] if skin is None else color_rgb(skin)
        local = prim.person(pose, height, clothes=color_rgb(color), skin=tone,
                            trousers=prim.TROUSER_COLOURS[(eid // len(prim.SKIN_TONES)) % len(prim.TROUSER_COLOURS)])
        if motion is None:
            c, s = np.cos(yaw), np.sin(yaw)
            T = np.eye(4)
            T[:2, :2] = [[c, -s], [s, c]]
            T[:2, 3] = xy
            mesh = local.apply_transform(T)
        else:
            mesh = local
        return self.add_mesh("person", mesh, color=color, description=description or f"a {pose} person",
                             attributes=attrs, motion=motion)

    def build(self) -> World:
        return World(self.name, self.entities, bounds=self.bounds, meta=self.meta)


def boxes_world(boxes, bounds, name: str = "boxes") -> World:
    """Trivial world: a floor plus axis-aligned boxes ``[(cx, cy, sx, sy, sz), ...]`` (metres)."""
    b = WorldBuilder(name, bounds)
    for k, (cx, cy, sx, sy, sz) in enumerate(boxes):
        b.add_box("box", (cx, cy), (sx, sy, sz), color="grey", description=f"box {k}")
    return b.build()
