"""Cost-map files: iPlanner's text layout and a compact ``.npz``.

iPlanner layout inside an environment folder (arrays ``[num_x, num_y]``, x index first, written by
``np.savetxt`` and read by ``np.loadtxt``, so iPlanner's own ``TSDF_Map.ReadTSDFMap`` reads ours)::

    maps/data/<name>_map.txt       obstacle cost
    maps/data/<name>_ground.txt    floor height z (metres)
    maps/params/<name>_param.txt   voxel_size, start_x, start_y, clear_dist (one per line)
    maps/cloud/<name>_cloud.txt    N x 3 world-frame points (visualisation only)

We additionally write ``maps/data/<name>_esdf.txt`` (signed distance, metres) when the map has one;
iPlanner ignores it, and ``read_iplanner_maps`` loads it if present.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from dearllava.costmap.grid import CostMap
from dearllava.errors import DataFormatError, echo

NPZ_FORMAT = "dearllava-costmap/1"


def iplanner_map_paths(env_dir, name: str) -> dict[str, Path]:
    """Paths of the iPlanner map files of map ``name`` in ``env_dir``."""
    maps = Path(env_dir) / "maps"
    return {
        "map": maps / "data" / f"{name}_map.txt",
        "ground": maps / "data" / f"{name}_ground.txt",
        "esdf": maps / "data" / f"{name}_esdf.txt",
        "params": maps / "params" / f"{name}_param.txt",
        "cloud": maps / "cloud" / f"{name}_cloud.txt",
    }


def _default_cloud(costmap: CostMap) -> np.ndarray:
    """Obstacle-boundary cell centres at floor height (iPlanner's reader needs a non-empty cloud)."""
    occ = costmap.esdf < 0 if costmap.esdf is not None else costmap.cost >= 0.5
    inner = occ.copy()
    inner[1:, :] &= occ[:-1, :]
    inner[:-1, :] &= occ[1:, :]
    inner[:, 1:] &= occ[:, :-1]
    inner[:, :-1] &= occ[:, 1:]
    ij = np.argwhere(occ & ~inner)
    if len(ij) == 0:
        ij = np.zeros((1, 2), dtype=np.int64)
    xy = costmap.index_to_world(ij)
    z = costmap.ground[ij[:, 0], ij[:, 1]] if costmap.ground is not None else np.zeros(len(ij))
    return np.column_stack([xy, z])


def write_iplanner_maps(
    env_dir, name: str, costmap: CostMap, cloud: np.ndarray | None = None
) -> dict[str, Path]:
    """Write ``costmap`` as iPlanner map files under ``env_dir/maps``; returns the written paths.

    ``cloud``: ``[N, 3]`` world points for ``_cloud.txt``; default: obstacle-boundary cell centres.
    A missing ground layer is written as zeros (iPlanner always reads one).
    """
    paths = iplanner_map_paths(env_dir, name)
    for key in ("map", "params", "cloud"):
        paths[key].parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(paths["map"], costmap.cost.astype(np.float64))
    ground = costmap.ground if costmap.ground is not None else np.zeros(costmap.shape, dtype=np.float32)
    np.savetxt(paths["ground"], ground.astype(np.float64))
    if costmap.esdf is not None:
        np.savetxt(paths["esdf"], costmap.esdf.astype(np.float64))
    cloud = _default_cloud(costmap) if cloud is None else np.asarray(cloud, dtype=np.float64).reshape(-1, 3)
    np.savetxt(paths["cloud"], cloud)
    params = [costmap.resolution, costmap.origin[0], costmap.origin[1], costmap.clear_dist]
    paths["params"].write_text("".join(f"{float(v)!r}\n" for v in params))
    written = dict(paths)
    if costmap.esdf is None:
        written.pop("esdf")
    return written


def _load_array(path: Path, shape: tuple[int, int] | None = None) -> np.ndarray:
    if not path.is_file():
        raise DataFormatError(f"{path}: map file not found")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # np.loadtxt warns on empty files; we raise below
            arr = np.loadtxt(path, ndmin=2, dtype=np.float64)
    except ValueError as exc:
        raise DataFormatError(f"{path}: cannot parse map values ({exc})") from None
    if arr.size == 0:
        raise DataFormatError(f"{path}: map file is empty")
    if shape is not None and arr.shape != shape:
        raise DataFormatError(f"{path}: shape {arr.shape} does not match the map's {shape}")
    if not np.isfinite(arr).all():
        r, c = np.argwhere(~np.isfinite(arr))[0]
        raise DataFormatError(f"{path}:{r + 1}: non-finite value in column {c + 1}")
    return arr


def read_iplanner_params(path) -> tuple[float, float, float, float]:
    """``(voxel_size, start_x, start_y, clear_dist)`` from an iPlanner ``_param.txt``."""
    path = Path(path)
    if not path.is_file():
        raise DataFormatError(f"{path}: map params file not found")
    lines = path.read_text().splitlines()
    if len(lines) < 4:
        raise DataFormatError(
            f"{path}: expected 4 lines (voxel_size, start_x, start_y, clear_dist), got {len(lines)}"
        )
    values = []
    for lineno, what in enumerate(("voxel_size", "start_x", "start_y", "clear_dist"), start=1):
        try:
            v = float(lines[lineno - 1])
        except ValueError:
            raise DataFormatError(f"{path}:{lineno}: {what} is not a number: {echo(lines[lineno - 1])}") from None
        if not np.isfinite(v):
            raise DataFormatError(f"{path}:{lineno}: {what} is not finite")
        values.append(v)
    if values[0] <= 0:
        raise DataFormatError(f"{path}:1: voxel_size must be > 0, got {values[0]}")
    return values[0], values[1], values[2], values[3]


def read_iplanner_maps(env_dir, name: str, with_cloud: bool = False):
    """Read map ``name`` from ``env_dir/maps`` -> CostMap (and the ``[N, 3]`` cloud if ``with_cloud``).

    A missing ``_ground.txt`` gives no ground layer; ``_esdf.txt`` is optional; the cloud is only
    read when asked for.
    """
    paths = iplanner_map_paths(env_dir, name)
    voxel, sx, sy, clear = read_iplanner_params(paths["params"])
    cost = _load_array(paths["map"])
    ground = _load_array(paths["ground"], cost.shape) if paths["ground"].is_file() else None
    esdf = _load_array(paths["esdf"], cost.shape) if paths["esdf"].is_file() else None
    cm = CostMap(cost, voxel, (sx, sy), esdf=esdf, ground=ground, clear_dist=clear)
    if not with_cloud:
        return cm
    cloud = _load_array(paths["cloud"]) if paths["cloud"].is_file() else np.zeros((0, 3))
    if cloud.shape[1] != 3:
        raise DataFormatError(f"{paths['cloud']}: expected N x 3 points, got shape {cloud.shape}")
    return cm, cloud


def save_npz(path, costmap: CostMap) -> Path:
    """Save a cost map as a compressed ``.npz`` (all layers and parameters)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {
        "format": np.array(NPZ_FORMAT),
        "cost": costmap.cost,
        "resolution": np.float64(costmap.resolution),
        "origin": np.asarray(costmap.origin, dtype=np.float64),
        "clear_dist": np.float64(costmap.clear_dist),
    }
    for layer in ("esdf", "ground"):
        if getattr(costmap, layer) is not None:
            arrays[layer] = getattr(costmap, layer)
    with open(path, "wb") as f:
        np.savez_compressed(f, **arrays)
    return path


def load_npz(path) -> CostMap:
    """Load a cost map written by :func:`save_npz`."""
    path = Path(path)
    if not path.is_file():
        raise DataFormatError(f"{path}: cost-map file not found")
    try:
        with np.load(path, allow_pickle=False) as z:
            if "format" not in z or str(z["format"]) != NPZ_FORMAT:
                raise DataFormatError(f"{path}: not a {NPZ_FORMAT} file")
            return CostMap(
                z["cost"],
                float(z["resolution"]),
                tuple(z["origin"].tolist()),
                esdf=z.get("esdf"),
                ground=z.get("ground"),
                clear_dist=float(z["clear_dist"]),
            )
    except (OSError, ValueError, KeyError) as exc:
        raise DataFormatError(f"{path}: cannot read cost map ({exc})") from None
