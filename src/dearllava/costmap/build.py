"""Build ESDF cost maps from occupancy grids or from obstacle / free point clouds (world frame, metres).

Pipeline: occupancy ``[num_x, num_y]`` (x index first) -> signed ESDF (scipy's exact Euclidean
distance transform, metres) -> Gaussian-smoothed ESDF -> cost. Robot-radius inflation is done in
distance space: the cost uses the clearance ``esdf - robot_radius``, which is exactly the distance
to a disc-dilated occupancy, so the stored ESDF stays the true (un-inflated) one.

Cost of a clearance ``c`` (metres), with safety margin ``m``::

    c >= m       : 0
    0 <= c < m   : 0.5 * ((m - c) / m)**2          (smooth, C1 at c = m)
    c < 0        : 0.5 - c / m                     (linear inside, C1 at c = 0)

So the cost is 0.5 exactly where the robot's body touches an obstacle, which is what the fear
threshold (0.5) of the imperative loss tests for, and it keeps a constant outward gradient inside
obstacles (no plateau the optimiser could get stuck on).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from dearllava.costmap.grid import CostMap
from dearllava.errors import ConfigError


@dataclass
class CostMapConfig:
    """Cost-map construction settings (metres unless noted).

    Attributes:
        resolution: cell size (iPlanner's ``voxel_size`` default 0.05).
        robot_radius: inflation radius; cost reaches 0.5 at this distance from an obstacle
            (iPlanner's ``robot_size`` 0.4).
        safety_margin: clearance beyond the robot radius where the cost falls to exactly 0.
        clear_dist: padding added around the points' bounding box when a map is sized from point
            clouds (iPlanner's ``clear_dist`` default 1.0); stored in the map's params.
        smoothing_sigma: Gaussian sigma applied to the ESDF before the cost (0 disables).
        ground_z: nominal floor height in the world frame, used for the height bands.
        obstacle_z_min, obstacle_z_max: height band above the local floor whose points are obstacles
            (iPlanner: above 0.25 m and below 1.5 x robot height).
        free_z_band: points within this height of the floor are traversable ground (iPlanner 0.25).
        unknown_is_obstacle: cells with neither free nor obstacle points count as occupied (iPlanner).
        free_fill_cells: morphological closing radius (cells) that fills holes between sparse free points.
    """

    resolution: float = 0.05
    robot_radius: float = 0.4
    safety_margin: float = 0.5
    clear_dist: float = 1.0
    smoothing_sigma: float = 0.1
    ground_z: float = 0.0
    obstacle_z_min: float = 0.25
    obstacle_z_max: float = 1.5
    free_z_band: float = 0.25
    unknown_is_obstacle: bool = True
    free_fill_cells: int = 2

    def __post_init__(self) -> None:
        if not self.resolution > 0:
            raise ConfigError(f"CostMapConfig.resolution must be > 0, got {self.resolution}")
        if self.robot_radius < 0 or not self.safety_margin > 0 or self.smoothing_sigma < 0:
            raise ConfigError(
                "CostMapConfig: need robot_radius >= 0, safety_margin > 0, smoothing_sigma >= 0"
            )
        if not self.obstacle_z_max > self.obstacle_z_min:
            raise ConfigError("CostMapConfig: obstacle_z_max must exceed obstacle_z_min")


def signed_esdf(occupied: np.ndarray, resolution: float) -> np.ndarray:
    """True signed Euclidean distance (metres) to the obstacle surface, ``[num_x, num_y]`` float32.

    Obstacle surfaces are the cell edges between occupied and free cells. A free cell's value is the
    distance from its centre to the nearest occupied cell centre minus half a cell (so it is
    positive, half a cell next to an obstacle); an occupied cell's value is minus (distance to the
    nearest free cell centre minus half a cell). Exact along grid axes; diagonal distances are
    centre-to-centre based. A map without obstacles gets +diagonal everywhere (all occupied:
    -diagonal).
    """
    occ = np.asarray(occupied, dtype=bool)
    if occ.ndim != 2:
        raise ConfigError(f"signed_esdf: occupancy must be 2D, got shape {occ.shape}")
    diag = float(np.hypot(*occ.shape) * resolution)
    if not occ.any():
        return np.full(occ.shape, diag, dtype=np.float32)
    if occ.all():
        return np.full(occ.shape, -diag, dtype=np.float32)
    half = 0.5 * resolution
    d_out = ndimage.distance_transform_edt(~occ, sampling=resolution)  # free cells: to nearest obstacle
    d_in = ndimage.distance_transform_edt(occ, sampling=resolution)  # obstacle cells: to nearest free
    esdf = np.where(occ, half - d_in, d_out - half)
    return esdf.astype(np.float32)


def cost_from_clearance(clearance: np.ndarray, safety_margin: float) -> np.ndarray:
    """Cost of a clearance (metres from the robot's body to the obstacle surface); see module doc."""
    m = float(safety_margin)
    c = np.asarray(clearance, dtype=np.float32)
    s = (m - c) / m
    cost = np.where(c >= m, 0.0, np.where(c >= 0.0, 0.5 * s * s, 0.5 - c / m))
    return cost.astype(np.float32)


def cost_from_esdf(esdf: np.ndarray, config: CostMapConfig, resolution: float | None = None) -> np.ndarray:
    """ESDF (metres) -> cost ``[num_x, num_y]`` float32: smooth the ESDF, subtract the robot radius, score.

    ``resolution`` (m/cell, default ``config.resolution``) converts ``smoothing_sigma`` to cells.
    """
    res = float(resolution if resolution is not None else config.resolution)
    field = np.asarray(esdf, dtype=np.float32)
    if config.smoothing_sigma > 0:
        field = ndimage.gaussian_filter(field, sigma=config.smoothing_sigma / res, mode="nearest")
    return cost_from_clearance(field - config.robot_radius, config.safety_margin)


def costmap_from_occupancy(
    occupied: np.ndarray,
    origin: tuple[float, float],
    resolution: float,
    config: CostMapConfig | None = None,
    ground: np.ndarray | None = None,
) -> CostMap:
    """Cost map from a boolean occupancy grid ``[num_x, num_y]`` (x index first, True = obstacle).

    ``origin``: world corner of cell (0, 0), metres; ``resolution``: m/cell (overrides the config's);
    ``ground``: optional floor height per cell (default ``config.ground_z`` everywhere).
    """
    config = config or CostMapConfig()
    occ = np.asarray(occupied, dtype=bool)
    esdf = signed_esdf(occ, resolution)
    cost = cost_from_esdf(esdf, config, resolution)
    if ground is None:
        ground = np.full(occ.shape, config.ground_z, dtype=np.float32)
    return CostMap(cost, resolution, origin, esdf=esdf, ground=ground, clear_dist=config.clear_dist)


def split_terrain(points: np.ndarray, config: CostMapConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Split a world-frame cloud ``[N, 3]`` into (obstacle, free) points by height above ``config.ground_z``.

    Obstacles: ``obstacle_z_min < z - ground_z < obstacle_z_max``; free: ``|z - ground_z| < free_z_band``;
    everything else (overhangs above the robot, holes) is dropped.
    """
    config = config or CostMapConfig()
    p = _as_points(points, "points")
    h = p[:, 2] - config.ground_z
    obstacle = (h > config.obstacle_z_min) & (h < config.obstacle_z_max)
    free = np.abs(h) < config.free_z_band
    return p[obstacle], p[free]


def costmap_from_point_clouds(
    obstacle_points: np.ndarray,
    free_points: np.ndarray,
    config: CostMapConfig | None = None,
    bounds: tuple[float, float, float, float] | None = None,
) -> CostMap:
    """Cost map from world-frame obstacle and free (ground) point clouds, each ``[N, 3]`` metres.

    * Grid: ``bounds = (x_min, y_min, x_max, y_max)`` or, by default, the points' bounding box
      padded by ``clear_dist`` with cell counts rounded up to multiples of 10 (as iPlanner does).
    * Ground: mean z of the free points per cell, empty cells take the nearest observed cell's value.
    * Obstacles: obstacle points whose height above the local ground lies in
      ``(obstacle_z_min, obstacle_z_max)``.
    * Free space: cells with free points, holes closed over ``free_fill_cells``; with
      ``unknown_is_obstacle`` every cell that is not free is occupied. Obstacles override free cells.
    """
    config = config or CostMapConfig()
    obs = _as_points(obstacle_points, "obstacle_points")
    free = _as_points(free_points, "free_points")
    if len(obs) + len(free) == 0 and bounds is None:
        raise ConfigError("costmap_from_point_clouds: no points and no bounds given")
    res = config.resolution
    origin, shape = _grid_from_bounds(obs, free, config, bounds)
    nx, ny = shape

    def cell_ids(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ij = np.floor((p[:, :2] - origin) / res).astype(np.int64)
        ok = (ij[:, 0] >= 0) & (ij[:, 0] < nx) & (ij[:, 1] >= 0) & (ij[:, 1] < ny)
        return ij[ok, 0] * ny + ij[ok, 1], ok

    # Ground height per cell from the free points.
    free_flat, free_ok = cell_ids(free)
    counts = np.bincount(free_flat, minlength=nx * ny).reshape(nx, ny)
    observed = counts > 0
    if observed.any():
        zsum = np.bincount(free_flat, weights=free[free_ok, 2], minlength=nx * ny).reshape(nx, ny)
        ground = np.where(observed, zsum / np.maximum(counts, 1), 0.0)
        _, (ii, jj) = ndimage.distance_transform_edt(~observed, return_indices=True)
        ground = ground[ii, jj]
    else:
        ground = np.full(shape, config.ground_z)

    # Obstacle cells: points in the height band above the local ground.
    obs_flat, obs_ok = cell_ids(obs)
    height = obs[obs_ok, 2] - ground.reshape(-1)[obs_flat]
    in_band = (height > config.obstacle_z_min) & (height < config.obstacle_z_max)
    occupied = np.zeros(nx * ny, dtype=bool)
    occupied[obs_flat[in_band]] = True
    occupied = occupied.reshape(shape)

    if config.unknown_is_obstacle:
        free_cells = observed
        if config.free_fill_cells > 0 and observed.any():
            structure = ndimage.generate_binary_structure(2, 1)
            free_cells = ndimage.binary_closing(observed, structure, iterations=config.free_fill_cells)
        occupied |= ~free_cells

    esdf = signed_esdf(occupied, res)
    cost = cost_from_esdf(esdf, config, res)
    return CostMap(
        cost,
        res,
        (float(origin[0]), float(origin[1])),
        esdf=esdf,
        ground=ground.astype(np.float32),
        clear_dist=config.clear_dist,
    )


def _as_points(points, what: str) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.size == 0:
        return np.zeros((0, 3))
    if p.ndim != 2 or p.shape[1] != 3:
        raise ConfigError(f"{what} must be [N, 3] world-frame points, got shape {p.shape}")
    if not np.isfinite(p).all():
        raise ConfigError(f"{what} contains non-finite values")
    return p


def _grid_from_bounds(obs, free, config, bounds):
    res = config.resolution
    if bounds is not None:
        x_min, y_min, x_max, y_max = (float(b) for b in bounds)
        if not (x_max > x_min and y_max > y_min):
            raise ConfigError(f"bounds must be (x_min, y_min, x_max, y_max) with max > min, got {bounds}")
        shape = (int(np.ceil((x_max - x_min) / res - 1e-9)), int(np.ceil((y_max - y_min) / res - 1e-9)))
        return np.array([x_min, y_min]), shape
    pts = np.concatenate([obs, free], axis=0)[:, :2]
    lo = pts.min(axis=0) - config.clear_dist
    hi = pts.max(axis=0) + config.clear_dist
    n = np.maximum(np.ceil((hi - lo) / res / 10.0).astype(np.int64) * 10, 10)
    centre = (hi + lo) / 2.0
    origin = centre - n / 2.0 * res
    return origin, (int(n[0]), int(n[1]))
