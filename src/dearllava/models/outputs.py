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
        candidates / candidate_trajectories / candidate_logits: a head with several candidate plans
            (``head_hypotheses > 1``; None otherwise): every candidate's keypoints ``[B, H, K, 3]`` and
            trajectory ``[B, H, M, 3]`` (same frame), and their score logits ``[B, H]``; ``keypoints`` and
            ``trajectory`` are the best-scored candidate's.
    """

    keypoints: torch.Tensor
    trajectory: torch.Tensor
    fear: torch.Tensor
    candidates: torch.Tensor | None = None
    candidate_trajectories: torch.Tensor | None = None
    candidate_logits: torch.Tensor | None = None

    def to_plan(self) -> Plan:
        """Detached numpy :class:`~dearllava.planning.Plan` (float32)."""
        return Plan(
            keypoints=self.keypoints.detach().float().cpu().numpy(),
            trajectory=self.trajectory.detach().float().cpu().numpy(),
            fear=self.fear.detach().float().cpu().numpy().reshape(-1),
        )
