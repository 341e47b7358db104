"""Turn a trainable planner module into a :class:`dearllava.planning.Planner`."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from dearllava.data.processor import Processor, ProcessorConfig, check_depth, check_rgb
from dearllava.errors import ConfigError
from dearllava.planning import Plan


class ModulePlanner:
    """``plan(depth, goal, **kw) -> Plan`` around an ``nn.Module`` with ``forward(batch) -> PlannerOutput``.

    Args:
        module: the trainable planner (e.g. :class:`~dearllava.models.plannernet.PlannerNet`). If it has
            ``image_size`` (``(H, W)`` pixels), inputs are resized to it (bilinear, anti-aliased, as the
            data pipeline); if it has ``config.max_depth`` (metres), depth beyond it becomes 0 (default 10 m).
        name: planner name reported to the evaluator.
        device: where the module runs.

    ``plan`` inputs: ``depth`` float metres ``[H, W]`` or ``[B, H, W]`` (0, NaN, inf, negative and
    beyond ``max_depth`` = no return); ``goal`` metres in the current robot base frame ``[3]`` or
    ``[B, 3]``; optional ``rgb`` uint8 ``[H, W, 3]`` / ``[B, H, W, 3]`` (passed as ``batch["rgb"]``
    float 0..1 when given). Other keywords are ignored. This is where a query enters the model: its
    images go through :attr:`processor` (:mod:`dearllava.data.processor`: checked, cleaned, resized,
    the same code as the training items), and the module gets a clean batch (:meth:`batch`). Runs in
    eval mode under ``torch.no_grad``. Output in the base frame, metres. Bad input raises
    :class:`~dearllava.errors.ConfigError`.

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

    @property
    def processor(self) -> Processor:
        """The module's :class:`~dearllava.data.processor.Processor` (``max_depth`` metres, ``image_size``)."""
        return Processor(ProcessorConfig(max_depth_m=self._max_depth(), image_size=self.image_size))

    def batch(self, depth, goal, rgb=None) -> dict[str, torch.Tensor]:
        """The module's clean input batch for a query (see the class doc), on :attr:`device`:
        ``depth [B, 1, H, W]`` metres, ``goal [B, 3]`` metres, ``rgb [B, 3, H, W]`` 0..1 when given."""
        proc = self.processor
        depth = check_depth(depth, "plan")
        d = proc.depth(depth[None] if depth.ndim == 2 else depth, "plan")  # [B,1,H,W] clean metres
        b = d.shape[0]
        goal = np.asarray(goal, dtype=np.float32)
        if goal.ndim == 1:
            goal = goal[None]
        if goal.ndim != 2 or goal.shape[1] != 3:
            raise ConfigError(f"plan: goal must be [3] or [B, 3] metres, got shape {list(goal.shape)}")
        if goal.shape[0] != b:
            if goal.shape[0] == 1:
                goal = np.repeat(goal, b, axis=0)
            else:
                raise ConfigError(f"plan: {b} depth images but {goal.shape[0]} goals")
        if not np.isfinite(goal).all():
            raise ConfigError(f"plan: goal must be finite, got {goal.tolist()}")
        batch = {"depth": d.to(self.device), "goal": torch.from_numpy(goal).to(self.device)}
        if rgb is not None:
            rgb = check_rgb(rgb, "plan")
            r = proc.rgb(rgb[None] if rgb.ndim == 3 else rgb, "plan")  # [B,3,H,W] 0..1
            if r.shape[0] != b:
                raise ConfigError(f"plan: {b} depth images but {r.shape[0]} RGB images")
            batch["rgb"] = r.to(self.device)
        return batch

    def plan(self, depth: np.ndarray, goal: np.ndarray, **kwargs) -> Plan:
        batch = self.batch(depth, goal, kwargs.get("rgb"))
        with torch.no_grad():
            out = self.module(batch)
        return out.to_plan()
