"""Clearance-aware random routes on a world's navigable grid (world frame, metres).

A small Dijkstra planner on the 8-connected navigable mask (``scipy.sparse.csgraph``) whose edge weights
grow near obstacles, so routes keep to the middle of corridors. Only for data collection; the
evaluator's any-angle geodesics live in ``eval/``.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from dearllava.errors import WorldError
from dearllava.sim.freespace import clearance_map, navigable_mask
from dearllava.sim.world import World


class RoutePlanner:
    """Shortest clearance-weighted grid paths inside ``navigable_mask(world, clearance)``.

    Args:
        clearance: minimum distance (m) from route points to static obstacles.
        resolution: grid cell size (m).
        centre_weight: extra cost per metre near walls: weight = 1 + centre_weight / clearance_at_cell.
    """

    def __init__(self, world: World, clearance: float = 0.6, resolution: float = 0.1, centre_weight: float = 0.5):
        self.mask, self.grid = navigable_mask(world, clearance, resolution)
        dist = clearance_map(self.grid)
        self.cells = np.argwhere(self.mask)
        index = -np.ones(self.mask.shape, np.int64)
        index[self.mask] = np.arange(len(self.cells))
        self.index = index
        w_cell = 1.0 + centre_weight / np.maximum(dist, resolution)
        rows, cols, vals = [], [], []
        nx, ny = self.mask.shape
        for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
            a = self.cells
            b = a + (di, dj)
            ok = (b[:, 0] >= 0) & (b[:, 0] < nx) & (b[:, 1] >= 0) & (b[:, 1] < ny)
            a, b = a[ok], b[ok]
            ok = self.mask[b[:, 0], b[:, 1]]
            a, b = a[ok], b[ok]
            step = np.hypot(di, dj) * resolution
            wa = w_cell[a[:, 0], a[:, 1]]
            wb = w_cell[b[:, 0], b[:, 1]]
            rows.append(index[a[:, 0], a[:, 1]])
            cols.append(index[b[:, 0], b[:, 1]])
            vals.append(step * 0.5 * (wa + wb))
        n = len(self.cells)
        self.graph = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                                shape=(n, n)).tocsr()

    def sample_cell(self, rng: np.random.Generator) -> int:
        return int(rng.integers(0, len(self.cells)))

    def cell_xy(self, k) -> np.ndarray:
        return self.grid.index_to_world(self.cells[k])

    def path(self, start: int, goal: int) -> np.ndarray:
        """``[N, 2]`` world xy of the cell centres on the cheapest path from cell ``start`` to ``goal``."""
        _, pred = dijkstra(self.graph, directed=False, indices=start, return_predecessors=True)
        if pred[goal] < 0 and goal != start:
            raise WorldError("route goal not reachable (navigable mask is not connected)")
        seq = [goal]
        while seq[-1] != start:
            seq.append(int(pred[seq[-1]]))
        return self.cell_xy(np.array(seq[::-1]))


def smooth_and_resample(path_xy: np.ndarray, spacing: float, window: int = 7) -> np.ndarray:
    """Moving-average smoothing (endpoints kept) then points every ``spacing`` m along the polyline."""
    if len(path_xy) < 2:
        return path_xy.copy()
    p = path_xy.astype(float)
    if len(p) > window:
        sm = ndimage.uniform_filter1d(p, size=window, axis=0, mode="nearest")
        sm[0], sm[-1] = p[0], p[-1]
        p = sm
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] < spacing:
        return p[[0, -1]]
    t = np.arange(0.0, s[-1], spacing)
    return np.stack([np.interp(t, s, p[:, 0]), np.interp(t, s, p[:, 1])], axis=1)
