"""``dearllava console``: the operator's page in the browser, for the simulator or a robot.

* ``console --world campus:1000``: the simulator as the robot (in-process), the agent on it;
* ``console --zenoh tcp/ROBOT:7447 --config robot.yaml``: the agent as ``robot run`` does it, on the robot.

Open the printed address (http://127.0.0.1:8080) in a browser: type a target, press Start; Stop zeroes
the command from the next control tick on. The page binds 127.0.0.1; ``--host 0.0.0.0`` exposes it
(a warning is printed, and an access token is asked for unless ``--no-token``).
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from pathlib import Path

from dearllava.errors import ConfigError

COMMAND = "console"
HELP = "operator console in the browser (viser), simulator or robot"


def register(subparsers) -> None:
    from dearllava.cli.demo import DEMO_WORLD
    from dearllava.cli.robot import _start

    p = subparsers.add_parser(COMMAND, help=HELP, description=__doc__.split("\n\n")[0])
    where = p.add_mutually_exclusive_group()
    where.add_argument("--world", default=None,
                       help=f"simulate this built-in NAME:SEED or world folder (default {DEMO_WORLD})")
    where.add_argument("--zenoh", action="append", default=None, metavar="ENDPOINT",
                       help="drive a robot: Zenoh endpoint to connect to, e.g. tcp/ROBOT:7447 (repeatable)")
    p.add_argument("--start", type=_start, default=None,
                   help="X,Y,YAW world frame (simulator; default: the world's built-in scenario)")
    p.add_argument("--config", type=Path, default=None, help="robot.yaml (topics, frames, runtime rules)")
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="robot: endpoint to listen on (replaces zenoh.listen)")
    p.add_argument("--mode", choices=("peer", "client"), default=None, help="robot: Zenoh mode (zenoh.mode)")
    p.add_argument("--checkpoint", type=Path, default=None, help="planning/ + grounding/ folder (agent.checkpoint)")
    p.add_argument("--device", default=None, help="torch device (agent.device)")
    p.add_argument("--query", default=None, help="text pre-filled in the query box (default: the scenario's)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address the page binds (127.0.0.1: this machine only; 0.0.0.0 exposes it, with a token)")
    p.add_argument("--port", type=int, default=8080, help="port (the next free one if busy) (8080)")
    p.add_argument("--token", default=None, help="access token the page asks for (default: none on loopback, "
                                                 "a random one printed at start otherwise)")
    p.add_argument("--no-token", action="store_true", help="no access token even off loopback (not recommended)")
    p.add_argument("--render-hz", type=float, default=5.0, help="page updates per second (5)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.set_defaults(func=run)


def run(args) -> int:
    from dearllava.cli.demo import DEMO_WORLD
    from dearllava.cli.robot import _load
    from dearllava.console.app import OperatorConsole, access_token_for, is_loopback
    from dearllava.console.scenarios import scenario_for
    from dearllava.robot.config import ZenohSection

    if args.zenoh is None and (args.listen or args.mode):
        raise ConfigError("--listen and --mode are for a robot: give --zenoh ENDPOINT too")
    if args.zenoh is not None and args.start is not None:
        raise ConfigError("--start is for the simulator (--world), not a robot")
    if not 0 < args.port < 65536:
        raise ConfigError(f"--port must be 1..65535, got {args.port}")
    token = access_token_for(args.host, args.token, args.no_token)
    cfg = _load(args.config)
    if args.checkpoint is not None:
        cfg.agent.checkpoint = str(args.checkpoint)
    if args.device is not None:
        cfg.agent.device = args.device
    tic = time.perf_counter()
    print(f"[console] loading the agent ({cfg.agent.checkpoint or 'shipped checkpoints'}, {cfg.agent.device}) ...",
          flush=True)
    if args.zenoh is not None:
        from dearllava.console.session import robot_session

        cfg.zenoh = ZenohSection(connect=tuple(args.zenoh), listen=tuple(args.listen) if args.listen else cfg.zenoh.listen,
                                 mode=args.mode or cfg.zenoh.mode)
        session = robot_session(cfg)
    else:
        from dearllava.console.session import sim_session

        world = args.world or DEMO_WORLD
        session = sim_session(cfg, scenario_for(world, args.start))
    try:
        console = OperatorConsole(session, host=args.host, port=args.port, token=token, render_hz=args.render_hz,
                                  initial_query=args.query)
    except BaseException:
        session.close()
        raise
    done = threading.Event()

    def handler(signum, frame):
        print(f"[console] {signal.Signals(signum).name}: stopping (zero command)", file=sys.stderr, flush=True)
        done.set()

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        console.start()
        print(f"[console] {session.description}; ready in {time.perf_counter() - tic:.1f} s", flush=True)
        if not is_loopback(args.host):
            print(f"[console] WARNING: the page listens on {args.host}: whoever reaches port {console.port} sees "
                  f"the camera and can drive the robot.", file=sys.stderr, flush=True)
            if token is None:
                print("[console] WARNING: no access token (--no-token): anyone on the network can use it.",
                      file=sys.stderr, flush=True)
        if token is not None:
            print(f"[console] access token: {token}", flush=True)
        print(f"[console] open {console.url} in a browser (Ctrl-C stops)", flush=True)
        done.wait(args.duration)
    finally:
        console.close()  # zero command, then the node leaves
        for sig, h in previous.items():
            signal.signal(sig, h)
    print("[console] stopped: the last command was zero", flush=True)
    return 0
