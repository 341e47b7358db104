"""``dearllava robot run | sim | config``: the agent as a ROS 2 node over rmw_zenoh's wire format.

* ``robot run --zenoh tcp/127.0.0.1:7447 --config robot.yaml``: subscribe to RGB, depth, camera info,
  odometry and a query topic; publish the path, ``cmd_vel``, the status and a debug image
  (docs/robot.md). SIGINT/SIGTERM publish a zero command before the node exits.
* ``robot sim --listen tcp/127.0.0.1:7447 --config robot.yaml``: the simulator as that robot (renders
  RGB-D, drives from ``cmd_vel`` alone), to try ``robot run`` without hardware.
* ``robot config --out robot.yaml``: write the commented default configuration.
"""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

from dearllava.errors import ConfigError

COMMAND = "robot"
HELP = "run the agent on a ROS 2 robot (rmw_zenoh wire format), or simulate one"


def _start(text: str):
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise ConfigError(f"--start must be X,Y,YAW (metres, radians), got {text!r}") from None
    if len(vals) != 3:
        raise ConfigError(f"--start must be X,Y,YAW (metres, radians), got {text!r}")
    return tuple(vals)


def register(subparsers) -> None:
    from dearllava.cli.demo import DEMO_WORLD

    p = subparsers.add_parser(COMMAND, help=HELP, description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="robot_command", metavar="ACTION")

    r = sub.add_parser("run", help="the agent as a ROS 2 node over Zenoh")
    r.add_argument("--config", type=Path, default=None, help="robot.yaml (default: the built-in defaults)")
    r.add_argument("--zenoh", action="append", default=None, metavar="ENDPOINT",
                   help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable; replaces zenoh.connect)")
    r.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="endpoint to listen on (replaces zenoh.listen)")
    r.add_argument("--mode", choices=("peer", "client"), default=None, help="Zenoh mode (zenoh.mode)")
    r.add_argument("--checkpoint", type=Path, default=None, help="planning/ + grounding/ folder (agent.checkpoint)")
    r.add_argument("--device", default=None, help="torch device (agent.device)")
    r.add_argument("--query", default=None, help="start with this query (otherwise wait for the query topic)")
    r.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    r.set_defaults(func=run)

    s = sub.add_parser("sim", help="the simulator as a ROS 2 robot over Zenoh (drives from cmd_vel)")
    s.add_argument("--config", type=Path, default=None, help="robot.yaml (the topics and frames to use)")
    s.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="endpoint to listen on (default tcp/127.0.0.1:7447, for `robot run --zenoh` to connect to)")
    s.add_argument("--zenoh", action="append", default=None, metavar="ENDPOINT", help="endpoint to connect to")
    s.add_argument("--world", default=DEMO_WORLD, help=f"built-in NAME:SEED or world folder (the demo's, {DEMO_WORLD})")
    s.add_argument("--start", type=_start, default=None, help="X,Y,YAW world frame (default: the demo's start)")
    s.add_argument("--depth-encoding", choices=("32FC1", "16UC1"), default="32FC1")
    s.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    s.set_defaults(func=sim)

    c = sub.add_parser("config", help="write the commented default robot.yaml")
    c.add_argument("--out", type=Path, default=None, help="file to write (default: print it)")
    c.set_defaults(func=config)
    p.set_defaults(func=lambda args: (p.print_help(), 1)[1])


def _load(path) -> object:
    from dearllava.robot.config import RobotRunConfig

    return RobotRunConfig.from_yaml(path) if path is not None else RobotRunConfig()


def _install_signals(stop) -> None:
    def handler(signum, frame):
        print(f"[robot] {signal.Signals(signum).name}: stopping (zero command)", file=sys.stderr, flush=True)
        stop()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def run(args) -> int:
    from dearllava.robot.config import FramesConfig, ZenohSection
    from dearllava.robot.node import RobotNode, build_agent
    from dearllava.robot.runtime import AgentRuntime

    cfg = _load(args.config)
    if args.zenoh or args.listen or args.mode:
        cfg.zenoh = ZenohSection(connect=tuple(args.zenoh) if args.zenoh else cfg.zenoh.connect,
                                 listen=tuple(args.listen) if args.listen else cfg.zenoh.listen,
                                 mode=args.mode or cfg.zenoh.mode)
    if args.checkpoint is not None:
        cfg.agent.checkpoint = str(args.checkpoint)
    if args.device is not None:
        cfg.agent.device = args.device
    tic = time.perf_counter()
    print(f"[robot] loading the agent ({cfg.agent.checkpoint or 'shipped checkpoints'}, {cfg.agent.device}) ...",
          flush=True)
    agent = build_agent(cfg.agent)
    runtime = AgentRuntime(agent, cfg.robot.robot_config(), FramesConfig.matrix(cfg.frames.T_base_camera),
                           cfg.runtime)
    node = RobotNode(cfg, runtime)
    _install_signals(node.stop)
    t = cfg.topics
    print(f"[robot] node /{cfg.ros.node_name} (domain {cfg.ros.domain_id}) on zenoh {cfg.zenoh.mode} "
          f"{list(cfg.zenoh.connect)}; ready in {time.perf_counter() - tic:.1f} s", flush=True)
    print(f"[robot] reading {t.rgb.name}, {t.depth.name}, {t.camera_info.name}, {t.odometry.name}, {t.query.name}; "
          f"writing {t.cmd_vel.name}, {t.path.name}, {t.status.name}, {t.debug_image.name}", flush=True)
    last = {"phase": None, "reason": None}

    def report(ev):
        st = ev.data
        if (st.phase, st.reason) != (last["phase"], last["reason"]):
            last.update(phase=st.phase, reason=st.reason)
            print(f"[robot] {st.phase}{' (' + st.reason + ')' if st.reason else ''}"
                  f"{': ' + st.message if st.message else ''}", flush=True)

    runtime.subscribe(report, kinds=("status",))
    if args.query:
        runtime.on_query(args.query)
    node.spin(args.duration)
    print(f"[robot] stopped: {node.commands_sent} commands sent, the last one zero", flush=True)
    return 0


def sim(args) -> int:
    from dearllava.cli.demo import DEMO_START, DEMO_WORLD
    from dearllava.robot.simbridge import SimBridgeConfig, SimRobotBridge
    from dearllava.robot.zenoh_node import ZenohSessionConfig, open_session

    cfg = _load(args.config)
    start = args.start
    if start is None:
        if args.world != DEMO_WORLD:
            raise ConfigError("--start X,Y,YAW is needed for a world other than the demo's")
        start = DEMO_START
    listen = tuple(args.listen) if args.listen else (() if args.zenoh else ("tcp/127.0.0.1:7447",))
    session = open_session(ZenohSessionConfig(connect=tuple(args.zenoh or ()), listen=listen, mode="peer"))
    bridge = SimRobotBridge(cfg, args.world, start, session, SimBridgeConfig(depth_encoding=args.depth_encoding),
                            own_session=True)
    _install_signals(bridge.stop)
    print(f"[sim] {args.world} from {tuple(round(v, 2) for v in start)}; zenoh listening on {list(listen)}; "
          f"publishing {cfg.topics.rgb.name}, {cfg.topics.depth.name}, {cfg.topics.odometry.name}; "
          f"driving from {cfg.topics.cmd_vel.name}", flush=True)
    try:
        state = bridge.run(args.duration)
    finally:
        bridge.close()
    print(f"[sim] driven {state.driven_m:.2f} m, final pose ({state.pose.x:.2f}, {state.pose.y:.2f}), "
          f"{'collided at ' + str(state.collision_at) if state.collided else 'no collision'}", flush=True)
    return 0


def config(args) -> int:
    from dearllava.robot.config import DEFAULT_CONFIG_YAML

    if args.out is None:
        sys.stdout.write(DEFAULT_CONFIG_YAML)
        return 0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(DEFAULT_CONFIG_YAML)
    print(f"[robot] wrote {args.out}")
    return 0
