"""``dearllava collect``: drive random routes in a simulator world and write an iPlanner env folder.

With ``--planner SPEC`` the frames are those of that planner's own closed-loop episodes instead
(:mod:`dearllava.eval.onpolicy`: on-policy frames for imperative learning)."""

from __future__ import annotations

COMMAND = "collect"
HELP = "collect iPlanner training data in a simulator world"


def register(subparsers) -> None:
    p = subparsers.add_parser(COMMAND, help=HELP)
    p.add_argument("--world", required=True, help="NAME[:SEED] built-in world, a world folder or a mesh file")
    p.add_argument("--seed", type=int, default=None,
                   help="world seed when --world is a bare NAME; also seeds the routes (default 0)")
    p.add_argument("--route-seed", type=int, default=None, help="seed of routes/noise (default: --seed or 0)")
    p.add_argument("--frames", type=int, default=500)
    p.add_argument("--out", required=True, help="output env folder")
    p.add_argument("--image-scale", type=float, default=1.0, help="0.25 renders 160x90 with scaled intrinsics")
    p.add_argument("--spacing", type=float, default=0.4, help="metres driven between frames")
    p.add_argument("--camera-height", type=float, default=0.5)
    p.add_argument("--camera-tilt", type=float, default=0.0, help="radians, > 0 looks down")
    p.add_argument("--noise", action="store_true", help="add stereo depth noise")
    p.add_argument("--no-rgb", action="store_true", help="write depth only")
    p.add_argument("--no-progress", action="store_true")
    g = p.add_argument_group("on-policy frames (the planner's own drives instead of random routes)")
    g.add_argument("--planner", default=None,
                   help="drive this planner (an eval spec, e.g. vlm:CKPT) in episodes of 4-15 m and keep the frames "
                        "of its re-planning points, one drive per episode (segments.txt); --spacing, --noise, "
                        "--camera-* and RGB do not apply")
    g.add_argument("--frame-every", type=int, default=3,
                   help="keep every k-th re-planning point (re-plans fall about 0.2 m apart; 3 = about 0.6 m)")
    g.add_argument("--batch-episodes", type=int, default=8, help="episodes planned in one batched call")
    g.add_argument("--robot", default="point", help="point or hunter")
    g.add_argument("--fear-threshold", type=float, default=1.0,
                   help="stop an episode when the plan's collision probability exceeds this (1: never, the default, "
                        "so the drive goes on into the states the plans lead to)")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from pathlib import Path

    if args.planner is not None:
        return _run_on_policy(args)
    from dearllava.sim.collect import CollectConfig, collect
    from dearllava.sim.worldio import get_world

    is_path = Path(args.world).exists()
    world = get_world(args.world, None if is_path or ":" in args.world else (args.seed or 0))
    route_seed = args.route_seed if args.route_seed is not None else (args.seed or 0)
    cfg = CollectConfig(frames=args.frames, seed=route_seed, image_scale=args.image_scale,
                        frame_spacing_m=args.spacing, camera_height_m=args.camera_height,
                        camera_tilt_rad=args.camera_tilt, noise=args.noise, rgb=not args.no_rgb)
    s = collect(world, args.out, cfg, progress=not args.no_progress)
    print(f"wrote {s['frames']} frames of {s['world']} to {s['path']} "
          f"({s['seconds']:.1f} s, {s['fps']:.1f} frames/s, {s['route_m']:.0f} m driven)")
    return 0


def _run_on_policy(args) -> int:
    from dearllava.eval.episode_types import EpisodeConfig
    from dearllava.eval.onpolicy import OnPolicyConfig, collect_on_policy
    from dearllava.eval.planners import make_planner

    world = args.world if ":" in args.world or args.seed is None else f"{args.world}:{args.seed}"
    seed = args.route_seed if args.route_seed is not None else (args.seed or 0)
    cfg = OnPolicyConfig(frames=args.frames, seed=seed, frame_every=args.frame_every,
                         batch_episodes=args.batch_episodes, robot=args.robot,
                         episode=EpisodeConfig(image_scale=args.image_scale, fear_threshold=args.fear_threshold))
    s = collect_on_policy(world, make_planner(args.planner), args.out, cfg)
    reasons = ", ".join(f"{k} {v}" for k, v in sorted(s["reasons"].items()))
    print(f"wrote {s['frames']} frames of {s['episodes']} {args.planner} drives in {s['world']} to {s['path']} "
          f"({reasons}; {s['seconds']:.1f} s)")
    return 0
