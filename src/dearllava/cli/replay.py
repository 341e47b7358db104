"""``dearllava replay BAG --query "..." --out DIR``: the agent on a recorded bag, actuating nothing.

Feeds the bag's RGB, depth, camera info and odometry (topics and frames of ``robot.yaml``) in stamp order
into the robot runtime on a simulated clock (the bag's stamps), ticks at the control rate and writes the
trace ``navigate`` writes: the grounding frames with the box, a top view of the recorded odometry with the
planned paths and the goal, and ``replay.json`` with every status record. Commands are computed, never sent.
"""

from __future__ import annotations

import time
from pathlib import Path

COMMAND = "replay"
HELP = "run the agent on a recorded ROS bag without actuating anything"


def register(subparsers) -> None:
    p = subparsers.add_parser(COMMAND, help=HELP, description=__doc__.split("\n\n")[1])
    p.add_argument("bag", type=Path, help="a ROS 1 .bag file or a ROS 2 bag folder (sqlite3 or MCAP)")
    p.add_argument("--query", required=True, help='the target in words, e.g. "injured person"')
    p.add_argument("--out", type=Path, default=Path("outputs/replay"), help="trace folder (outputs/replay)")
    p.add_argument("--config", type=Path, default=None, help="robot.yaml: topics, frames, runtime rules, agent")
    p.add_argument("--checkpoint", type=Path, default=None, help="planning/ + grounding/ folder (agent.checkpoint)")
    p.add_argument("--device", default=None, help="torch device (agent.device)")
    p.add_argument("--query-at", type=float, default=0.0, help="give the query this many seconds into the bag (0)")
    p.add_argument("--duration", type=float, default=None, help="replay at most this many seconds of the bag")
    p.set_defaults(func=run)


def run(args) -> int:
    from dearllava.robot.config import RobotRunConfig
    from dearllava.robot.node import build_agent
    from dearllava.robot.replay import ReplayConfig, check_bag, replay_bag

    cfg = RobotRunConfig.from_yaml(args.config) if args.config is not None else RobotRunConfig()
    if args.checkpoint is not None:
        cfg.agent.checkpoint = str(args.checkpoint)
    if args.device is not None:
        cfg.agent.device = args.device
    check_bag(args.bag, cfg)  # a missing bag or topic fails before the models load
    tic = time.perf_counter()
    print(f"[replay] loading the agent ({cfg.agent.checkpoint or 'shipped checkpoints'}, {cfg.agent.device}) ...",
          flush=True)
    agent = build_agent(cfg.agent)
    t = cfg.topics
    print(f"[replay] {args.bag}: reading {t.rgb.name}, {t.depth.name}, {t.camera_info.name}, {t.odometry.name}; "
          f"query {args.query!r}; nothing is published", flush=True)
    res = replay_bag(args.bag, args.query, args.out, agent, cfg,
                     ReplayConfig(query_at_s=args.query_at, duration_s=args.duration))
    for g in res.groundings:
        print(f"[replay] grounding at {g.stamp_s - res.first_stamp_s:.2f} s: {g.raw!r} -> {g.status}"
              f"{' box ' + str([round(v, 3) for v in g.box]) if g.box else ''}", flush=True)
    print(f"[replay] {res.summary()}", flush=True)
    print(f"[replay] done in {time.perf_counter() - tic:.1f} s; trace in {args.out}", flush=True)
    return 0
