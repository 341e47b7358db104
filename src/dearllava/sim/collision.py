"""Whole-footprint collision checking against an occupancy grid and moving discs (pedestrians).

Frames and units
----------------
* The occupancy grid is ``occupied[num_x, num_y]`` (x index first, as the cost maps), ``resolution``
  metres per cell, ``origin`` = world ``(x, y)`` of the **corner** of cell ``(0, 0)``; cell ``(i, j)``
  is the square ``origin + [i, i+1] x [j, j+1] * resolution``.
* Robot poses are :class:`dearllava.sim.robot.RobotState` (world frame); footprints are in the base
  frame. Dynamic obstacles are discs ``[N, 3]`` = world ``(x, y, radius)`` metres at a time ``t`` (s).
* Everything outside the grid counts as occupied (the world's border is a wall).

How a check works
-----------------
A Euclidean distance transform (scipy) of the free cells is computed once. A query first compares
the clearance at the robot centre with the footprint's inscribed / circumscribed radius (answering
most queries with one lookup), and only near obstacles tests the footprint exactly against the
occupied cell squares around it (separating-axis test of rectangle vs. square, or disc vs. square).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy import ndimage

from dearllava.sim.robot import DiscFootprint, Footprint, RectangleFootprint, RobotState
from dearllava.sim.world import OccupancyGrid

DynamicObstacles = Callable[[float], np.ndarray]
"""``f(time_s) -> [N, 3]`` world ``(x, y, radius)`` of moving discs (metres) at that time."""


def clearance_map(grid: OccupancyGrid) -> np.ndarray:
    """Distance (m) from each cell centre to the nearest occupied cell **square** (0 in occupied cells).

    Computed from the exact EDT between cell centres minus half a cell, which is exact along the grid
    axes and at most ``0.21 * resolution`` optimistic along diagonals (1 cm at 5 cm cells). The grid is
    padded by one occupied cell so that the border counts as a wall.
    """
    padded = np.pad(grid.occupied, 1, constant_values=True)
    if padded.all():
        return np.zeros(grid.occupied.shape, dtype=np.float32)
    edt = ndimage.distance_transform_edt(~padded)[1:-1, 1:-1] * grid.resolution
    return np.maximum(edt - 0.5 * grid.resolution, 0.0).astype(np.float32)


class CollisionChecker:
    """Footprint collision queries for one world.

    Args:
        grid: static occupancy (world frame).
        dynamic: optional ``f(time_s) -> [N, 3]`` moving discs (pedestrians), see :data:`DynamicObstacles`;
            e.g. ``world.pedestrian_discs``.
    """

    @classmethod
    def for_world(cls, world, resolution: float = 0.05, z_min: float = 0.1, z_max: float = 1.5) -> CollisionChecker:
        """Checker of a :class:`dearllava.sim.world.World`: static occupancy of the height band
        ``[z_min, z_max]`` (m) at ``resolution`` (m) plus the world's walking pedestrians."""
        grid = world.occupancy(resolution=resolution, z_min=z_min, z_max=z_max)
        dynamic = world.pedestrian_discs if world.dynamic_entities else None
        return cls(grid, dynamic)


    def __init__(self, grid: OccupancyGrid, dynamic: DynamicObstacles | None = None) -> None:
        self.grid = grid
        self.dynamic = dynamic
        self.clearance = clearance_map(grid)
        res = grid.resolution
        # A query point is at most res/sqrt(2) from its cell centre, and the clearance map is at
        # most 0.21 res optimistic: margins for the quick accept / reject tests.
        self._free_slack = res
        self._hit_slack = res / math.sqrt(2.0)

    # ------------------------------------------------------------------ static
    def clearance_at(self, xy: np.ndarray) -> np.ndarray:
        """Clearance (m) of the cell containing each world point ``[..., 2]`` (0 outside the grid)."""
        ij = self.grid.world_to_index(np.asarray(xy, dtype=np.float64)[..., :2])
        nx, ny = self.grid.occupied.shape
        inside = (ij[..., 0] >= 0) & (ij[..., 0] < nx) & (ij[..., 1] >= 0) & (ij[..., 1] < ny)
        out = np.zeros(ij.shape[:-1], dtype=np.float32)
        out[inside] = self.clearance[ij[inside][:, 0], ij[inside][:, 1]]
        return out

    def _occupied_near(self, x: float, y: float, radius: float) -> np.ndarray:
        """World centres ``[N, 2]`` of occupied (or out-of-grid) cells within a square of half-size radius."""
        g = self.grid
        res = g.resolution
        i0, j0 = np.floor((np.array([x, y]) - radius - np.asarray(g.origin)) / res).astype(int) - 1
        i1, j1 = np.floor((np.array([x, y]) + radius - np.asarray(g.origin)) / res).astype(int) + 2
        ii = np.arange(i0, i1)
        jj = np.arange(j0, j1)
        nx, ny = g.occupied.shape
        vi = (ii >= 0) & (ii < nx)
        vj = (jj >= 0) & (jj < ny)
        window = np.ones((ii.size, jj.size), dtype=bool)  # outside the grid: occupied
        if vi.any() and vj.any():
            window[np.ix_(vi, vj)] = g.occupied[np.ix_(ii[vi], jj[vj])]
        a, b = np.nonzero(window)
        return np.stack(
            [g.origin[0] + (ii[a] + 0.5) * res, g.origin[1] + (jj[b] + 0.5) * res], axis=-1
        )

    def static_collision(self, state: RobotState, footprint: Footprint) -> bool:
        """True if the footprint at ``state`` (world) overlaps or touches an occupied cell square."""
        c = float(self.clearance_at(np.array([state.x, state.y])))
        outer, inner = self._origin_radii(footprint)
        if c - self._free_slack > outer:
            return False
        if c + self._hit_slack < inner:
            return True
        h = 0.5 * self.grid.resolution
        centres = self._occupied_near(state.x, state.y, outer + self.grid.resolution)
        if centres.size == 0:
            return False
        if isinstance(footprint, DiscFootprint):
            d = np.maximum(np.abs(centres - [state.x, state.y]) - h, 0.0)
            return bool((np.hypot(d[:, 0], d[:, 1]) <= footprint.radius).any())
        return bool(_rect_overlaps_squares(state, footprint, centres, h).any())

    @staticmethod
    def _origin_radii(footprint: Footprint) -> tuple[float, float]:
        """(radius around the base origin containing the footprint, radius of a disc around the
        base origin that lies inside it)."""
        if isinstance(footprint, DiscFootprint):
            return footprint.radius, footprint.radius
        inner = max(0.0, min(0.5 * footprint.length - abs(footprint.center_x), 0.5 * footprint.width))
        return footprint.circumscribed_radius, inner

    # ----------------------------------------------------------------- dynamic
    def dynamic_collision(self, state: RobotState, footprint: Footprint, time_s: float) -> bool:
        """True if the footprint overlaps a moving disc (pedestrian) at ``time_s`` seconds."""
        if self.dynamic is None:
            return False
        discs = np.asarray(self.dynamic(time_s), dtype=np.float64).reshape(-1, 3)
        if discs.size == 0:
            return False
        local = state.to_base(discs[:, :2])
        if isinstance(footprint, DiscFootprint):
            return bool((np.hypot(local[:, 0], local[:, 1]) <= footprint.radius + discs[:, 2]).any())
        dx = np.maximum(np.abs(local[:, 0] - footprint.center_x) - 0.5 * footprint.length, 0.0)
        dy = np.maximum(np.abs(local[:, 1]) - 0.5 * footprint.width, 0.0)
        return bool((np.hypot(dx, dy) <= discs[:, 2]).any())

    def collides(self, state: RobotState, footprint: Footprint, time_s: float = 0.0) -> bool:
        """Static or dynamic collision of the whole footprint at ``state`` (world) and ``time_s`` (s)."""
        return self.static_collision(state, footprint) or self.dynamic_collision(state, footprint, time_s)


def _rect_overlaps_squares(
    state: RobotState, rect: RectangleFootprint, centres: np.ndarray, half: float
) -> np.ndarray:
    """Separating-axis test of the rotated footprint rectangle against axis-aligned squares.

    ``centres [N, 2]`` world square centres, ``half`` their half side (m). Touching counts as overlap.
    Hand-written (4 axes, vectorised) because no installed library offers a batched polygon test
    that is cheaper than this.
    """
    c, s = abs(math.cos(state.yaw)), abs(math.sin(state.yaw))
    hl, hw = 0.5 * rect.length, 0.5 * rect.width
    # rectangle centre in the world
    rcx = state.x + math.cos(state.yaw) * rect.center_x
    rcy = state.y + math.sin(state.yaw) * rect.center_x
    # axes of the rectangle (robot frame)
    local = RobotState(rcx, rcy, state.yaw).to_base(centres)
    sq_extent = half * (c + s)  # square's half extent along a rotated axis
    on_robot_axes = (np.abs(local[:, 0]) <= hl + sq_extent) & (np.abs(local[:, 1]) <= hw + sq_extent)
    # axes of the squares (world)
    ex = hl * c + hw * s
    ey = hl * s + hw * c
    on_world_axes = (np.abs(centres[:, 0] - rcx) <= ex + half) & (np.abs(centres[:, 1] - rcy) <= ey + half)
    return on_robot_axes & on_world_axes
