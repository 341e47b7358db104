"""Turn a trainable planner module into a :class:`dearllava.planning.Planner`."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from dearllava.data.dataset import clean_depth, resize_image
from dearllava.errors import ConfigError
from dearllava.planning import Plan


class ModulePlanner:
    """``plan(depth, goal, **kw) -> Plan`` around an ``nn.Module`` with ``forward(batch) -> PlannerOutput``.

    Args:
        module: the trainable planner (e.g. :class:`~dearllava.models.plannernet.PlannerNet`). If it has
            ``image_size`` (``(H, W)``), inputs are resized to it (bilinear, anti-aliased, as the data
            pipeline); if it has ``config.max_depth``, depth beyond it becomes 0 (default 10 m).
        name: planner name reported to the evaluator.
        device: where the module runs.

    ``plan`` inputs: ``depth`` float metres ``[H, W]`` or ``[B, H, W]`` (0/NaN = no return);
    ``goal`` metres in the current robot base frame ``[3]`` or ``[B, 3]``; optional ``rgb`` uint8
    ``[H, W, 3]`` / ``[B, H, W, 3]`` (passed as ``batch["rgb"]`` float 0..1 when given). Other keywords
    are ignored. Runs in eval mode under ``torch.no_grad``. Output in the base frame, metres.

    ``batch_planning``: each output row depends on its own inputs only and nothing is kept between
    calls, so the batched evaluation (:mod:`dearllava.eval.batched`) stacks many episodes' requests
    into one call.
    """

    batch_planning = True

    def __init__(self, module: nn.Module, name: str = "iplanner", device: str | torch.device = "cpu"):
        self.module = module.to(device).eval()
        self.name = name
        self.device = torch.device(device)

    @property
    def image_size(self) -> tuple[int, int] | None:
        size = getattr(self.module, "image_size", None)
        return tuple(size) if size is not None else None

    def _max_depth(self) -> float:
        cfg = getattr(self.module, "config", None)
        return float(getattr(cfg, "max_depth", 10.0))

    def plan(self, depth: np.ndarray, goal: np.ndarray, **kwargs) -> Plan:
        depth = np.asarray(depth, dtype=np.float32)
        goal = np.asarray(goal, dtype=np.float32)
        if depth.ndim == 2:
            depth = depth[None]
        if goal.ndim == 1:
            goal = goal[None]
        if depth.ndim != 3 or goal.ndim != 2 or goal.shape[1] != 3:
            raise ConfigError(f"plan: depth must be [H, W] or [B, H, W] and goal [3] or [B, 3]; got {depth.shape}, {goal.shape}")
        if goal.shape[0] != depth.shape[0]:
            if goal.shape[0] == 1:
                goal = np.repeat(goal, depth.shape[0], axis=0)
            else:
                raise ConfigError(f"plan: {depth.shape[0]} depth images but {goal.shape[0]} goals")
        if not np.isfinite(goal).all():
            raise ConfigError(f"plan: goal must be finite, got {goal.tolist()}")
        d = torch.from_numpy(clean_depth(depth, self._max_depth()))[:, None]  # [B,1,H,W]
        batch = {
            "depth": resize_image(d, self.image_size).to(self.device),
            "goal": torch.from_numpy(goal).to(self.device),
        }
        rgb = kwargs.get("rgb")
        if rgb is not None:
            rgb = np.asarray(rgb)
            if rgb.ndim == 3:
                rgb = rgb[None]
            r = torch.from_numpy(rgb.astype(np.float32) / 255.0).permute(0, 3, 1, 2)
            batch["rgb"] = resize_image(r, self.image_size).clamp_(0, 1).to(self.device)
        with torch.no_grad():
            out = self.module(batch)
        return out.to_plan()
