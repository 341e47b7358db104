"""The 2D cost-map grid (world frame, metres) with iPlanner's index convention.

Arrays are ``[num_x, num_y]``: the first index runs along world x, the second along world y.
``origin = (start_x, start_y)`` is the world position of the outer corner of cell ``(0, 0)``, so
cell ``(i, j)`` covers ``origin + [i, i+1) x [j, j+1) * resolution`` and its centre is
``origin + (i + 0.5, j + 0.5) * resolution``. This is exactly where iPlanner's lookup
(continuous index ``(p - start) / voxel`` normalised by the half map size, ``grid_sample`` with
``align_corners=False``) reads cell values.

Cost scale (maps built by :mod:`dearllava.costmap.build`): 0 in free space beyond the safety margin,
0.5 where the robot's body touches an obstacle, larger inside (see ``cost_from_esdf``). The
imperative loss's fear threshold 0.5 therefore means "touching or inside an obstacle".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dearllava.errors import ConfigError

LAYERS = ("cost", "esdf", "ground")


@dataclass
class CostMap:
    """One environment's cost map.

    Attributes:
        cost: ``[num_x, num_y]`` float32 obstacle cost (dimensionless, see module doc).
        resolution: cell size, metres.
        origin: world ``(start_x, start_y)`` of the corner of cell (0, 0), metres.
        esdf: optional ``[num_x, num_y]`` float32 signed distance to the nearest obstacle surface,
            metres, positive in free space, negative inside obstacles.
        ground: optional ``[num_x, num_y]`` float32 floor height z (world frame, metres).
        clear_dist: iPlanner's ``clear_dist`` parameter (padding kept around obstacles), metres.
    """

    cost: np.ndarray
    resolution: float
    origin: tuple[float, float]
    esdf: np.ndarray | None = None
    ground: np.ndarray | None = None
    clear_dist: float = 0.0

    def __post_init__(self) -> None:
        self.cost = np.ascontiguousarray(self.cost, dtype=np.float32)
        if self.cost.ndim != 2 or min(self.cost.shape) < 1:
            raise ConfigError(f"CostMap.cost must be a non-empty 2D array, got shape {self.cost.shape}")
        self.resolution = float(self.resolution)
        if not (self.resolution > 0 and np.isfinite(self.resolution)):
            raise ConfigError(f"CostMap.resolution must be > 0, got {self.resolution}")
        origin = np.asarray(self.origin, dtype=np.float64).reshape(-1)
        if origin.shape != (2,) or not np.isfinite(origin).all():
            raise ConfigError(f"CostMap.origin must be two finite numbers, got {self.origin}")
        self.origin = (float(origin[0]), float(origin[1]))
        self.clear_dist = float(self.clear_dist)
        for name in LAYERS:
            arr = getattr(self, name)
            if arr is None:
                continue
            arr = np.ascontiguousarray(arr, dtype=np.float32)
            if arr.shape != self.cost.shape:
                raise ConfigError(f"CostMap.{name} shape {arr.shape} != cost shape {self.cost.shape}")
            if not np.isfinite(arr).all():
                raise ConfigError(f"CostMap.{name} contains non-finite values")
            setattr(self, name, arr)

    @property
    def shape(self) -> tuple[int, int]:
        """``(num_x, num_y)``."""
        return self.cost.shape  # type: ignore[return-value]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """World bounds ``(x_min, x_max, y_min, y_max)`` of the grid, metres."""
        nx, ny = self.shape
        x0, y0 = self.origin
        return x0, x0 + nx * self.resolution, y0, y0 + ny * self.resolution

    def continuous_index(self, xy) -> np.ndarray:
        """World ``[..., 2]`` -> continuous index ``(p - origin) / resolution``; cell i spans ``[i, i+1)``."""
        xy = np.asarray(xy, dtype=np.float64)
        return (xy[..., :2] - np.asarray(self.origin)) / self.resolution

    def world_to_index(self, xy) -> np.ndarray:
        """World ``[..., 2]`` (metres) -> integer cell index ``[..., 2]`` (floor; may lie outside the map)."""
        return np.floor(self.continuous_index(xy)).astype(np.int64)

    def index_to_world(self, ij) -> np.ndarray:
        """Cell index ``[..., 2]`` -> world position of the cell centre ``[..., 2]`` (metres)."""
        ij = np.asarray(ij, dtype=np.float64)
        return np.asarray(self.origin) + (ij + 0.5) * self.resolution

    def contains(self, xy) -> np.ndarray:
        """Boolean ``[...]``: world points inside the grid's extent."""
        ij = self.world_to_index(xy)
        return (
            (ij[..., 0] >= 0)
            & (ij[..., 0] < self.shape[0])
            & (ij[..., 1] >= 0)
            & (ij[..., 1] < self.shape[1])
        )

    def value_at(self, xy, layer: str = "cost") -> np.ndarray:
        """Value of the cell containing each world point ``[..., 2]`` (no interpolation).

        Points outside the map take the nearest border cell's value (like the batched lookup).
        """
        arr = self.layer(layer)
        ij = self.world_to_index(xy)
        i = np.clip(ij[..., 0], 0, self.shape[0] - 1)
        j = np.clip(ij[..., 1], 0, self.shape[1] - 1)
        return arr[i, j]

    def layer(self, name: str) -> np.ndarray:
        """The ``cost``, ``esdf`` or ``ground`` array; raises ConfigError when the map has none."""
        if name not in LAYERS:
            raise ConfigError(f"unknown cost-map layer {name!r}; choose one of {LAYERS}")
        arr = getattr(self, name)
        if arr is None:
            raise ConfigError(f"this cost map has no {name} layer")
        return arr
