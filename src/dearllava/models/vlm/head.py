"""Trajectory prediction head: pool the multimodal hidden states, then an MLP to keypoints and fear.

Sizes (defaults: the paper's head on a hidden size ``d``)::

    h [B, T, d] --pool--> h_bar [B, d] --fc1--> 1024 --fc2--> 512 --fc3--> K x 3 keypoints
                                          \\--fear1--> 128 --fear2--> 1 --sigmoid--> mu

(ReLU between layers; the fear branch leaves from the 1024-wide layer, as iPlanner's decoder.)
With ``d = 4096`` and attention pooling this is 4,863,249 parameters (the paper: "about 4.9 M").

Two options go beyond the paper (both off in :class:`HeadConfig`'s paper setting):

* ``goal_skip``: the goal ``g / goal_scale`` (robot base frame) is concatenated to the pooled vector
  before ``fc1`` (3 more inputs), so the MLP reads the goal exactly instead of through the
  backbone's hidden state.
* ``keypoints = "straight_residual"``: ``fc3`` predicts offsets from the evenly spaced straight line
  to the goal, ``k_i = (i / K) g + delta_i`` (i = 1..K), with ``fc3`` initialised to zero, so an
  untrained head plans the straight line and learning only has to bend it round obstacles.
* ``hypotheses = H > 1``: ``fc3`` predicts H candidate keypoint sets and a ``score`` layer (from the
  512-wide layer) one logit each; the plan is the best-scored candidate. Training (see
  :class:`~dearllava.train.task.PlanningTask`) scores every candidate on the imperative loss, trains
  the cheapest of each sample and teaches the score to pick it, so the head can hold a detour left *and*
  one right of an obstacle instead of one plan between them. Candidate ``h >= 1`` starts bent sideways
  (:func:`hypothesis_offsets`); the score starts at zero, so an untrained choice is candidate 0.

The head always runs in float32 (hidden states of a bf16 backbone are cast up first).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from dearllava.errors import ConfigError
from dearllava.models.vlm.config import KEYPOINT_MODES, POOLINGS, check_head_options  # noqa: F401 - re-exported


class AttentionPooling(nn.Module):
    """A learned score per token, softmax over the (unpadded) sequence, weighted sum of the states.

    With ``queries`` > 1 (beyond the paper), ``queries`` independent score vectors each pool the
    sequence and the pooled vectors are concatenated (``[B, queries * d]``): a small backbone's
    hidden size is a narrow channel for a whole depth image, and each query can gather another
    region. Query 0 starts as the masked mean (or on ``<goal>``, :meth:`anchor`); the others start
    from small random scores so that they differ.
    """

    def __init__(self, hidden: int, queries: int = 1):
        super().__init__()
        if queries < 1:
            raise ConfigError(f"pooling queries must be >= 1, got {queries}")
        self.queries = queries
        self.score = nn.Linear(hidden, queries)
        nn.init.zeros_(self.score.weight)  # start as the masked mean; the scores are learned
        nn.init.zeros_(self.score.bias)
        if queries > 1:
            with torch.no_grad():
                self.score.weight[1:].normal_(0.0, hidden ** -0.5)

    @torch.no_grad()
    def anchor(self, h: torch.Tensor, index: int, weight: float = 0.5) -> float:
        """Initialise the scores so that token ``index`` of the sequence ``h [T, d]`` gets ``weight``.

        The score vector is set along ``h[index] - mean(other tokens)`` with the length that gives
        token ``index`` the softmax weight ``weight`` on ``h`` (found by bisection); the bias is 0.
        Used to start the pooling on the ``<goal>`` token (see ``VLMPlannerConfig.pool_init``):
        with uniform scores a single token holds 1/T of the pooled vector, and the head needs
        hundreds of steps to find it. Returns the scale used.
        """
        h = h.float()
        others = torch.cat([h[:index], h[index + 1 :]])
        u = h[index] - others.mean(0)
        u = u / u.norm().clamp_min(1e-12)
        proj = h @ u

        def w_at(c: float) -> float:
            return float(torch.softmax(c * proj, dim=0)[index])

        lo, hi = 0.0, 1.0
        while w_at(hi) < weight and hi < 1e6:
            hi *= 2.0
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if w_at(mid) < weight else (lo, mid)
        self.score.weight[0].copy_((hi * u).to(self.score.weight))
        self.score.bias[0].zero_()
        return hi

    def forward(self, h: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """``h [B, T, d]``, ``mask [B, T]`` (1 = real token) -> ``[B, queries * d]``."""
        scores = self.score(h).masked_fill(~mask.bool()[..., None], float("-inf"))  # [B, T, Q]
        weights = torch.softmax(scores, dim=1)
        return torch.einsum("btq,btd->bqd", weights, h).flatten(1)


class MeanPooling(nn.Module):
    """Masked mean over the sequence (the paper's ablation); no parameters."""

    def forward(self, h: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        m = mask.to(h.dtype).unsqueeze(-1)
        return (h * m).sum(dim=1) / m.sum(dim=1).clamp_min(1.0)


@dataclass
class HeadConfig:
    """Trajectory head sizes.

    Attributes:
        hidden: backbone hidden size ``d`` (4096 for Vicuna-7B, 128 for ``tiny``).
        pooling: ``"attention"`` (the paper) or ``"mean"`` (ablation).
        num_keypoints: K (5). widths: MLP widths (1024, 512). fear_width: fear branch width (128).
        keypoints: ``"absolute"`` (the paper: ``fc3`` outputs the keypoints) or
            ``"straight_residual"`` (offsets from the straight line to the goal; see module doc).
        goal_skip: feed ``goal / goal_scale`` to ``fc1`` beside the pooled vector (False: the paper).
        goal_scale: metres per unit of the skipped goal (5.0).
        pool_queries: attention-pooling queries (1: the paper; more: see :class:`AttentionPooling`).
        hypotheses: candidate plans H (1: the paper; more: see the module doc).
    """

    hidden: int
    pooling: str = "attention"
    num_keypoints: int = 5
    widths: tuple[int, int] = (1024, 512)
    fear_width: int = 128
    keypoints: str = "absolute"
    goal_skip: bool = False
    goal_scale: float = 5.0
    pool_queries: int = 1
    hypotheses: int = 1

    def __post_init__(self) -> None:
        check_head_options(self.pooling, self.keypoints, self.pool_queries)
        if self.hypotheses < 1:
            raise ConfigError(f"hypotheses must be >= 1, got {self.hypotheses}")
        if self.goal_scale <= 0:
            raise ConfigError(f"goal_scale must be positive, got {self.goal_scale}")
        if self.hidden < 1 or self.num_keypoints < 1:
            raise ConfigError(f"bad head sizes hidden={self.hidden}, num_keypoints={self.num_keypoints}")
        self.widths = tuple(int(w) for w in self.widths)


def hypothesis_offsets(hypotheses: int, num_keypoints: int, step_m: float = 1.0) -> torch.Tensor:
    """Starting bends of the candidate plans, ``[H, K, 3]`` metres in the robot base frame (y left).

    Candidate 0 is not bent; candidate ``h`` is pushed sideways by ``a sin(pi i / K)`` at keypoint
    ``i = 1..K`` (the last keypoint, on the goal, is not moved), with ``a = +step_m, -step_m,
    +2 step_m, -2 step_m, ...`` for ``h = 1, 2, 3, 4, ...``: a detour left, one right, wider ones."""
    frac = torch.arange(1, num_keypoints + 1, dtype=torch.float32) / num_keypoints
    bump = torch.sin(torch.pi * frac)
    bump[-1] = 0.0
    out = torch.zeros(hypotheses, num_keypoints, 3)
    for h in range(1, hypotheses):
        out[h, :, 1] = (1.0 if h % 2 else -1.0) * step_m * ((h + 1) // 2) * bump
    return out


class TrajectoryHead(nn.Module):
    """Pooled hidden state -> ``keypoints [B, K, 3]`` (robot base frame, metres) and ``fear [B]`` in [0, 1]."""

    def __init__(self, config: HeadConfig):
        super().__init__()
        self.config = config
        d = config.hidden
        w1, w2 = config.widths
        self.pool = AttentionPooling(d, config.pool_queries) if config.pooling == "attention" else MeanPooling()
        self.fc1 = nn.Linear(d * config.pool_queries + (3 if config.goal_skip else 0), w1)
        self.fc2 = nn.Linear(w1, w2)
        self.fc3 = nn.Linear(w2, config.hypotheses * config.num_keypoints * 3)
        self.fear1 = nn.Linear(w1, config.fear_width)
        self.fear2 = nn.Linear(config.fear_width, 1)
        self.act = nn.ReLU()
        if config.keypoints == "straight_residual":
            nn.init.zeros_(self.fc3.weight)  # start on the straight line to the goal
            nn.init.zeros_(self.fc3.bias)
        if config.hypotheses > 1:
            self.score = nn.Linear(w2, config.hypotheses)
            nn.init.zeros_(self.score.weight)  # no preference: the first candidate until trained
            nn.init.zeros_(self.score.bias)
            with torch.no_grad():
                self.fc3.bias += hypothesis_offsets(config.hypotheses, config.num_keypoints).flatten()

    def grow_hypotheses(self, state: dict) -> dict:
        """A one-candidate head's ``state`` (its ``fc3`` for K keypoints, no ``score``) as this head's: every
        candidate starts as that head's plan plus its :func:`hypothesis_offsets` bend, and the score at
        zero, so the grown head drives exactly as the saved one (candidate 0). Other states are returned as
        they are (the loader then checks them)."""
        cfg = self.config
        w, b = state.get("fc3.weight"), state.get("fc3.bias")
        if cfg.hypotheses == 1 or "score.weight" in state or w is None or b is None \
                or w.shape[0] != cfg.num_keypoints * 3:
            return state
        H = cfg.hypotheses
        offsets = hypothesis_offsets(H, cfg.num_keypoints).flatten().to(b.dtype)
        return dict(state) | {
            "fc3.weight": w.repeat(H, 1),
            "fc3.bias": b.repeat(H) + offsets,
            "score.weight": torch.zeros_like(self.score.weight),
            "score.bias": torch.zeros_like(self.score.bias),
        }

    def forward(
        self, hidden: torch.Tensor, mask: torch.Tensor, goal: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``hidden [B, T, d]`` (any dtype), ``mask [B, T]``, ``goal [B, 3]`` (robot base frame, m;
        needed with ``goal_skip`` or ``straight_residual``) -> ``(keypoints [B, K, 3] base frame m,
        fear [B])``, float32; with several hypotheses the best-scored candidate's keypoints."""
        candidates, logits, fear = self.forward_hypotheses(hidden, mask, goal)
        return select_hypothesis(candidates, logits), fear

    def forward_hypotheses(
        self, hidden: torch.Tensor, mask: torch.Tensor, goal: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """As :meth:`forward`, but every candidate: ``(keypoints [B, H, K, 3] base frame m, score logits
        [B, H], fear [B])``, float32 (``H = 1``: logits are zero)."""
        cfg = self.config
        if goal is None and (cfg.goal_skip or cfg.keypoints != "absolute"):
            raise ConfigError("this trajectory head needs the goal (goal_skip / straight_residual)")
        h = hidden.float()
        with torch.autocast(device_type=h.device.type, enabled=False):
            pooled = self.pool(h, mask)
            if cfg.goal_skip:
                pooled = torch.cat([pooled, goal.float().to(pooled.device) / cfg.goal_scale], dim=-1)
            x = self.act(self.fc1(pooled))
            fear = torch.sigmoid(self.fear2(self.act(self.fear1(x)))).squeeze(-1)
            x2 = self.act(self.fc2(x))
            keypoints = self.fc3(x2).view(-1, cfg.hypotheses, cfg.num_keypoints, 3)
            if cfg.keypoints == "straight_residual":
                frac = torch.arange(1, cfg.num_keypoints + 1, device=keypoints.device, dtype=keypoints.dtype)
                frac = frac / cfg.num_keypoints
                keypoints = keypoints + frac[None, None, :, None] * goal.float().to(keypoints.device)[:, None, None, :]
            logits = self.score(x2) if cfg.hypotheses > 1 else keypoints.new_zeros(keypoints.shape[:2])
        return keypoints, logits, fear


def select_hypothesis(candidates: torch.Tensor, logits: torch.Tensor, index: torch.Tensor | None = None) -> torch.Tensor:
    """``candidates [B, H, ...]`` (keypoints ``[B, H, K, 3]`` or trajectories ``[B, H, M, 3]``) -> ``[B, ...]``:
    each row's candidate ``index [B]`` (default: the best score of ``logits [B, H]``; ties go to the lowest
    index)."""
    if index is None:
        index = logits.argmax(dim=1)
    return candidates[torch.arange(candidates.shape[0], device=candidates.device), index.to(candidates.device)]
