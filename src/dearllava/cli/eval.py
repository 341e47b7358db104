"""``dearllava eval``: closed-loop SPL evaluation of a planner on scenario files or suites."""

from __future__ import annotations

import json
from pathlib import Path

COMMAND = "eval"
HELP = "closed-loop evaluation (SPL) of a planner"


def register(subparsers) -> None:
    from dearllava.cli.options import add_option
    from dearllava.eval.episode import EpisodeConfig

    p = subparsers.add_parser(
        COMMAND,
        help=HELP,
        description="Evaluate a planner closed loop. Examples: `dearllava eval --planner oracle --scenario paper "
        "--out outputs/eval_oracle`; `dearllava eval --planner lossopt --scenario paper --limit 2 --out outputs/eval_lossopt`; "
        "`dearllava eval --planner iplanner:ckpt --world indoor:1005 --episodes 10 "
        "--seed 0 --out outputs/ev`.",
    )
    p.add_argument("--planner", required=True,
                   help="oracle | straight | lossopt[:KEY=VALUE,...] | iplanner:CKPT | vlm:CKPT; lossopt is the "
                        "imperative loss's own optimum on the world's training cost map (privileged), KEYs: "
                        "ImperativeLossConfig / LossOptConfig fields, costmap=training|eval, fear=label|off, "
                        "warm_start=true|false (e.g. lossopt:gamma=0.5,iterations=50); refine[KEY=VALUE,...]:SPEC "
                        "re-optimises SPEC's plans on the cost map of their own depth image (beyond the paper; "
                        "what the agent drives; e.g. refine:vlm:CKPT, refine[iterations=30]:vlm:CKPT)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--scenario", action="append", help="scenario file or suite name (repeatable); suites: paper, paper-check, val, val-large, val-check, realworld")
    src.add_argument("--world", help="sample episodes in this world ('<family>:<seed>' or a world folder)")
    p.add_argument("--episodes", type=int, default=10, help="episodes to sample with --world (default 10)")
    p.add_argument("--seed", type=int, default=0, help="episode sampling seed with --world (default 0)")
    p.add_argument("--min-distance", type=float, default=4.0, help="--world: min geodesic start-goal distance (m)")
    p.add_argument("--max-distance", type=float, default=15.0, help="--world: max geodesic start-goal distance (m)")
    p.add_argument("--no-pedestrians", action="store_true", help="--world: remove walking people")
    p.add_argument("--save-scenario", type=Path, help="--world: also write the sampled scenario file here")
    p.add_argument("--out", required=True, type=Path, help="output folder (resumes a matching earlier run)")
    p.add_argument("--workers", type=int, default=1, help="worker processes (results do not depend on it)")
    p.add_argument("--batch-episodes", type=int, default=1, metavar="N",
                   help="step N episodes in lock step and plan them in one batched forward pass (checkpoint "
                        "planners; same results as one at a time; others run sequentially); with --workers N, in each worker")
    p.add_argument("--robot", default="point", help="point | point:RADIUS | hunter (default point, radius 0.3 m)")
    p.add_argument("--limit", type=int, help="only the first K episodes of each scenario")
    p.add_argument("--device", default="cpu", help="torch device for checkpoint planners")
    p.add_argument("--fresh", action="store_true", help="discard results already in --out")
    p.add_argument("--image-scale", type=float, default=1.0,
                   help="render at this fraction of the 640x360 camera; match the training data (e.g. 0.5)")
    add_option(p, EpisodeConfig, "fear_threshold", "--fear-threshold",
               "stop the episode (fear_stop) when the planner's collision probability exceeds this; 1 never "
               "stops; the paper's value")
    from dearllava.cli.navigate import add_reverse_speed

    add_reverse_speed(p)
    p.add_argument("--gif", metavar="SCENARIO/INDEX", help="also write a camera + top-view GIF of this episode")
    p.set_defaults(func=run)


def resolve_scenarios(args):
    """Scenarios from ``--scenario`` (files or suite names) or ``--world`` sampling."""
    from dearllava.eval.scenario import load_scenario, save_scenario
    from dearllava.eval.suites import get_suite, sampled_scenario, suite_names

    if args.world:
        sc = sampled_scenario(args.world, args.episodes, args.seed, args.min_distance, args.max_distance,
                              pedestrians=not args.no_pedestrians)
        if args.save_scenario:
            save_scenario(sc, args.save_scenario)
            print(f"scenario written to {args.save_scenario}")
        return [sc]
    scenarios = []
    suites = suite_names()
    for item in args.scenario:
        if item in suites and not Path(item).exists():
            scenarios.extend(get_suite(item))
        else:
            scenarios.append(load_scenario(item))
    return scenarios


def run(args) -> int:
    from dearllava.cli.navigate import follower_from_args
    from dearllava.errors import ConfigError
    from dearllava.eval.episode import EpisodeConfig
    from dearllava.eval.runner import EvalOptions, evaluate
    from dearllava.safeio import prepare_output_dir

    if args.limit is not None and args.limit < 1:
        raise ConfigError("--limit must be >= 1")
    if args.batch_episodes < 1:
        raise ConfigError(f"--batch-episodes must be >= 1, got {args.batch_episodes}")
    follower = follower_from_args(args)
    prepare_output_dir(args.out)  # a file in the way fails before scenarios are sampled
    scenarios = resolve_scenarios(args)
    options = EvalOptions(robot=args.robot, workers=args.workers, batch_episodes=args.batch_episodes,
                          limit=args.limit, device=args.device,
                          fresh=args.fresh, progress=True,
                          episode=EpisodeConfig(image_scale=args.image_scale, fear_threshold=args.fear_threshold,
                                                **({} if follower is None else {"follower": follower})))
    run_ = evaluate(scenarios, args.planner, args.out, options)
    results = json.loads((args.out / "results.json").read_text(encoding="utf-8"))
    print((args.out / "results.md").read_text(encoding="utf-8"))
    s = results["summary"]
    print(f"SPL {s['spl']:.3f} over {s['episodes']} episodes ({run_.ran} run, {run_.skipped} resumed) "
          f"in {run_.wall_s:.1f} s; results in {args.out}")
    if args.gif:
        from dearllava.eval.runner import episode_gif

        path = episode_gif(run_, args.gif, args.planner, options, args.out)
        print(f"GIF written to {path}")
    return 0
