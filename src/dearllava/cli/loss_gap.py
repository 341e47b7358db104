"""``dearllava loss-gap --planner SPEC --data DIR ... --out FILE``: a planner's loss against the loss's optimum."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

COMMAND = "loss-gap"
HELP = "score a planner's plans with the imperative loss next to the loss's own optimum (open loop)"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        COMMAND,
        help=HELP,
        description="Mean imperative loss of a planner on the image-goal pairs of iPlanner folders (e.g. worlds "
        "never trained on), next to the per-sample optimum of the same loss and the straight line. A ratio "
        "near 1 means the planner has learned its loss.",
    )
    p.add_argument("--planner", required=True, help="vlm:CKPT, iplanner:CKPT, straight, ...")
    p.add_argument("--data", nargs="+", type=Path, required=True, help="iPlanner env folders with cost maps")
    p.add_argument("--goal-source", choices=("odometry", "freespace", "mixed"), default="odometry",
                   help="goals of the pairs (odometry: iPlanner's)")
    p.add_argument("--goal-max-distance", type=float, default=12.0, help="free-space goal range, m (12)")
    p.add_argument("--loss-gamma", type=float, default=None, help="motion weight (default: the checkpoint's, else 2.0)")
    p.add_argument("--limit", type=int, default=None, help="score a seeded subset of this many pairs")
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--out", type=Path, default=None, help="write the figures as JSON")
    p.set_defaults(func=run)


def _checkpoint_loss_config(spec: str) -> dict | None:
    from dearllava.eval.planners import unwrapped_spec

    spec = unwrapped_spec(spec)  # a refined or mirrored checkpoint is scored on the checkpoint's own loss
    _, _, directory = spec.partition(":")
    if not directory:
        return None
    from dearllava.train.checkpoint import read_loss_config

    return read_loss_config(Path(directory))


def breakdown_lines(breakdown: dict) -> list[str]:
    """Where the gap is, one line per grouping: ratio and share of the summed gap of every group."""
    lines = []
    for key, title in (("by_goal_distance", "goal distance"), ("by_goal_bearing", "goal bearing"),
                       ("by_folder", "folder")):
        parts = [f"{name} {g['ratio']:.2f}x ({100 * g['gap_share']:.0f}% of the gap, {g['pairs']} pairs)"
                 for name, g in breakdown[key].items() if g["pairs"]]
        lines.append(f"  by {title}: " + "; ".join(parts))
    lines.append("  the worst pairs' share of the gap: " + ", ".join(
        f"{k} {100 * v:.0f}%" for k, v in breakdown["tail"].items()))
    return lines


def run(args: argparse.Namespace) -> int:
    from dearllava.data.dataset import DatasetConfig, PlannerDataset
    from dearllava.eval.loss_gap import loss_gap
    from dearllava.eval.planners import make_planner
    from dearllava.losses import ImperativeLossConfig

    saved = _checkpoint_loss_config(args.planner) or {}
    if args.loss_gamma is not None:
        saved["gamma"] = args.loss_gamma
    loss_cfg = ImperativeLossConfig(**saved)
    planner = make_planner(args.planner)
    size = getattr(planner, "image_size", None)
    data_cfg = DatasetConfig(val_fraction=0.0, persist_split=False, goal_source=args.goal_source,
                             goal_max_distance=args.goal_max_distance,
                             image_size=tuple(size) if size else None)
    dataset = PlannerDataset(args.data, "all", data_cfg)
    res = loss_gap(planner, dataset, loss_cfg, batch_size=args.batch_size, limit=args.limit)
    res |= {"planner_spec": args.planner, "data": [str(d) for d in args.data], "goal_source": args.goal_source}
    print(f"{args.planner}: mean loss {res['planner']['total']:.3f}, optimum {res['optimum']['total']:.3f}, "
          f"straight {res['straight']['total']:.3f} -> ratio {res['ratio']:.2f} (straight {res['straight_ratio']:.2f}); "
          f"{100 * res['crossing_rate']:.0f}% of plans touch an obstacle; {res['pairs']} pairs")
    for line in breakdown_lines(res["breakdown"]):
        print(line)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(res, indent=2))
    return 0
