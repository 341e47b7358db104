"""Navigable free space of a world: clearance-inflated, connected (world frame, metres).

The simulator's own lightweight helpers for sampling start/goal points and routes; the evaluator's
geodesics (fast marching) live in ``eval/``, which the simulator must not import.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from dearllava.errors import WorldError
from dearllava.sim.world import OccupancyGrid, World


def clearance_map(grid: OccupancyGrid) -> np.ndarray:
    """Distance (m) from each cell centre to the nearest occupied cell or the grid border."""
    occ = np.pad(grid.occupied, 1, constant_values=True)
    return (ndimage.distance_transform_edt(~occ) * grid.resolution)[1:-1, 1:-1]


def navigable_mask(world: World, clearance: float = 0.5, resolution: float = 0.1,
                   z_min: float = 0.1, z_max: float = 1.5) -> tuple[np.ndarray, OccupancyGrid]:
    """Cells whose centre is more than ``clearance`` m from any static obstacle, restricted to the
    largest 8-connected component. Returns ``(mask [nx, ny] bool, occupancy grid)``."""
    grid = world.occupancy(resolution=resolution, z_min=z_min, z_max=z_max)
    free = clearance_map(grid) > clearance
    labels, n = ndimage.label(free, structure=np.ones((3, 3), bool))
    if n == 0:
        raise WorldError(f"world {world.name!r} has no free space with {clearance} m clearance")
    sizes = np.bincount(labels.ravel())[1:]
    return labels == (int(np.argmax(sizes)) + 1), grid


def sample_free_points(world: World, n: int, rng: np.random.Generator, clearance: float = 0.5,
                       resolution: float = 0.1) -> np.ndarray:
    """``[n, 2]`` world xy points uniformly over the navigable mask (jittered within their cell)."""
    mask, grid = navigable_mask(world, clearance, resolution)
    ij = np.argwhere(mask)
    pick = ij[rng.integers(0, len(ij), size=n)]
    jitter = rng.uniform(-0.4, 0.4, size=(n, 2)) * grid.resolution
    return grid.index_to_world(pick) + jitter
