"""How far a planner is from the optimum of the loss it was trained on, frame by frame (open loop).

For every image-goal pair of a :class:`~dearllava.data.dataset.PlannerDataset` (e.g. frames of worlds
never trained on), the planner's keypoints are scored with the imperative loss on that frame's cost
map, next to the loss's own per-sample optimum (:func:`dearllava.losses.optimum.optimise_keypoints`,
with its fear label as mu) and the straight line to the goal (with its own fear label as mu).
``ratio = planner mean loss / optimum mean loss``: 1.0 means the planner has learned its loss.

Planners go through the one door (``plan(depth, goal) -> Plan``), so learned and reference planners
are scored alike; trajectories are the spline through the plan's keypoints (what training scores).
"""

from __future__ import annotations

import time

import numpy as np
import torch

from dearllava.errors import ConfigError


def _terms(keypoints, fear, batch, bank, config) -> dict[str, torch.Tensor]:
    from dearllava.geometry.spline import spline_trajectory
    from dearllava.losses import imperative_loss

    traj = spline_trajectory(keypoints.float())
    t = imperative_loss(traj, fear.float(), batch["goal"].float(), batch["odom"].float(), bank,
                        batch["map_index"], config, reduction="none")
    return {"total": t.total, "obstacle": t.obstacle, "goal": t.goal, "motion": t.motion, "fear": t.fear,
            "label": t.fear_labels}


def _plan_batch(planner, depth: np.ndarray, goals: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """Keypoints ``[B, K, 3]`` and mu ``[B]``: one batched call, or one call per pair for planners
    that plan one goal at a time (they return a single plan)."""
    plan = planner.plan(depth, goals)
    if plan.keypoints.shape[0] != len(goals):
        if plan.keypoints.shape[0] != 1:
            raise ConfigError(f"loss gap: planner returned {plan.keypoints.shape[0]} plans for {len(goals)} inputs")
        plans = [planner.plan(depth[i], goals[i]) for i in range(len(goals))]
        return (torch.as_tensor(np.concatenate([p.keypoints for p in plans]), dtype=torch.float32),
                torch.as_tensor(np.concatenate([p.fear for p in plans]), dtype=torch.float32))
    return torch.as_tensor(plan.keypoints, dtype=torch.float32), torch.as_tensor(plan.fear, dtype=torch.float32)


def loss_gap(planner, dataset, loss_config=None, solver=None, batch_size: int = 32, limit: int | None = None,
             seed: int = 0) -> dict:
    """Mean imperative-loss terms of ``planner``, the optimum and the straight line on ``dataset``.

    ``limit``: score a seeded random subset of that many pairs (None: all). Returns a JSON-ready dict
    with ``planner`` / ``optimum`` / ``straight`` term means, ``ratio`` (planner / optimum total),
    ``straight_ratio``, and ``crossing_rate`` (share of the planner's plans whose fear label is 1,
    i.e. whose first metres pass where the body touches an obstacle).
    """
    from torch.utils.data import DataLoader, Subset

    from dearllava.geometry.spline import straight_reference
    from dearllava.losses import ImperativeLossConfig
    from dearllava.losses.optimum import LossOptConfig, optimise_keypoints

    loss_config = loss_config or ImperativeLossConfig()
    solver = solver or LossOptConfig()
    if len(dataset) == 0:
        raise ConfigError("loss gap: the dataset has no image-goal pairs")
    items = dataset
    if limit is not None and limit < len(dataset):
        idx = torch.randperm(len(dataset), generator=torch.Generator().manual_seed(seed))[:limit]
        items = Subset(dataset, sorted(idx.tolist()))
    bank = dataset.bank()
    sums: dict[str, dict[str, float]] = {k: {} for k in ("planner", "optimum", "straight")}
    n, t_plan, t0 = 0, 0.0, time.perf_counter()
    K = solver.num_keypoints
    for batch in DataLoader(items, batch_size=batch_size, shuffle=False, num_workers=0):
        B = int(batch["goal"].shape[0])
        depth = batch["depth"][:, 0].numpy() if "depth" in batch else np.zeros((B, 1, 1), np.float32)
        t = time.perf_counter()
        kp, fear = _plan_batch(planner, depth, batch["goal"].numpy())
        t_plan += time.perf_counter() - t
        scored = {"planner": _terms(kp, fear, batch, bank, loss_config)}
        best = optimise_keypoints(batch["goal"].float(), batch["odom"].float(), bank, batch["map_index"],
                                  loss_config, solver)
        scored["optimum"] = _terms(best.keypoints, best.fear, batch, bank, loss_config)
        line = straight_reference(batch["goal"].float(), K + 1)[:, 1:]
        label = _terms(line, torch.zeros(B), batch, bank, loss_config)["label"]
        scored["straight"] = _terms(line, label, batch, bank, loss_config)
        for who, terms in scored.items():
            for k, v in terms.items():
                sums[who][k] = sums[who].get(k, 0.0) + float(v.detach().sum())
        n += B
    means = {who: {k: v / n for k, v in s.items()} for who, s in sums.items()}
    opt = max(means["optimum"]["total"], 1e-9)
    return {
        "pairs": n,
        "planner": means["planner"],
        "optimum": means["optimum"],
        "straight": means["straight"],
        "ratio": means["planner"]["total"] / opt,
        "straight_ratio": means["straight"]["total"] / opt,
        "crossing_rate": means["planner"]["label"],
        "loss_config": {k: getattr(loss_config, k) for k in ("alpha", "beta", "gamma", "fear_weight")},
        "planner_ms_per_pair": 1000 * t_plan / n,
        "time_s": time.perf_counter() - t0,
    }
