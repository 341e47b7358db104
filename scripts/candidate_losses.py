"""Every candidate plan's imperative loss for a planner with several candidates (``--head-hypotheses``).

    python scripts/candidate_losses.py CKPT DATA_DIR [DATA_DIR ...] [--out FILE.json]

On the loss-gap frames (odometry goals, every pair), prints and stores: the mean loss of the picked candidate, of the
cheapest candidate (a perfect pick), of each candidate alone, how often each is picked and is the cheapest, and how
often the pick is the cheapest. Losses are per pair, with the checkpoint's own loss weights.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from dearllava.data.dataset import DatasetConfig, PlannerDataset
from dearllava.losses import ImperativeLossConfig, imperative_loss
from dearllava.models.registry import load_planner_module


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", type=Path)
    ap.add_argument("data", nargs="+")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    model = load_planner_module(args.checkpoint).eval()
    if int(getattr(model.config, "head_hypotheses", 1)) < 2:
        raise SystemExit(f"{args.checkpoint}: one plan per input (--head-hypotheses 1); nothing to compare")
    loss = ImperativeLossConfig(**json.loads((args.checkpoint / "loss_config.json").read_text()))
    size = tuple(model.image_size) if model.image_size else None
    data = PlannerDataset(args.data, "all", DatasetConfig(val_fraction=0.0, persist_split=False,
                                                          goal_source="odometry", image_size=size))
    bank = data.bank()
    costs, logits = [], []
    with torch.no_grad():
        for b in DataLoader(data, batch_size=32, shuffle=False):
            out = model({"depth": b["depth"], "goal": b["goal"]})
            H = out.candidate_logits.shape[1]
            costs.append(torch.stack([imperative_loss(out.candidate_trajectories[:, h], out.fear, b["goal"], b["odom"],
                                                      bank, b["map_index"], loss, reduction="none").total
                                      for h in range(H)], dim=1))
            logits.append(out.candidate_logits)
    cost, logit = torch.cat(costs), torch.cat(logits)
    pick, cheapest = logit.argmax(dim=1), cost.argmin(dim=1)
    H = cost.shape[1]
    res = {
        "checkpoint": str(args.checkpoint), "data": args.data, "pairs": len(cost),
        "picked_mean": float(cost[torch.arange(len(cost)), pick].mean()),
        "cheapest_mean": float(cost.min(dim=1).values.mean()),
        "candidate_means": [float(v) for v in cost.mean(dim=0)],
        "picked_counts": torch.bincount(pick, minlength=H).tolist(),
        "cheapest_counts": torch.bincount(cheapest, minlength=H).tolist(),
        "pick_is_cheapest": float((pick == cheapest).float().mean()),
    }
    print(json.dumps(res, indent=1))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
