"""``dearllava demo``: the main job — one natural-language navigation run with the shipped checkpoints.

Builds a built-in world, loads the shipped tiny adapters (package data, no network), grounds the
query in the robot's RGB image, projects the box to a 3D goal with the depth map, drives there in
closed loop with the planning adapter, prints the I/R/S/SR indicators and writes the trace images.
"""

from __future__ import annotations

import time
from pathlib import Path

from dearllava.cli.navigate import _start

COMMAND = "demo"
HELP = "ground a query and drive there with the shipped checkpoints"

# Trial 20 of the `realworld` suite (first-aid response): an unseen campus world (seed >= 1000) with an
# injured person lying next to a bench among sitting, standing and walking bystanders; the start looks
# towards entity 26, about 3.4 m away. With the shipped adapters (both on the `tiny-sim-depth` backbone:
# planning from session 14, grounding from session 21) the agent grounds the injured person, projects the
# box to a goal and drives there collision-free (I, R, S all true; so did the session-8 and session-7 pairs).
# Until session 7 the demo was trial 27 (campus:1007), where the session-8 pair grounds her but the drive
# touches her (a collision).
# Grounding and planning are far from the paper's accuracy at tiny scale: most delivery trials fail
# (docs/RESULTS.md, docs/grounding.md).
DEMO_WORLD = "campus:1000"
DEMO_QUERY = "injured person"
DEMO_START = (33.53660058953134, 24.07103006177954, -2.727211025560374)  # world frame x, y (m), yaw (rad)
DEMO_TARGET = 26


def register(subparsers) -> None:
    p = subparsers.add_parser(COMMAND, help=HELP, description=__doc__.split("\n\n")[1])
    p.add_argument("--world", default=DEMO_WORLD, help=f"built-in NAME:SEED or a world folder ({DEMO_WORLD})")
    p.add_argument("--query", default=DEMO_QUERY, help=f'the target in words ("{DEMO_QUERY}")')
    p.add_argument("--start", type=_start, default=None,
                   help="start pose X,Y,YAW (world frame); default: the demo's own start with the default "
                        "world and query, otherwise a free pose that sees the target")
    p.add_argument("--robot", choices=("hunter", "point"), default="hunter", help="robot model (Hunter SE)")
    p.add_argument("--seed", type=int, default=0, help="seed of the start pose")
    p.add_argument("--checkpoint", type=Path, default=None, help="planning/ + grounding/ folder (shipped)")
    p.add_argument("--out", type=Path, default=Path("outputs/demo"), help="trace folder (outputs/demo)")
    p.set_defaults(func=run)


def run(args) -> int:
    from dearllava.agent.navigate import navigate_once
    from dearllava.cli.navigate import print_run

    start, target_id = args.start, None
    if args.world == DEMO_WORLD and args.query == DEMO_QUERY:
        target_id = DEMO_TARGET
        if start is None:
            start = DEMO_START

    tic = time.perf_counter()
    print(f"[demo] world {args.world}, query {args.query!r}: loading the backbone and both adapters ...", flush=True)
    run_ = navigate_once(args.world, args.query, args.out, start=start, checkpoint=args.checkpoint, robot=args.robot,
                         seed=args.seed, progress=True, target_id=target_id)
    g = run_.result.groundings[0] if run_.result.groundings else None
    if g is not None:
        print(f"[demo] grounding answer: {g.answer.raw!r} -> {g.status}", flush=True)
    print_run(run_, args.world)
    print(f"[demo] done in {time.perf_counter() - tic:.1f} s; camera frames with the box and the top view are in "
          f"{args.out}")
    return 0
