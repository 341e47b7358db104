"""``dearllava navigate --world W --query "injured person" [--start X,Y,YAW] [--checkpoint DIR] --out DIR``.

Grounds the query with the ``grounding`` adapter, then drives to the grounded goal with the
``planning`` adapter in the simulator, and writes a trace (see :mod:`dearllava.agent.trace`).

``dearllava navigate --suite realworld --out DIR`` runs the agent on the ``realworld`` suite's 35
trials instead and writes the I/R/S/SR table (``realworld.md`` / ``realworld.json``); ``--suite realworld-check``
runs the 70 trials of other worlds meant for choosing between adapters (``realworld-check.md`` / ``.json``).

I (the target was grounded) is judged against every entity the query describes. The printed outcome
says what the run reached: "success" only when the goal it stopped at is a target; a run that
reached a goal on another object is reported as such, with the entity nearest to its goal (exit
code 1, like any other failed run; "not found" exits 0).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from dearllava.agent.reground import RegroundConfig

# Light to import (no torch): every ``dearllava`` start imports this module for COMMAND and HELP, and
# ``demo`` takes _start from it. register() and run() import the agent and the projection rules.
COMMAND = "navigate"
#: ``--suite`` choices: the keys of ``dearllava.eval.suites_realworld.AGENT_SUITES`` (written out so that
#: the parser needs no numpy; a test keeps them equal)
AGENT_SUITE_NAMES = ("realworld", "realworld-check")
HELP = "find a named target in a simulated world and drive to it"


def _start(text: str):
    """``X,Y,YAW`` -> three floats. Finite, inside the world and footprint free are checked by
    :func:`dearllava.agent.navigate.navigate_once` (as a scenario's starts), with one-line errors."""
    from dearllava.errors import echo

    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--start must be X,Y,YAW (metres, radians), got {echo(text)}") from None
    if len(vals) != 3:
        raise argparse.ArgumentTypeError(f"--start must be X,Y,YAW (metres, radians), got {echo(text)}")
    return tuple(vals)


def reground_config(args) -> RegroundConfig:
    """The :class:`RegroundConfig` of ``--reground-near / --reground-every / --reground-gate / --no-reground``.

    Defaults: the near-target rule with jump rejection. ``--reground-every N`` alone is the older rule
    (every N m, every re-grounded goal taken); with ``--reground-near D...`` both rules fire.
    """
    from dataclasses import replace

    from dearllava.agent.reground import RegroundConfig

    if getattr(args, "no_reground", False):
        return RegroundConfig.off()
    near, every, gate = getattr(args, "reground_near", None), getattr(args, "reground_every", None), \
        getattr(args, "reground_gate", None)
    if every is not None and near is None:
        cfg = RegroundConfig.periodic(every)
    else:
        cfg = RegroundConfig(**({} if near is None else {"near_m": tuple(near)}), every_m=every)
    return cfg if gate is None else replace(cfg, gate=bool(gate))


def add_reverse_speed(parser) -> None:
    """``--reverse-speed`` (shared with ``eval``): the Ackermann follower's multi-point turns."""
    from dearllava.cli.options import add_option
    from dearllava.control.follower import PurePursuitConfig

    add_option(parser, PurePursuitConfig, "reverse_speed", "--reverse-speed",
               "Hunter SE: back up at this speed (m/s) with opposite lock when the plan's next point is behind "
               "it or sharper than its 1.3 m turning radius (a multi-point turn; the camera looks forward, "
               "so it backs up blind); 0 never reverses, as in the paper", metavar="M/S")
    add_option(parser, PurePursuitConfig, "reverse_on", "--reverse-on", "with --reverse-speed: back up when the "
               "next point is behind or too sharp (behind_or_sharp), or only when it is behind (behind)",
               choices=("behind_or_sharp", "behind"))


def follower_from_args(args):
    """The :class:`PurePursuitConfig` of ``--reverse-speed`` / ``--reverse-on`` (None when left at the
    default: never reversing)."""
    from dearllava.control.follower import PurePursuitConfig
    from dearllava.errors import ConfigError

    v = getattr(args, "reverse_speed", 0.0)
    if not (math.isfinite(v) and v >= 0):
        raise ConfigError(f"--reverse-speed must be >= 0 (m/s), got {v!r}")
    on = getattr(args, "reverse_on", PurePursuitConfig.reverse_on)
    return None if v == 0 else PurePursuitConfig(reverse_speed=float(v), reverse_on=on)


def register(subparsers) -> None:
    # Defaults of --reground-near and --projection (light modules: no torch).
    from dearllava.agent.reground import RegroundConfig
    from dearllava.models.grounding.mirror import (
        AGENT_FUSE,
        AGENT_NOT_FOUND_VOTES,
        AGENT_SHIFT_MIRROR,
        AGENT_VIEW_SHIFT_PX,
        FUSE_RULES,
    )
    from dearllava.models.grounding.projection import PROJECTION_RULES, ProjectionConfig

    p = subparsers.add_parser(COMMAND, help=HELP, description=__doc__.split("\n\n")[1])
    p.add_argument("--world", help="built-in NAME:SEED (e.g. campus:1000) or a world folder")
    p.add_argument("--query", help='the target in words, e.g. "injured person"')
    p.add_argument("--suite", choices=AGENT_SUITE_NAMES, default=None,
                   help="run the agent on a whole suite instead of one --world/--query: realworld (the paper's 35 "
                        "trials) or realworld-check (70 more in other worlds, to choose between adapters)")
    p.add_argument("--traces", action="store_true", help="with --suite: write a trace per trial")
    p.add_argument("--start", type=_start, default=None,
                   help="start pose X,Y,YAW (world frame); default: a free pose that sees the target")
    p.add_argument("--checkpoint", type=Path, default=None,
                   help="folder with planning/ and grounding/ checkpoints (default: the shipped ones)")
    p.add_argument("--robot", choices=("hunter", "point"), default="hunter", help="robot model (hunter: Hunter SE)")
    d = RegroundConfig()
    p.add_argument("--reground-near", type=float, nargs="*", default=None, metavar="D",
                   help="near-target re-grounding: ground again when the remaining distance to the goal falls below "
                        f"each of these distances (m; default {' '.join(f'{v:g}' for v in d.near_m)}); with no value: off")
    p.add_argument("--reground-every", type=float, default=None,
                   help="the older periodic rule: ground again every N metres driven (alone: instead of the "
                        "near-target rule; add --reground-near D... to combine them)")
    p.add_argument("--reground-gate", action=argparse.BooleanOptionalAction, default=None,
                   help="jump rejection: keep the goal when a re-grounded goal lies farther from it than the "
                        "re-grounding's own uncertainty (box half-width, depth spread) (default: on, off with "
                        "--reground-every alone, the older rule)")
    p.add_argument("--no-reground", action="store_true", help="ground only at the start")
    p.add_argument("--projection", default=ProjectionConfig().rule,
                   help=f"box -> goal projection: RULE or RULE[KEY=VALUE,...] with RULE one of "
                        f"{', '.join(PROJECTION_RULES)} and KEY a field of ProjectionConfig (default %(default)s: "
                        "nearest dominant depth mode of the box; centre_window: median depth at the box centre)")
    p.add_argument("--seed", type=int, default=0, help="seed of the start sampling")
    p.add_argument("--device", default="cpu")
    p.add_argument("--image-scale", type=float, default=0.5,
                   help="camera resolution as a fraction of 640x360 (the shipped adapters: 0.5)")
    refine = p.add_mutually_exclusive_group()
    refine.add_argument("--refine", default="", metavar="KEY=VALUE,...",
                        help="options of the plan refinement on the depth image's cost map, on by default (beyond "
                             "the paper; the evaluator's refine[...] keys, e.g. --refine iterations=30; "
                             "docs/vlm-planner.md)")
    refine.add_argument("--no-refine", action="store_true",
                        help="drive the network's plans and fear as they are (the paper's agent)")
    p.add_argument("--mirror-plans", nargs="?", const="", default=None, metavar="KEY=VALUE",
                   help="also plan on each depth image's mirror image and average the two plans where they agree "
                        "(beyond the paper, off by default; options: agree_m=M, metres; docs/vlm-planner.md)")
    p.add_argument("--no-goal-clearance", action="store_true",
                   help="drive to the stand-off goal as it is, not moved back until the robot's footprint there "
                        "touches nothing the depth image shows (the default, beyond the paper; docs/grounding.md)")
    p.add_argument("--no-mirror", action="store_true",
                   help="do not also ground the view's mirror image with left/right swapped in the query (the "
                        "default, beyond the paper, averages the boxes that agree; docs/grounding.md); with "
                        "--view-shift 0 the view alone, as in the paper")
    p.add_argument("--view-shift", type=int, default=AGENT_VIEW_SHIFT_PX, metavar="PX",
                   help="also ground the view shifted PX pixels left and right and average the boxes that agree "
                        "(default %(default)s, the agent's; 0: none; docs/grounding.md, session 13)")
    p.add_argument("--shift-mirror", action=argparse.BooleanOptionalAction, default=AGENT_SHIFT_MIRROR,
                   help="shift the mirrored view too (six views with the mirror and --view-shift); default: the agent's")
    p.add_argument("--fuse", choices=FUSE_RULES, default=AGENT_FUSE,
                   help="how the views' boxes are fused: first (the first view's box, averaged with those that "
                        "agree) or consensus (the box most views agree with); default %(default)s, the agent's")
    p.add_argument("--not-found-votes", type=int, default=AGENT_NOT_FOUND_VOTES, metavar="K",
                   help="ground every view and answer 'not found' where at least K of them found nothing (0: the "
                        "first view alone decides); default %(default)s, the agent's (docs/grounding.md, session 22)")
    add_reverse_speed(p)
    p.add_argument("--out", type=Path, required=True, help="trace folder")
    p.set_defaults(func=run)


def run(args) -> int:
    from dataclasses import replace

    from dearllava.agent.checkpoints import resolve_checkpoints
    from dearllava.errors import ConfigError
    from dearllava.eval.planners import projection_config
    from dearllava.models.grounding.mirror import NO_MIRROR, MirrorConfig
    from dearllava.models.grounding.prompt import clean_query
    from dearllava.safeio import prepare_output_dir

    if args.query is not None:
        clean_query(args.query)  # an empty query is an error before anything is loaded
    projection = projection_config(args.projection)  # a bad rule fails before anything is loaded
    prepare_output_dir(args.out)  # a file in the way fails now, not after the episode was driven
    refine = None
    if not args.no_refine:
        from dearllava.eval.planners import refine_config

        refine = refine_config(args.refine)
    mirror_plans = None
    if args.mirror_plans is not None:
        from dearllava.eval.planners import mirror_config

        mirror_plans = mirror_config(args.mirror_plans)
    follower = follower_from_args(args)
    mirror = replace(NO_MIRROR if args.no_mirror else MirrorConfig(), shift_px=args.view_shift, fuse=args.fuse,
                     shift_mirror=args.shift_mirror, not_found_votes=args.not_found_votes)
    if args.suite:
        from dearllava.agent.agent import Agent, AgentConfig
        from dearllava.agent.realworld import run_realworld
        from dearllava.eval.suites_realworld import suite_title, table_markdown

        planning_dir, grounding_dir = resolve_checkpoints(args.checkpoint)
        agent = Agent.from_checkpoints(planning_dir, grounding_dir, args.device,
                                       AgentConfig(reground=reground_config(args),
                                                   projection=projection,
                                                   refine=refine, mirror=mirror, mirror_plans=mirror_plans,
                                                   goal_clearance=not args.no_goal_clearance))
        summary = run_realworld(agent, args.out, traces=args.traces, image_scale=args.image_scale, suite=args.suite,
                                follower=follower)
        print(table_markdown(summary, title=suite_title(args.suite)))
        return 0
    if not args.world or args.query is None:
        raise ConfigError("navigate needs --world and --query (or --suite realworld)")
    from dearllava.agent.navigate import navigate_once

    run_ = navigate_once(args.world, args.query, args.out, start=args.start, checkpoint=args.checkpoint,
                         robot=args.robot, reground=reground_config(args), seed=args.seed,
                         device=args.device, image_scale=args.image_scale, progress=True,
                         projection=projection, refine=refine,
                         follower=follower, mirror=mirror, goal_clearance=not args.no_goal_clearance,
                         mirror_plans=mirror_plans)
    print_run(run_, args.world)
    ok = run_.result.status == "not_found" or (run_.result.status == "success" and run_.indicators.get("I") is not False)
    return 0 if ok else 1


def print_run(run_, world: str) -> None:
    """Print what the run reached (honest about the target), the I/R/S/SR indicators and where the
    trace is (shared with ``demo``). A run that stopped at a goal the simulator knows is the wrong
    object is not called "success" (:func:`dearllava.agent.indicators.outcome_text`)."""
    from dearllava.agent.indicators import outcome_text

    res = run_.result
    print(f"{res.query!r} in {world} from {tuple(round(v, 2) for v in run_.start)}: "
          + outcome_text(res, run_.indicators))
    print("indicators: " + json.dumps({k: run_.indicators[k] for k in ("I", "R", "S", "SR")}))
    print(f"trace in {run_.out_dir}")
