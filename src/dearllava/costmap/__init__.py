"""2D ESDF cost maps: the grid, builders, differentiable batched lookup and iPlanner/npz files."""

from dearllava.costmap.build import (
    CostMapConfig,
    cost_from_esdf,
    costmap_from_occupancy,
    costmap_from_point_clouds,
    signed_esdf,
    split_terrain,
)
from dearllava.costmap.grid import CostMap
from dearllava.costmap.io import load_npz, read_iplanner_maps, save_npz, write_iplanner_maps
from dearllava.costmap.lookup import CostMapBank

__all__ = [
    "CostMap",
    "CostMapBank",
    "CostMapConfig",
    "cost_from_esdf",
    "costmap_from_occupancy",
    "costmap_from_point_clouds",
    "load_npz",
    "read_iplanner_maps",
    "save_npz",
    "signed_esdf",
    "split_terrain",
    "write_iplanner_maps",
]
