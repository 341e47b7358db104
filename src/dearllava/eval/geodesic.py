"""Any-angle geodesic distances on the footprint-inflated free space (fast marching, scikit-fmm).

SPL needs ``p_i``, the length of the shortest collision-free path from the start to the goal. Grid
searches (8-connected A*) overestimate it by up to 8 %, so we solve the eikonal equation
``|grad d| = 1`` on the free cells with scikit-fmm's second-order fast marching, seeded by the exact
distance to the goal in the cells around it, and read the start value by bilinear interpolation.

Frames and units
----------------
World frame, metres. Grids follow the cost-map convention: ``[num_x, num_y]``, x index first,
``origin`` = world xy of the corner of cell (0, 0), cell ``(i, j)`` centre at
``origin + (i + 0.5, j + 0.5) * resolution``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import skfmm
from scipy import ndimage

from dearllava.errors import UnreachableGoalError


def inflated_free_space(clearance: np.ndarray, radius: float) -> np.ndarray:
    """Cells whose centre keeps more than ``radius`` metres to every obstacle (``clearance`` in metres,
    see :func:`dearllava.sim.collision.clearance_map`)."""
    return np.asarray(clearance) > radius


@dataclass
class GeodesicField:
    """Geodesic distance (m) from every free cell centre to ``goal``; ``inf`` where unreachable.

    Attributes:
        distance: ``[num_x, num_y]`` float64 metres (inf: obstacle, unreachable or beyond ``max_distance``).
        origin: world xy (m) of the corner of cell (0, 0).
        resolution: metres per cell.
        goal: world xy (m) of the goal.
    """

    distance: np.ndarray
    origin: np.ndarray
    resolution: float
    goal: np.ndarray

    # ------------------------------------------------------------------ lookup
    def distance_at(self, xy) -> float:
        """Geodesic distance (m) from world point ``xy`` to the goal; ``inf`` if unreachable.

        Bilinear interpolation between the four surrounding cell centres when all are reachable;
        otherwise the best of ``d(c) + |xy - c|`` over the reachable cells of the 3x3 neighbourhood
        (a start right next to an inflated obstacle).
        """
        p = np.asarray(xy, dtype=np.float64)[:2]
        if float(np.hypot(*(p - self.goal))) < 1e-9:
            return 0.0
        f = (p - self.origin) / self.resolution - 0.5
        i0, j0 = math.floor(f[0]), math.floor(f[1])
        tx, ty = f[0] - i0, f[1] - j0
        nx, ny = self.distance.shape
        if 0 <= i0 and i0 + 1 < nx and 0 <= j0 and j0 + 1 < ny:
            q = self.distance[i0 : i0 + 2, j0 : j0 + 2]
            if np.isfinite(q).all():
                return float(
                    q[0, 0] * (1 - tx) * (1 - ty) + q[1, 0] * tx * (1 - ty) + q[0, 1] * (1 - tx) * ty + q[1, 1] * tx * ty
                )
        ci, cj = math.floor(f[0] + 0.5), math.floor(f[1] + 0.5)
        best = math.inf
        for i in range(ci - 1, ci + 2):
            for j in range(cj - 1, cj + 2):
                if 0 <= i < nx and 0 <= j < ny and np.isfinite(self.distance[i, j]):
                    c = self.origin + (np.array([i, j]) + 0.5) * self.resolution
                    best = min(best, float(self.distance[i, j] + np.hypot(*(p - c))))
        return best

    # -------------------------------------------------------------------- path
    def _gradient(self) -> tuple[np.ndarray, np.ndarray]:
        if not hasattr(self, "_grad"):
            finite = np.isfinite(self.distance)
            # Continue the field into obstacles (nearest reachable value + distance to it) so that
            # central differences at the free-space border point away from obstacles.
            dist, (ii, jj) = ndimage.distance_transform_edt(~finite, return_indices=True)
            ext = self.distance[ii, jj] + dist * self.resolution
            if not finite.any():
                ext = np.zeros_like(self.distance)
            self._grad = tuple(np.gradient(ext, self.resolution))
        return self._grad  # type: ignore[return-value]

    def _grad_at(self, p: np.ndarray) -> np.ndarray:
        gx, gy = self._gradient()
        f = (p - self.origin) / self.resolution - 0.5
        nx, ny = gx.shape
        i0 = min(max(math.floor(f[0]), 0), nx - 2)
        j0 = min(max(math.floor(f[1]), 0), ny - 2)
        tx = min(max(f[0] - i0, 0.0), 1.0)
        ty = min(max(f[1] - j0, 0.0), 1.0)
        w = np.array([(1 - tx) * (1 - ty), tx * (1 - ty), (1 - tx) * ty, tx * ty])
        out = np.empty(2)
        for k, g in enumerate((gx, gy)):
            out[k] = g[i0, j0] * w[0] + g[i0 + 1, j0] * w[1] + g[i0, j0 + 1] * w[2] + g[i0 + 1, j0 + 1] * w[3]
        return out

    def nearest_reachable(self, xy, radius: float) -> np.ndarray | None:
        """Centre (world, m) of the reachable cell closest to ``xy`` within ``radius`` metres, or None."""
        p = np.asarray(xy, dtype=np.float64)[:2]
        r = math.ceil(radius / self.resolution) + 1
        c = np.floor((p - self.origin) / self.resolution).astype(int)
        nx, ny = self.distance.shape
        i0, i1 = max(c[0] - r, 0), min(c[0] + r + 1, nx)
        j0, j1 = max(c[1] - r, 0), min(c[1] + r + 1, ny)
        if i0 >= i1 or j0 >= j1:
            return None
        ii, jj = np.nonzero(np.isfinite(self.distance[i0:i1, j0:j1]))
        if ii.size == 0:
            return None
        centres = self.origin + (np.stack([ii + i0, jj + j0], axis=1) + 0.5) * self.resolution
        d = np.hypot(*(centres - p).T)
        k = int(np.argmin(d))
        return centres[k] if d[k] <= radius else None

    def path_from(self, start_xy, step: float | None = None, snap_radius: float = 0.0) -> np.ndarray:
        """Shortest path ``[N, 2]`` (world, metres) from ``start_xy`` to the goal by gradient descent.

        ``step`` (m) defaults to half a cell. A start outside the reachable free space is first joined
        straight to the nearest reachable cell within ``snap_radius`` metres. Raises
        :class:`UnreachableGoalError` when there is none.
        """
        start = np.asarray(start_xy, dtype=np.float64)[:2]
        d0 = self.distance_at(start)
        pts = [start]
        if not math.isfinite(d0) and snap_radius > 0:
            snapped = self.nearest_reachable(start, snap_radius)
            if snapped is not None:
                start = snapped
                d0 = self.distance_at(start)
        if not math.isfinite(d0):
            raise UnreachableGoalError(f"no free path from {pts[0].tolist()} to goal {self.goal.tolist()}")
        h = float(step or 0.5 * self.resolution)
        if np.hypot(*(start - pts[0])) > 0:
            pts.append(start)
        p = start.copy()
        max_iter = int(3.0 * d0 / h) + 200
        for _ in range(max_iter):
            if np.hypot(*(p - self.goal)) <= max(h, 1.5 * self.resolution):
                break
            g = self._grad_at(p)
            n = float(np.hypot(*g))
            if n < 1e-9:  # flat spot (should not happen): head straight at the goal
                g, n = p - self.goal, float(np.hypot(*(p - self.goal)))
            p = p - h * g / n
            pts.append(p.copy())
        pts.append(self.goal.copy())
        return np.asarray(pts)


def geodesic_field(
    free: np.ndarray,
    origin,
    resolution: float,
    goal_xy,
    max_distance: float | None = None,
    speed: np.ndarray | None = None,
) -> GeodesicField:
    """Fast-marching distance field (m) to ``goal_xy`` over the ``free [num_x, num_y]`` cells.

    Args:
        free: True where the (inflated) robot may be.
        origin: world xy (m) of the corner of cell (0, 0).
        resolution: metres per cell.
        goal_xy: world xy (m); must lie in a free cell.
        max_distance: stop marching beyond this distance (m, faster); cells further away read inf.
        speed: optional ``[num_x, num_y]`` positive speeds; the field is then the travel time
            (``|grad T| = 1 / speed``, units m / speed) instead of the distance, e.g. to make paths keep
            away from obstacles. Not a path length: use it for path extraction only.

    Raises:
        UnreachableGoalError: the goal lies outside the grid or in a non-free cell.
    """
    free = np.asarray(free, dtype=bool)
    origin = np.asarray(origin, dtype=np.float64)
    goal = np.asarray(goal_xy, dtype=np.float64)[:2]
    gi, gj = np.floor((goal - origin) / resolution).astype(int)
    nx, ny = free.shape
    if not (0 <= gi < nx and 0 <= gj < ny):
        raise UnreachableGoalError(f"goal {goal.tolist()} lies outside the map")
    if not free[gi, gj]:
        raise UnreachableGoalError(f"goal {goal.tolist()} lies inside an (inflated) obstacle")
    xs = origin[0] + (np.arange(nx) + 0.5) * resolution
    ys = origin[1] + (np.arange(ny) + 0.5) * resolution
    # Zero level set: a circle of one cell around the exact goal, so that the field is seeded with
    # the true sub-cell distance; the circle radius is added back below.
    r0 = float(resolution)
    phi = np.hypot(xs[:, None] - goal[0], ys[None, :] - goal[1]) - r0
    phi[gi, gj] = min(phi[gi, gj], -1e-6)
    kwargs = {} if max_distance is None else {"narrow": float(max_distance)}
    masked = np.ma.MaskedArray(phi, mask=~free)
    if speed is None:
        d = skfmm.distance(masked, dx=float(resolution), order=2, **kwargs)
    else:
        d = skfmm.travel_time(masked, np.maximum(np.asarray(speed, dtype=np.float64), 1e-3),
                              dx=float(resolution), order=2, **kwargs)
    dist = np.ma.filled(np.ma.asarray(d, dtype=np.float64), np.inf) + r0
    dist = np.where(free, np.maximum(dist, 0.0), np.inf)
    # cells inside the seed circle: exact Euclidean distance
    inside = free & (phi < 0)
    dist[inside] = (phi + r0)[inside]
    return GeodesicField(distance=dist, origin=origin, resolution=float(resolution), goal=goal)


def shortest_path_length(free: np.ndarray, origin, resolution: float, start_xy, goal_xy) -> float:
    """Geodesic length (m) from ``start_xy`` to ``goal_xy`` on ``free`` (world frame).

    Raises:
        UnreachableGoalError: no free path connects them.
    """
    field = geodesic_field(free, origin, resolution, goal_xy)
    d = field.distance_at(start_xy)
    if not math.isfinite(d):
        raise UnreachableGoalError(
            f"goal {list(np.asarray(goal_xy, float)[:2])} is unreachable from start {list(np.asarray(start_xy, float)[:2])}"
        )
    return d
