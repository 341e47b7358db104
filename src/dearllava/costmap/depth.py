"""A local ESDF cost map from one depth image, in the robot base frame (what the robot sees now).

The training cost maps (:mod:`.build`) come from a whole world; at run time a robot has only its
current depth image. :func:`costmap_from_depth` turns that image into a cost map of the same kind
(same robot radius, safety margin, smoothing and cost formula, :class:`~.build.CostMapConfig`), so the
imperative loss can be evaluated and minimised on what the camera sees
(:mod:`dearllava.refine`).

Pipeline: depth ``[H, W]`` (z-depth, metres) -> optical-frame points (``PinholeCamera.backproject``)
-> base frame (``T_base_camera``) -> points whose height above the floor (base z = 0: the base
frame sits on the floor under the robot) lies in the obstacle band ``(obstacle_z_min,
obstacle_z_max)`` of the cost-map config -> occupied cells, each return also marking
``surface_thickness_m`` behind it along its ray (a depth camera sees only front faces; a trajectory
that crosses a thin observed face must still meet occupied cells) -> signed ESDF -> cost.

Everything the camera does not see (behind the robot, outside the field of view, occluded, beyond
``max_depth_m``) is **free** in this map: it scores what is visible, no more. The grid covers
``x_range_m`` ahead of the base and ``+-y_half_width_m`` to the sides; outside it the lookup reads the
border cell's cost (:mod:`.lookup`), so far plans are only scored where the grid reaches.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dearllava.costmap.build import CostMapConfig, cost_from_esdf, signed_esdf
from dearllava.costmap.grid import CostMap
from dearllava.errors import ConfigError
from dearllava.geometry.camera import PinholeCamera


@dataclass
class DepthCostMapConfig:
    """Settings of the local cost map (metres; base frame: x forward, y left, z up).

    Attributes:
        costmap: robot radius, safety margin, smoothing and obstacle height band (the training
            maps' :class:`CostMapConfig`; its ``resolution`` is replaced by ``resolution`` here).
        resolution: cell size (0.1 m: a 16 x 24 m map is 160 x 240 cells, a few ms to build).
        x_range_m: ``(x_min, x_max)`` of the grid ahead of the base (-2 to 14 m: the learned
            planners' goals reach 15 m and the border cell covers the rest).
        y_half_width_m: the grid spans ``-y_half_width_m .. +y_half_width_m`` (12 m).
        max_depth_m: returns beyond this range are ignored (10 m: the planners' own depth cap).
        surface_thickness_m: occupied depth behind each return along its ray (0.3 m).
    """

    costmap: CostMapConfig = field(default_factory=CostMapConfig)
    resolution: float = 0.1
    x_range_m: tuple[float, float] = (-2.0, 14.0)
    y_half_width_m: float = 12.0
    max_depth_m: float = 10.0
    surface_thickness_m: float = 0.3

    def __post_init__(self) -> None:
        self.x_range_m = tuple(float(v) for v in self.x_range_m)
        if len(self.x_range_m) != 2 or not self.x_range_m[1] > self.x_range_m[0]:
            raise ConfigError(f"DepthCostMapConfig.x_range_m must be (x_min, x_max) with x_max > x_min, "
                              f"got {self.x_range_m}")
        for name in ("resolution", "y_half_width_m", "max_depth_m"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"DepthCostMapConfig.{name} must be a positive number, got {v}")
        if not (np.isfinite(self.surface_thickness_m) and self.surface_thickness_m >= 0):
            raise ConfigError(f"DepthCostMapConfig.surface_thickness_m must be >= 0, got {self.surface_thickness_m}")

    @property
    def shape(self) -> tuple[int, int]:
        """Cells ``(num_x, num_y)`` of the grid."""
        x0, x1 = self.x_range_m
        return (int(np.ceil((x1 - x0) / self.resolution - 1e-9)),
                int(np.ceil(2 * self.y_half_width_m / self.resolution - 1e-9)))

    @property
    def origin(self) -> tuple[float, float]:
        """Base-frame ``(x, y)`` of the corner of cell (0, 0), metres."""
        return (self.x_range_m[0], -self.y_half_width_m)


def obstacle_points(depth: np.ndarray, camera: PinholeCamera, T_base_camera: np.ndarray,
                    config: DepthCostMapConfig | None = None) -> np.ndarray:
    """Base-frame points ``[N, 3]`` (metres) of the returns in ``depth [H, W]`` that are obstacles.

    A return is valid when finite, > 0 and <= ``max_depth_m``; it is an obstacle when its height
    above the floor (base z) lies in the config's band. With ``surface_thickness_m`` each obstacle
    return also yields points further along its ray (every half cell, up to that thickness).
    """
    config = config or DepthCostMapConfig()
    d = np.asarray(depth, dtype=np.float32)
    if d.shape != (camera.height, camera.width):
        raise ConfigError(f"depth image {d.shape} does not match the camera ({camera.height}, {camera.width})")
    T = np.asarray(T_base_camera, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ConfigError(f"T_base_camera must be a finite 4x4 matrix, got shape {T.shape}")
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(d) & (d > 0) & (d <= config.max_depth_m)
    rays = camera.pixel_rays()[valid].astype(np.float64)  # [N, 3], z = 1
    z = d[valid].astype(np.float64)
    R, t = T[:3, :3], T[:3, 3]
    ray_base = rays @ R.T  # direction per metre of z-depth
    pts = ray_base * z[:, None] + t
    band = config.costmap
    ground = band.ground_z
    obstacle = (pts[:, 2] - ground > band.obstacle_z_min) & (pts[:, 2] - ground < band.obstacle_z_max)
    pts, ray_base, z = pts[obstacle], ray_base[obstacle], z[obstacle]
    if config.surface_thickness_m <= 0 or len(pts) == 0:
        return pts
    # Extra points along each ray: steps of half a cell of path length behind the surface.
    ray_len = np.linalg.norm(ray_base, axis=1)  # metres of path per metre of z-depth
    steps = np.arange(1, int(np.ceil(config.surface_thickness_m / (0.5 * config.resolution))) + 1)
    offsets = np.minimum(steps * 0.5 * config.resolution, config.surface_thickness_m)  # path metres
    behind = pts[None] + (offsets[:, None, None] / ray_len[None, :, None]) * ray_base[None]
    return np.concatenate([pts, behind.reshape(-1, 3)], axis=0)


def costmap_from_depth(depth: np.ndarray, camera: PinholeCamera, T_base_camera: np.ndarray,
                       config: DepthCostMapConfig | None = None) -> CostMap:
    """The local cost map of one depth image (see the module doc); its frame is the **base frame**
    of the robot when the image was taken (``CostMap.origin`` in base-frame metres)."""
    config = config or DepthCostMapConfig()
    pts = obstacle_points(depth, camera, T_base_camera, config)
    nx, ny = config.shape
    ox, oy = config.origin
    res = config.resolution
    occupied = np.zeros((nx, ny), dtype=bool)
    if len(pts):
        i = np.floor((pts[:, 0] - ox) / res).astype(np.int64)
        j = np.floor((pts[:, 1] - oy) / res).astype(np.int64)
        ok = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
        occupied[i[ok], j[ok]] = True
    esdf = signed_esdf(occupied, res)
    cost = cost_from_esdf(esdf, config.costmap, res)
    ground = np.full((nx, ny), config.costmap.ground_z, dtype=np.float32)
    return CostMap(cost, res, (ox, oy), esdf=esdf, ground=ground, clear_dist=0.0)
