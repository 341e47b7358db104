"""``dearllava world export|show|list``: built-in / folder worlds (thin wrapper over dearllava.sim)."""

from __future__ import annotations

COMMAND = "world"
HELP = "export or show simulator worlds"


def register(subparsers) -> None:
    p = subparsers.add_parser(COMMAND, help=HELP)
    sub = p.add_subparsers(dest="world_command", metavar="ACTION", required=True)
    e = sub.add_parser("export", help="write a built-in world as a world.json folder")
    e.add_argument("name", help="built-in family (indoor, forest, office, campus, warehouse, maze) or NAME:SEED")
    e.add_argument("--seed", type=int, default=None)
    e.add_argument("--out", required=True, help="output folder")
    e.set_defaults(func=_export)
    s = sub.add_parser("show", help="top-view PNG of a world")
    s.add_argument("world", help="NAME[:SEED], a world folder or a mesh file")
    s.add_argument("--seed", type=int, default=None)
    s.add_argument("--time", type=float, default=0.0, help="time (s) for walking people")
    s.add_argument("--out", default="top.png")
    s.set_defaults(func=_show)
    ls = sub.add_parser("list", help="list built-in world families")
    ls.set_defaults(func=_list)


def _export(args) -> int:
    from dearllava.safeio import prepare_output_dir
    from dearllava.sim.generators import build_world
    from dearllava.sim.worldio import export_world

    prepare_output_dir(args.out)  # before the world is built
    world = build_world(args.name, args.seed)
    path = export_world(world, args.out)
    print(f"wrote {world.name} ({len(world.entities)} objects) to {path}")
    return 0


def _show(args) -> int:
    from dearllava.sim.topview import save_top_view
    from dearllava.sim.worldio import get_world

    world = get_world(args.world, args.seed)
    path = save_top_view(world, args.out, time_s=args.time)
    print(f"wrote top view of {world.name} to {path}")
    return 0


def _list(args) -> int:
    from dearllava.sim.generators import list_worlds

    print("\n".join(list_worlds()))
    return 0
