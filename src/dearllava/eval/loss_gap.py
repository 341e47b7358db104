"""How far a planner is from the optimum of the loss it was trained on, frame by frame (open loop).

For every image-goal pair of a :class:`~dearllava.data.dataset.PlannerDataset` (e.g. frames of worlds
never trained on), the planner's keypoints are scored with the imperative loss on that frame's cost
map, next to the loss's own per-sample optimum (:func:`dearllava.losses.optimum.optimise_keypoints`,
with its fear label as mu) and the straight line to the goal (with its own fear label as mu).
``ratio = planner mean loss / optimum mean loss``: 1.0 means the planner has learned its loss.

Planners go through the one door (``plan(depth, goal) -> Plan``), so learned and reference planners
are scored alike; trajectories are the spline through the plan's keypoints (what training scores).

Where the gap is (``breakdown``): the same totals over groups of pairs, by the goal's distance and
bearing in the base frame at the frame (x forward, y left; metres, degrees), and by data folder, and
``tail``: the share of the summed gap (planner - optimum, over pairs) held by the worst 5 %, 10 % and
25 % of pairs. A gap held by a few pairs is a few bad plans, not a uniformly weak planner.
"""

from __future__ import annotations

import time
from pathlib import Path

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


#: Groups of :func:`gap_breakdown`: goal distance bands (metres) and |bearing| bands (degrees; 90 and
#: more: behind the robot).
DISTANCE_BANDS_M = ((0.0, 2.0), (2.0, 4.0), (4.0, float("inf")))
BEARING_BANDS_DEG = ((0.0, 30.0), (30.0, 90.0), (90.0, 180.01))
TAIL_SHARES = (0.05, 0.10, 0.25)


def _band_name(lo: float, hi: float, unit: str) -> str:
    if hi == float("inf"):
        return f">= {lo:g} {unit}"
    return f"{lo:g}-{min(hi, 180.0):g} {unit}"


def gap_breakdown(planner_total: np.ndarray, optimum_total: np.ndarray, goals: np.ndarray,
                  folders: list[str]) -> dict:
    """Per-group totals of a loss gap (module doc): ``{"by_goal_distance", "by_goal_bearing", "by_folder"}``
    each ``{group: {"pairs", "planner", "optimum", "ratio", "gap_share"}}``, and ``tail``.

    ``planner_total`` / ``optimum_total``: per-pair losses ``[N]``; ``goals``: ``[N, 3]`` base frame,
    metres; ``folders``: each pair's data folder name.
    """
    p, o = np.asarray(planner_total, np.float64), np.asarray(optimum_total, np.float64)
    g = np.asarray(goals, np.float64).reshape(-1, 3)
    gap = p - o
    total_gap = float(gap.sum())

    def group(mask) -> dict:
        n = int(mask.sum())
        if n == 0:
            return {"pairs": 0}
        pm, om = float(p[mask].mean()), float(o[mask].mean())
        return {"pairs": n, "planner": pm, "optimum": om, "ratio": pm / max(om, 1e-9),
                "gap_share": float(gap[mask].sum()) / total_gap if total_gap > 0 else float("nan")}

    dist = np.hypot(g[:, 0], g[:, 1])
    bearing = np.degrees(np.abs(np.arctan2(g[:, 1], g[:, 0])))
    names = np.asarray(folders)
    worst = np.sort(gap)[::-1]
    tail = {f"worst {round(100 * q)}%": (float(worst[:max(1, round(q * len(gap)))].sum()) / total_gap
                                        if total_gap > 0 else float("nan")) for q in TAIL_SHARES}
    return {
        "by_goal_distance": {_band_name(lo, hi, "m"): group((dist >= lo) & (dist < hi)) for lo, hi in DISTANCE_BANDS_M},
        "by_goal_bearing": {_band_name(lo, hi, "deg"): group((bearing >= lo) & (bearing < hi))
                            for lo, hi in BEARING_BANDS_DEG},
        "by_folder": {str(f): group(names == f) for f in dict.fromkeys(folders)},
        "tail": tail,
    }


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
    per_pair: dict[str, list] = {"planner": [], "optimum": [], "goal": [], "folder": []}
    folder_names = [getattr(env, "path", None) for env in getattr(dataset, "envs", [])]
    folder_names = [Path(f).name if f is not None else str(k) for k, f in enumerate(folder_names)]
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
        per_pair["planner"].append(scored["planner"]["total"].detach().double().numpy())
        per_pair["optimum"].append(scored["optimum"]["total"].detach().double().numpy())
        per_pair["goal"].append(batch["goal"].double().numpy())
        per_pair["folder"] += [folder_names[int(k)] if int(k) < len(folder_names) else str(int(k))
                               for k in batch["map_index"]]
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
        "breakdown": gap_breakdown(np.concatenate(per_pair["planner"]), np.concatenate(per_pair["optimum"]),
                                   np.concatenate(per_pair["goal"]), per_pair["folder"]),
    }
