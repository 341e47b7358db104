"""2D ESDF cost maps: the grid, builders, differentiable batched lookup and iPlanner/npz files."""

from dearllava.lazy import lazy_exports

# name -> submodule: imported on first use (the torch-based ones stay unimported for light users)
_EXPORTS = {
    "CostMap": "grid",
    "CostMapBank": "lookup",
    "CostMapConfig": "build",
    "cost_from_esdf": "build",
    "costmap_from_occupancy": "build",
    "costmap_from_point_clouds": "build",
    "load_npz": "io",
    "read_iplanner_maps": "io",
    "save_npz": "io",
    "signed_esdf": "build",
    "split_terrain": "build",
    "write_iplanner_maps": "io",
}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
__all__ = list(_EXPORTS)
