"""The learned input embedding of the ``<goal>`` token (both goal encodings).

``text``: ``e_goal = t`` (a trained vector ``t [d]``; the coordinates are in the prompt text).
``embedding``: ``e_goal = t + W g + b`` with ``g = (x, y, z)`` the goal in the robot base frame
(metres) scaled by ``1 / goal_scale``; ``W`` starts at a quarter of the token embedding scale.

``t`` starts as a random vector at the scale of the base input embeddings (like a fresh token
row). Kept in float32 and cast to the backbone dtype when written into the input embeddings; the
base embedding matrix is not trained.
"""

from __future__ import annotations

import torch
from torch import nn

from dearllava.errors import ConfigError


class GoalEncoder(nn.Module):
    """``goal [B, 3]`` (base frame, metres) -> ``<goal>`` input embeddings ``[B, d]`` (float32)."""

    def __init__(
        self,
        hidden: int,
        encoding: str,
        embedding_std: float = 0.02,
        goal_scale: float = 5.0,
    ):
        super().__init__()
        if encoding not in ("text", "embedding"):
            raise ConfigError(f"goal encoding must be 'text' or 'embedding', got {encoding!r}")
        self.encoding = encoding
        self.goal_scale = float(goal_scale)
        self.token = nn.Parameter(torch.randn(hidden) * float(embedding_std))
        if encoding == "embedding":
            self.proj = nn.Linear(3, hidden)
            with torch.no_grad():
                # embedding_std: the spread of ordinary token embeddings (the planner passes the base
                # matrix's std). W g / goal_scale starts at a quarter of |t| for a goal goal_scale
                # metres away, so after the language model's RMS normalisation the goal token's
                # state is still close to linear in g (t dominates) -- easier for the head to read.
                nn.init.normal_(self.proj.weight, std=0.25 * float(embedding_std))
                nn.init.zeros_(self.proj.bias)
        else:
            self.proj = None

    def forward(self, goal: torch.Tensor) -> torch.Tensor:
        g = goal.float()
        e = self.token.unsqueeze(0).expand(g.shape[0], -1)
        if self.proj is not None:
            e = e + self.proj(g / self.goal_scale)
        return e
