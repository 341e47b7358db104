"""Differentiable batched cost-map lookup at world-frame points (torch ``grid_sample``).

Index convention (identical to iPlanner's ``Pos2Ind``/``NormInds`` + ``grid_sample``): the continuous
index ``h = (p_xy - origin) / resolution`` is normalised by the half map size,
``g = (h - n / 2) / (n / 2)``, and sampled from the transposed array (``[num_y, num_x]``, so world
x runs along the image width) with ``align_corners=False``. The value of cell ``(i, j)`` is read
exactly at its centre ``origin + (i + 0.5, j + 0.5) * resolution``.

Outside a map: ``padding_mode="border"``, i.e. the value of the nearest border cell (zero gradient
once the point is more than half a cell outside). Bicubic interpolation can overshoot slightly
around sharp edges (a cost can be a little below 0).

One batch may mix environments: every sample names its map by ``map_index`` and the maps may have
different shapes and resolutions; samples are grouped by map and each group is one ``grid_sample``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F

from dearllava.costmap.grid import LAYERS, CostMap
from dearllava.errors import ConfigError

MODES = ("bilinear", "bicubic", "nearest")


class CostMapBank:
    """A list of cost maps held as torch tensors on one device.

    Args:
        maps: the cost maps; ``map_index`` values refer to positions in this list.
        device: torch device for the map tensors (and the outputs).
    """

    def __init__(self, maps: Sequence[CostMap] | CostMap, device: torch.device | str = "cpu") -> None:
        if isinstance(maps, CostMap):
            maps = [maps]
        self.maps = list(maps)
        if not self.maps:
            raise ConfigError("CostMapBank needs at least one cost map")
        self.device = torch.device(device)
        # Per layer and map: tensor [1, 1, num_y, num_x] (transposed like iPlanner), or None.
        self._grids: dict[str, list[torch.Tensor | None]] = {}
        for layer in LAYERS:
            grids = []
            for m in self.maps:
                arr = getattr(m, layer)
                grids.append(
                    None if arr is None else torch.as_tensor(arr.T.copy(), device=self.device)[None, None]
                )
            self._grids[layer] = grids
        self._origin = torch.tensor([m.origin for m in self.maps], dtype=torch.float64, device=self.device)
        self._res = torch.tensor([m.resolution for m in self.maps], dtype=torch.float64, device=self.device)
        self._half = torch.tensor(
            [[m.shape[0] / 2.0, m.shape[1] / 2.0] for m in self.maps], dtype=torch.float64, device=self.device
        )

    def __len__(self) -> int:
        return len(self.maps)

    def to(self, device: torch.device | str) -> CostMapBank:
        """A copy of the bank on another device."""
        return CostMapBank(self.maps, device)

    def cost(self, points_world: torch.Tensor, map_index=None, mode: str = "bicubic") -> torch.Tensor:
        """Obstacle cost ``[B, N]`` at world points ``[B, N, 2|3]`` (z ignored). See :meth:`sample`."""
        return self.sample("cost", points_world, map_index, mode)

    def esdf(self, points_world: torch.Tensor, map_index=None, mode: str = "bilinear") -> torch.Tensor:
        """Signed distance ``[B, N]`` (metres, + free / - inside) at world points ``[B, N, 2|3]``."""
        return self.sample("esdf", points_world, map_index, mode)

    def ground(self, points_world: torch.Tensor, map_index=None, mode: str = "bilinear") -> torch.Tensor:
        """Floor height z ``[B, N]`` (world frame, metres) at world points ``[B, N, 2|3]``."""
        return self.sample("ground", points_world, map_index, mode)

    def has_layer(self, layer: str, map_index=None) -> bool:
        """Whether every map (or every map in ``map_index``) has the layer."""
        idx = (
            range(len(self.maps))
            if map_index is None
            else torch.as_tensor(map_index).reshape(-1).unique().tolist()
        )
        return all(self._grids[layer][int(i)] is not None for i in idx)

    def sample(
        self, layer: str, points_world: torch.Tensor, map_index=None, mode: str = "bicubic"
    ) -> torch.Tensor:
        """Interpolated ``layer`` values ``[B, N]`` at world points ``[B, N, 2|3]`` (metres).

        ``map_index``: ``[B]`` integers into the bank (or one int, or None for map 0).
        ``mode``: ``"bilinear"``, ``"bicubic"`` or ``"nearest"``. Differentiable w.r.t. the points
        (except ``"nearest"``). Output dtype follows the points' dtype.
        """
        if layer not in LAYERS:
            raise ConfigError(f"unknown layer {layer!r}; choose one of {LAYERS}")
        if mode not in MODES:
            raise ConfigError(f"unknown interpolation mode {mode!r}; choose one of {MODES}")
        if points_world.dim() != 3 or points_world.shape[-1] not in (2, 3):
            raise ConfigError(f"points must be [B, N, 2|3], got {tuple(points_world.shape)}")
        B, N = points_world.shape[:2]
        index = self._map_index(map_index, B)
        xy = points_world[..., :2]
        dtype = points_world.dtype if points_world.dtype.is_floating_point else torch.float32
        groups = index.unique().tolist()
        if B == 0:
            return torch.zeros(0, N, dtype=dtype, device=points_world.device)
        out = None
        for m in groups:
            grid = self._grids[layer][m]
            if grid is None:
                raise ConfigError(f"cost map {m} has no {layer} layer")
            rows = (index == m).nonzero().squeeze(1)
            p = xy if len(groups) == 1 else xy.index_select(0, rows)
            h = (p.to(torch.float64) - self._origin[m]) / self._res[m]
            g = ((h - self._half[m]) / self._half[m]).to(dtype)
            image = grid.to(dtype).expand(p.shape[0], -1, -1, -1)
            vals = F.grid_sample(image, g[:, None], mode=mode, padding_mode="border", align_corners=False)[
                :, 0, 0
            ]
            if len(groups) == 1:
                return vals
            if out is None:
                out = torch.zeros(B, N, dtype=dtype, device=vals.device)
            out = out.index_copy(0, rows, vals)
        return out

    def _map_index(self, map_index, batch: int) -> torch.Tensor:
        if map_index is None:
            map_index = 0
        index = torch.as_tensor(map_index, device=self.device).long().reshape(-1)
        if index.numel() == 1:
            index = index.expand(batch)
        if index.numel() != batch:
            raise ConfigError(f"map_index has {index.numel()} entries for a batch of {batch}")
        if (index < 0).any() or (index >= len(self.maps)).any():
            raise ConfigError(f"map_index out of range [0, {len(self.maps)}): {index.tolist()}")
        return index
