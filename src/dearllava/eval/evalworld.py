"""One world prepared for evaluation: occupancy, clearance map, collision checker, geodesic fields.

Frames and units: world frame, metres; grids as in :mod:`dearllava.eval.geodesic`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dearllava.errors import UnreachableGoalError, WorldError, echo
from dearllava.eval.geodesic import GeodesicField, geodesic_field, inflated_free_space
from dearllava.sim.collision import CollisionChecker
from dearllava.sim.robot import RobotConfig, RobotState


@dataclass
class EvalWorldConfig:
    """How a world is turned into maps for evaluation.

    Attributes:
        resolution: occupancy / geodesic grid cell size (m); 5 cm keeps collision and path lengths exact
            to about a centimetre.
        z_min, z_max: obstacle height band (m) for the occupancy grid: everything the robot body
            (Hunter SE with its camera mast) could hit; table tops above ``z_max`` do not block.
        padding: grid margin around the world's bounds (m).
    """

    resolution: float = 0.05
    z_min: float = 0.1
    z_max: float = 1.5
    padding: float = 0.0


def open_world(spec: str | os.PathLike, base_dir: str | os.PathLike | None = None):
    """A :class:`dearllava.sim.world.World` from ``"<family>:<seed>"`` or a world folder / mesh file.

    A relative folder path is resolved against ``base_dir`` (the scenario file's folder) first.
    """
    from dearllava.sim.worldio import load_world, path_exists

    text = str(spec)
    path = Path(text)
    if base_dir is not None and not path.is_absolute() and path_exists(Path(base_dir) / path):
        path = Path(base_dir) / path
    if path_exists(path):
        return load_world(path)
    if ":" in text:
        from dearllava.sim.generators import build_world

        return build_world(text)
    raise WorldError(f"world {echo(text)}: neither '<family>:<seed>' nor an existing world folder or mesh file")


class EvalWorld:
    """Maps of one world for closed-loop evaluation.

    Args:
        world: a :class:`dearllava.sim.world.World`.
        spec: how to rebuild it (``"indoor:1000"`` or a folder), recorded in results.
        config: :class:`EvalWorldConfig`.
    """

    def __init__(self, world, spec: str | None = None, config: EvalWorldConfig | None = None) -> None:
        self.world = world
        self.spec = spec or getattr(world, "name", "world")
        self.config = config or EvalWorldConfig()
        c = self.config
        grid = world.occupancy(resolution=c.resolution, z_min=c.z_min, z_max=c.z_max, padding=c.padding)
        dynamic = world.pedestrian_discs if world.dynamic_entities else None
        self.checker = CollisionChecker(grid, dynamic)
        self._free: dict[float, np.ndarray] = {}

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_free"] = {}
        return state

    @property
    def grid(self):
        return self.checker.grid

    @property
    def origin(self) -> np.ndarray:
        return np.asarray(self.grid.origin, dtype=np.float64)

    @property
    def resolution(self) -> float:
        return float(self.grid.resolution)

    def free(self, radius: float) -> np.ndarray:
        """Free cells for a robot of ``radius`` m (centre keeps more than ``radius`` to obstacles)."""
        key = round(float(radius), 6)
        if key not in self._free:
            self._free[key] = inflated_free_space(self.checker.clearance, key)
        return self._free[key]

    def field(self, goal_xy, radius: float, max_distance: float | None = None) -> GeodesicField:
        """Geodesic distance field (m) to ``goal_xy`` (world) on the free space inflated by ``radius``."""
        return geodesic_field(self.free(radius), self.origin, self.resolution, goal_xy, max_distance)

    def _ellipse_box(self, s: np.ndarray, g: np.ndarray, L: float) -> tuple[np.ndarray, np.ndarray]:
        """Cell index range ``[lo, hi)`` of the bounding box of the ellipse with foci s, g and major axis L."""
        d = float(np.hypot(*(s - g)))
        a = L / 2
        b = math.sqrt(max(a * a - (d / 2) ** 2, 0.0))
        c, sn = ((s - g) / d) if d > 1e-9 else (1.0, 0.0)
        half = np.array([math.hypot(a * c, b * sn), math.hypot(a * sn, b * c)]) + 2 * self.resolution
        centre = (s + g) / 2
        shape = self.checker.clearance.shape
        lo = np.maximum(np.floor((centre - half - self.origin) / self.resolution).astype(int), 0)
        hi = np.minimum(np.ceil((centre + half - self.origin) / self.resolution).astype(int), shape)
        return lo, hi

    def clearance_field(self, start_xy, goal_xy, radius: float, margin: float) -> GeodesicField:
        """Travel-time field to ``goal_xy`` on the free space inflated by ``radius`` with speed rising
        linearly from 5 % at the inflated border to 100 % at ``margin`` metres further away: its
        descent paths keep clear of obstacles and run through the middle of doors (for the oracle;
        values are times, not path lengths). Cropped like :meth:`field_covering`, full map if needed."""
        s = np.asarray(start_xy, float)[:2]
        g = np.asarray(goal_xy, float)[:2]
        free = self.free(radius)
        speed = np.clip((self.checker.clearance - radius) / max(margin, 1e-6), 0.05, 1.0)
        lo, hi = self._ellipse_box(s, g, 1.6 * float(np.hypot(*(s - g))) + 6.0)
        if np.all(hi - lo >= 2) and np.prod(hi - lo) < 0.8 * free.size:
            try:
                sub = geodesic_field(free[lo[0]:hi[0], lo[1]:hi[1]], self.origin + lo * self.resolution,
                                     self.resolution, g, speed=speed[lo[0]:hi[0], lo[1]:hi[1]])
                if math.isfinite(sub.distance_at(s)):
                    return sub
            except UnreachableGoalError:
                pass
        return geodesic_field(free, self.origin, self.resolution, g, speed=speed)

    def field_covering(self, start_xy, goal_xy, radius: float) -> GeodesicField:
        """Field to ``goal_xy`` that is exact at ``start_xy`` (and along the shortest path).

        Speed-up (fast marching costs ~0.3 s on a 40 x 40 m map at 5 cm): any path of length <= L
        from start to goal lies inside the ellipse with foci start and goal and major axis L, so the
        march first runs on that ellipse's bounding box with ``L = 1.4 d + 4 m`` (d: straight
        distance). A start value <= L is then exact; otherwise the full map is marched, so the answer
        never depends on the crop.
        """
        s = np.asarray(start_xy, float)[:2]
        g = np.asarray(goal_xy, float)[:2]
        L = 1.4 * float(np.hypot(*(s - g))) + 4.0
        free = self.free(radius)
        lo, hi = self._ellipse_box(s, g, L)
        if np.all(hi - lo >= 2) and np.prod(hi - lo) < 0.8 * free.size:
            try:
                sub = geodesic_field(free[lo[0]:hi[0], lo[1]:hi[1]], self.origin + lo * self.resolution,
                                     self.resolution, g)
                if sub.distance_at(s) <= L:
                    return sub
            except UnreachableGoalError:
                pass
        return self.field(goal_xy, radius)

    def shortest_path(self, start_xy, goal_xy, radius: float) -> float:
        """Geodesic length p (m) from start to goal (world xy) for a robot of ``radius`` metres.

        Raises:
            UnreachableGoalError: goal inside an obstacle or not connected to the start.
        """
        d = self.field_covering(start_xy, goal_xy, radius).distance_at(start_xy)
        if not math.isfinite(d):
            raise UnreachableGoalError(
                f"goal {np.round(np.asarray(goal_xy, float)[:2], 3).tolist()} is unreachable from start "
                f"{np.round(np.asarray(start_xy, float)[:2], 3).tolist()} (robot radius {radius} m)"
            )
        return d

    def start_collides(self, start: RobotState, robot: RobotConfig) -> bool:
        """True if the robot's footprint at ``start`` (world) overlaps a static obstacle or a pedestrian at t = 0."""
        return self.checker.collides(start, robot.footprint, 0.0)
