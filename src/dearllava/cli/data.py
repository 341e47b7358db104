"""``dearllava data info PATH [--json]``: what an iPlanner environment folder holds."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser("data", help="inspect iPlanner-format training data")
    sub = p.add_subparsers(dest="data_command", metavar="SUBCOMMAND")
    info = sub.add_parser("info", help="images, pairs, image size, intrinsics and cost map of env folders")
    info.add_argument("path", type=Path, help="an env folder, or a folder of env folders")
    info.add_argument("--json", action="store_true", help="print JSON instead of text")
    info.add_argument("--max-episode", type=int, default=25, help="furthest goal in frames (25)")
    info.add_argument("--goal-step", type=int, default=5, help="frames between goals (5)")
    info.add_argument("--val-fraction", type=float, default=0.1, help="validation share of images (0.1)")
    info.add_argument("--seed", type=int, default=0, help="split seed (0)")
    info.add_argument("--goal-source", choices=("odometry", "freespace", "mixed"), default="odometry",
                      help="goals to summarise: odometry (iPlanner), freespace or mixed (needs the cost map)")
    info.add_argument("--freespace-fraction", type=float, default=0.5, help="mixed: free-space share (0.5)")
    info.add_argument("--goal-max-distance", type=float, default=12.0, help="free-space goals: furthest, m (12)")
    info.set_defaults(func=run_info)
    p.set_defaults(func=lambda args: (p.print_help(), 1)[1])


def run_info(args: argparse.Namespace) -> int:
    from dearllava.data.info import env_folders_under, folder_info, format_info

    cfg = {
        "max_episode": args.max_episode, "goal_step": args.goal_step, "val_fraction": args.val_fraction, "seed": args.seed,
        "goal_source": args.goal_source, "freespace_fraction": args.freespace_fraction,
        "goal_max_distance": args.goal_max_distance,
    }
    infos = [folder_info(d, **cfg) for d in env_folders_under(args.path)]
    if args.json:
        print(json.dumps(infos if len(infos) > 1 else infos[0], indent=2))
    else:
        print("\n\n".join(format_info(i) for i in infos))
    return 0
