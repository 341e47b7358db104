"""iPlanner's imperative loss, with per-sample cost maps.

``L = alpha * C_obs + beta * C_goal + gamma * C_motion + fear_weight * L_fear (+ height_weight * C_height)``

* ``C_obs``: cost-map value at every trajectory point (base -> world by the sample's odometry),
  summed over the points, averaged over the batch.
* ``C_goal``: ``log(1 + ||goal - last point||)``, averaged over the batch.
* ``C_motion``: ``sum_k | ds_ref - ds_k |`` where ``ds_k`` are the prediction's point spacings and
  ``ds_ref`` the spacings of an evenly spaced straight path to the goal with the same number of
  points; averaged over the batch.
* ``L_fear``: binary cross-entropy of the predicted collision probability ``mu`` against labels
  that are 1 when the maximum cost over the trajectory points (the origin excluded) within the
  first ``fear_ahead_dist`` metres of path length exceeds ``obstacle_threshold``. With the cost
  scale of :mod:`dearllava.costmap.build`, 0.5 means the robot's body touches an obstacle.
* ``C_height`` (optional, off by default): ``|z_world - ground(x, y)|`` summed over points.

``reduction="none"`` gives every term per sample (``[B]``) instead of its batch mean.

Divisions and norms are guarded so that finite inputs never give NaN values or gradients.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import torch
import torch.nn.functional as F

from dearllava.costmap.lookup import CostMapBank
from dearllava.errors import ConfigError
from dearllava.geometry.frames import pose7_to_matrix_torch, transform_points_torch
from dearllava.geometry.spline import straight_reference
from dearllava.losses.imperative_config import ImperativeLossConfig

_NORM_EPS2 = 1e-18  # added under square roots: makes d||x||/dx finite (zero) at x = 0


@dataclass
class LossTerms:
    """Every loss term as a tensor: scalars (batch means) with ``reduction="mean"``, ``[B]`` with
    ``reduction="none"``; ``fear_labels`` is always ``[B]`` float 0/1 (no gradient)."""

    total: torch.Tensor
    obstacle: torch.Tensor
    goal: torch.Tensor
    motion: torch.Tensor
    fear: torch.Tensor
    height: torch.Tensor
    fear_labels: torch.Tensor

    def mean(self) -> LossTerms:
        """The batch means of per-sample terms (what ``reduction="mean"`` gives; ``fear_labels`` kept)."""
        return LossTerms(*(t if f.name == "fear_labels" else t.mean() for f, t in
                           ((f, getattr(self, f.name)) for f in fields(self))))

    def as_dict(self) -> dict[str, float]:
        """Terms as Python floats for logging (batch means; ``fear_labels`` as their mean)."""
        return {f.name: float(getattr(self, f.name).detach().float().mean()) for f in fields(self)}


def _safe_norm(x: torch.Tensor, dim: int = -1) -> torch.Tensor:
    return torch.sqrt((x * x).sum(dim) + _NORM_EPS2)


def _check_shapes(trajectory, fear, goal, odom) -> torch.Tensor:
    if trajectory.dim() != 3 or trajectory.shape[-1] != 3 or trajectory.shape[1] < 2:
        raise ConfigError(f"trajectory must be [B, M>=2, 3], got {tuple(trajectory.shape)}")
    B = trajectory.shape[0]
    fear = fear.reshape(-1)
    if fear.shape[0] != B:
        raise ConfigError(f"fear must have B={B} entries, got {tuple(fear.shape)}")
    if tuple(goal.shape) != (B, 3):
        raise ConfigError(f"goal must be [B, 3] (base frame), got {tuple(goal.shape)}")
    if tuple(odom.shape) not in ((B, 7), (B, 4, 4)):
        raise ConfigError(
            f"odom must be [B, 7] (x, y, z, qx, qy, qz, qw) or [B, 4, 4] T_world_base, got {tuple(odom.shape)}"
        )
    return fear


def fear_labels_from_costs(
    costs: torch.Tensor, spacing: torch.Tensor, ahead_dist: float, threshold: float
) -> torch.Tensor:
    """Collision labels ``[B]``: max cost over points 1..M-1 whose path length is <= ``ahead_dist``.

    ``costs``: ``[B, M]`` per-point cost; ``spacing``: ``[B, M-1]`` distances between points (metres).
    """
    with torch.no_grad():
        arc = torch.cumsum(spacing, dim=1)  # path length from the origin to points 1..M-1
        ahead = torch.where(arc <= ahead_dist, costs[:, 1:], torch.zeros_like(arc))
        return (ahead.max(dim=1).values > threshold).to(costs.dtype)


def worst_mean(per_sample: torch.Tensor, fraction: float) -> torch.Tensor:
    """Mean of the largest ``ceil(fraction * B)`` of ``per_sample`` ``[B]`` values (at least one):
    the batch's worst samples, for weighting hard examples (a CVaR of the term)."""
    if not 0 < fraction <= 1:
        raise ConfigError(f"fraction must be in (0, 1], got {fraction}")
    k = max(1, math.ceil(fraction * per_sample.shape[0]))
    return per_sample.topk(k).values.mean()


def imperative_loss(
    trajectory: torch.Tensor,
    fear: torch.Tensor,
    goal: torch.Tensor,
    odom: torch.Tensor,
    bank: CostMapBank,
    map_index,
    config: ImperativeLossConfig | None = None,
    reduction: str = "mean",
) -> LossTerms:
    """The imperative loss of a batch of predicted trajectories.

    Args:
        trajectory: ``[B, M, 3]`` predicted path, robot base frame of each sample, metres.
        fear: ``[B]`` (or ``[B, 1]``) predicted collision probability mu in [0, 1].
        goal: ``[B, 3]`` goal in the same base frame, metres.
        odom: ``[B, 7]`` ``T_world_base`` as ``[x, y, z, qx, qy, qz, qw]``, or the same transforms as
            ``[B, 4, 4]`` matrices (saves the conversion when one batch is evaluated many times).
        bank: the cost maps; ``map_index`` ``[B]`` (or an int) selects each sample's map.
        config: weights; default :class:`ImperativeLossConfig`.
        reduction: ``"mean"`` (default, what training uses): every term is a scalar, its batch mean;
            ``"none"``: every term (and ``total``) is ``[B]``, one value per sample, whose mean is
            the ``"mean"`` result (up to float rounding).

    Returns:
        :class:`LossTerms` with the total and every (unweighted) term.
    """
    if reduction not in ("mean", "none"):
        raise ConfigError(f"reduction must be 'mean' or 'none', got {reduction!r}")
    config = config or ImperativeLossConfig()
    fear = _check_shapes(trajectory, fear, goal, odom)

    def reduce(per_sample: torch.Tensor) -> torch.Tensor:
        return per_sample.mean() if reduction == "mean" else per_sample

    dtype = trajectory.dtype
    goal = goal.to(dtype)
    M = trajectory.shape[1]

    T_world_base = odom.to(dtype) if odom.dim() == 3 else pose7_to_matrix_torch(odom.to(dtype))
    world = transform_points_torch(T_world_base, trajectory)
    costs = bank.cost(world, map_index, mode=config.cost_mode)  # [B, M]
    obstacle = reduce(costs.sum(dim=1))

    goal_term = reduce(torch.log1p(_safe_norm(goal - trajectory[:, -1])))

    spacing = _safe_norm(trajectory[:, 1:] - trajectory[:, :-1])  # [B, M-1]
    reference = straight_reference(goal, M)
    ref_spacing = _safe_norm(reference[:, 1:] - reference[:, :-1])
    motion = reduce((ref_spacing - spacing).abs().sum(dim=1))

    labels = fear_labels_from_costs(costs, spacing, config.fear_ahead_dist, config.obstacle_threshold)
    mu = fear.to(dtype).clamp(config.fear_eps, 1.0 - config.fear_eps)
    fear_term = F.binary_cross_entropy(mu, labels, reduction=reduction)

    if config.height_weight > 0:
        ground = bank.ground(world, map_index, mode="bilinear")
        height = reduce((world[..., 2] - ground).abs().sum(dim=1))
    else:
        shape = () if reduction == "mean" else (trajectory.shape[0],)
        height = torch.zeros(shape, dtype=dtype, device=trajectory.device)

    total = (
        config.alpha * obstacle
        + config.beta * goal_term
        + config.gamma * motion
        + config.fear_weight * fear_term
        + config.height_weight * height
    )
    return LossTerms(total, obstacle, goal_term, motion, fear_term, height, labels)
