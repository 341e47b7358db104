"""What every trainable planner's ``forward(batch)`` returns."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from dearllava.planning import Plan


@dataclass
class PlannerOutput:
    """Output of a trainable planner (torch tensors, differentiable).

    Attributes:
        keypoints: ``[B, K, 3]`` metres, robot base frame of the input image (origin not included).
        trajectory: ``[B, M, 3]`` metres, base frame: the spline through the origin and the keypoints.
        fear: ``[B]`` collision probability mu in [0, 1].
    """

    keypoints: torch.Tensor
    trajectory: torch.Tensor
    fear: torch.Tensor

    def to_plan(self) -> Plan:
        """Detached numpy :class:`~dearllava.planning.Plan` (float32)."""
        return Plan(
            keypoints=self.keypoints.detach().float().cpu().numpy(),
            trajectory=self.trajectory.detach().float().cpu().numpy(),
            fear=self.fear.detach().float().cpu().numpy().reshape(-1),
        )
