"""``dearllava navigate --world W --query "injured person" [--start X,Y,YAW] [--checkpoint DIR] --out DIR``.

Grounds the query with the ``grounding`` adapter, then drives to the grounded goal with the
``planning`` adapter in the simulator, and writes a trace (see :mod:`dearllava.agent.trace`).

``dearllava navigate --suite realworld --out DIR`` runs the agent on the ``realworld`` suite's 35
trials instead and writes the I/R/S/SR table (``realworld.md`` / ``realworld.json``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _start(text: str):
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--start must be X,Y,YAW (metres, radians), got {text!r}") from None
    if len(vals) != 3:
        raise argparse.ArgumentTypeError(f"--start must be X,Y,YAW (metres, radians), got {text!r}")
    return tuple(vals)


def register(subparsers) -> None:
    p = subparsers.add_parser("navigate", help="find a named target in a simulated world and drive to it",
                              description=__doc__.split("\n\n")[1])
    p.add_argument("--world", help="built-in NAME:SEED (e.g. campus:1000) or a world folder")
    p.add_argument("--query", help='the target in words, e.g. "injured person"')
    p.add_argument("--suite", choices=("realworld",), default=None,
                   help="run the agent on a whole suite instead of one --world/--query")
    p.add_argument("--traces", action="store_true", help="with --suite: write a trace per trial")
    p.add_argument("--start", type=_start, default=None,
                   help="start pose X,Y,YAW (world frame); default: a free pose that sees the target")
    p.add_argument("--checkpoint", type=Path, default=None,
                   help="folder with planning/ and grounding/ checkpoints (default: the shipped ones)")
    p.add_argument("--robot", choices=("hunter", "point"), default="hunter", help="robot model (hunter: Hunter SE)")
    p.add_argument("--reground-every", type=float, default=None, help="ground again every N metres driven")
    p.add_argument("--seed", type=int, default=0, help="seed of the start sampling")
    p.add_argument("--device", default="cpu")
    p.add_argument("--out", type=Path, required=True, help="trace folder")
    p.set_defaults(func=run)


def run(args) -> int:
    from dearllava.agent.agent import Agent, AgentConfig
    from dearllava.agent.checkpoints import resolve_checkpoints
    from dearllava.agent.indicators import resolve_target, trial_indicators
    from dearllava.agent.trace import write_trace
    from dearllava.errors import ConfigError
    from dearllava.eval.episode import EpisodeConfig
    from dearllava.eval.evalworld import EvalWorld, open_world
    from dearllava.models.grounding.prompt import clean_query
    from dearllava.sim.robot import HunterSEConfig, PointRobotConfig

    if args.query is not None:
        clean_query(args.query)  # an empty query is an error before anything is loaded
    planning_dir, grounding_dir = resolve_checkpoints(args.checkpoint)
    if args.suite:
        from dearllava.eval.suites_realworld import run_realworld, table_markdown

        agent = Agent.from_checkpoints(planning_dir, grounding_dir, args.device,
                                       AgentConfig(reground_every_m=args.reground_every))
        summary = run_realworld(agent, args.out, traces=args.traces)
        print(table_markdown(summary))
        return 0
    if not args.world or args.query is None:
        raise ConfigError("navigate needs --world and --query (or --suite realworld)")
    query = clean_query(args.query)
    env = EvalWorld(open_world(args.world), spec=args.world)
    targets = resolve_target(env.world, query)
    target = targets[0] if len(targets) == 1 else None
    start = args.start
    if start is None:
        if target is None:
            raise ConfigError(f"--start is needed: the query {query!r} does not name exactly one entity of "
                              f"{args.world} (found {len(targets)}), so no start facing it can be chosen")
        from dearllava.eval.suites_realworld import start_facing

        start = start_facing(env, target, args.seed)
    robot = HunterSEConfig() if args.robot == "hunter" else PointRobotConfig()
    agent = Agent.from_checkpoints(planning_dir, grounding_dir, args.device, AgentConfig(reground_every_m=args.reground_every))
    result = agent.run(env, start, query, robot, EpisodeConfig(), record_frames=True)
    ind = trial_indicators(result, target)
    write_trace(result, env, args.out, ind, target, start)
    print(f"{query!r} in {args.world} from {tuple(round(v, 2) for v in start)}: {result.status}"
          + (f" ({result.message})" if result.message else ""))
    print("indicators: " + json.dumps({k: ind[k] for k in ("I", "R", "S", "SR")}))
    print(f"trace in {args.out}")
    return 0 if result.status in ("success", "not_found") else 1
