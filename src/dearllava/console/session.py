"""What the console page drives: one :class:`~dearllava.robot.runtime.AgentRuntime` in its control loop,
the same for the simulator and for a robot.

* :class:`RobotConsoleSession` (``dearllava console --zenoh ENDPOINT``) is ``dearllava robot run``: a
  :class:`~dearllava.robot.node.RobotNode` on a Zenoh session to the robot, ticking the runtime at
  ``runtime.control_rate_hz`` and publishing ``cmd_vel``, the path and the status.
* :class:`SimConsoleSession` (``dearllava console --world campus:1000``) is the same node, plus the
  simulator as that robot (:class:`~dearllava.robot.simbridge.SimRobotBridge`, ``dearllava robot sim``)
  on one in-process Zenoh session with no endpoints (nothing leaves the process): RGB-D, camera info and
  odometry go out as ROS 2 messages, the simulated base drives from ``cmd_vel`` alone. There is one
  closed loop, the runtime's.

The page only calls :meth:`ConsoleSession.start` (a query), :meth:`~ConsoleSession.stop` (cancel: the
next tick's command is zero), :meth:`~ConsoleSession.reground` and, for the simulator,
:meth:`SimConsoleSession.load_scenario`; it reads the runtime's events through :attr:`ConsoleSession.feed`.

Frames and units: odom frame (= the simulator's world frame), metres, radians, seconds (``time.time``).
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

import numpy as np

from dearllava.console.feed import ConsoleFeed, DrivenTrack
from dearllava.console.scenarios import BUILTIN_SCENARIOS, ConsoleScenario
from dearllava.errors import ConfigError, echo

log = logging.getLogger(__name__)


@dataclass
class WorldMap:
    """A top-view map: ``occupied [nx, ny]`` (x index first), world ``origin`` of cell (0, 0)'s corner
    and the cell size ``resolution`` (m)."""

    occupied: np.ndarray
    origin: np.ndarray
    resolution: float

    @property
    def size(self) -> tuple[float, float]:
        return (self.occupied.shape[0] * self.resolution, self.occupied.shape[1] * self.resolution)

    @property
    def centre(self) -> tuple[float, float]:
        w, h = self.size
        return (float(self.origin[0] + w / 2), float(self.origin[1] + h / 2))


class ConsoleSession:
    """The runtime, its ROS 2 node and the control loop behind the page (see module doc).

    Args:
        config: the :class:`~dearllava.robot.config.RobotRunConfig` (topics, frames, runtime rules).
        runtime: the :class:`~dearllava.robot.runtime.AgentRuntime`.
        zenoh_session: an open Zenoh session shared with others (None: the node opens one from
            ``config.zenoh`` and closes it).
        description: one line for the page's title (``simulator campus:1000``, ``robot tcp/...``).
    """

    kind = "robot"

    def __init__(self, config, runtime, zenoh_session=None, description: str = "") -> None:
        from dearllava.robot.node import RobotNode

        self.config = config
        self.runtime = runtime
        self.description = description
        self.feed = ConsoleFeed(runtime)
        self.track = DrivenTrack()
        self.node = RobotNode(config, runtime, session=zenoh_session)
        self._thread: threading.Thread | None = None
        self._closed = False
        self.stop_stamps: list[float] = []  # runtime-clock times at which Stop was applied

    # ------------------------------------------------------------------ the control loop
    def start_loop(self) -> None:
        """Tick the runtime at ``runtime.control_rate_hz`` in a thread (the node publishes what it emits)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self.node.spin, name="dearllava-control", daemon=True)
            self._thread.start()

    @property
    def control_period_s(self) -> float:
        return 1.0 / float(self.runtime.config.control_rate_hz)

    # ------------------------------------------------------------------ what the page asks for
    def start(self, query: str) -> None:
        """Ground ``query`` and drive to it (pre-empts a running query). ConfigError on an empty query."""
        text = (query or "").strip()
        if not text:
            raise ConfigError("type a target first (the query is empty)")
        self.track.clear()
        self.feed.clear_plan()
        self.runtime.on_query(text)

    def stop(self) -> float:
        """Cancel the query: every tick that starts after this call commands zero. Returns the time (runtime
        clock) after which no command may move the robot."""
        self.runtime.cancel()
        t = float(self.runtime.clock())
        self.stop_stamps.append(t)
        self.feed.clear_plan(grounding=False)
        return t

    def reground(self, query: str | None = None) -> str:
        """Ground the target again from where the robot is (the active query, else ``query``); the robot
        stands while it grounds. Returns the query used."""
        st = self.feed.snapshot().status
        text = (st.query if st is not None and st.query and st.phase in ("grounding", "driving", "holding")
                else (query or "").strip())
        if not text:
            raise ConfigError("nothing to re-ground: type a target first")
        self.feed.clear_plan()
        self.runtime.on_query(text)
        return text

    # ------------------------------------------------------------------ world (the simulator knows more)
    scenarios: tuple[ConsoleScenario, ...] = ()
    scenario: ConsoleScenario | None = None
    world_version = 0

    def world_map(self) -> WorldMap | None:
        """The map for the top view (None: unknown, as on a robot)."""
        return None

    def pedestrians(self) -> np.ndarray | None:
        """Walking people ``[N, 3]`` = (x, y, radius), odom frame (None: unknown)."""
        return None

    def notes(self) -> str:
        """Extra status line (the simulator reports a collision)."""
        return ""

    def robot_pose(self) -> tuple[float, float, float] | None:
        """The newest odometry as ``(x, y, yaw)``."""
        _, _, odom = self.runtime.latest_inputs()
        return None if odom is None else odom.xy_yaw

    # ------------------------------------------------------------------ end
    def close(self) -> None:
        """Stop the loop: the runtime emits a zero command (published three times), the node leaves."""
        if self._closed:
            return
        self._closed = True
        self.node.stop()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
        else:
            self.node.shutdown()
        self.feed.close()


class RobotConsoleSession(ConsoleSession):
    """``dearllava console --zenoh ENDPOINT``: the agent as the robot's ROS 2 node, with the page."""

    kind = "robot"


class SimConsoleSession(ConsoleSession):
    """``dearllava console --world NAME:SEED``: the node plus the simulated robot on one in-process Zenoh
    session (see module doc).

    Args:
        config, runtime: as :class:`ConsoleSession`.
        scenario: the first scenario (world and start).
        scenarios: the picker's entries (default: the built-in ones, ``scenario`` first if it is not one).
        bridge_config: :class:`~dearllava.robot.simbridge.SimBridgeConfig` (camera rate, image scale).
    """

    kind = "simulator"

    def __init__(self, config, runtime, scenario: ConsoleScenario, scenarios=None, bridge_config=None) -> None:
        from dearllava.robot.zenoh_node import ZenohSessionConfig, open_session

        self._zenoh = open_session(ZenohSessionConfig(connect=(), listen=(), mode="peer"))
        try:
            super().__init__(config, runtime, self._zenoh, description="")
        except Exception:
            self._zenoh.close()
            raise
        items = list(scenarios if scenarios is not None else BUILTIN_SCENARIOS)
        if scenario not in items:
            items.insert(0, scenario)
        self.scenarios = tuple(items)
        self.bridge_config = bridge_config
        self.bridge = None
        self._world_lock = threading.Lock()
        self._map: WorldMap | None = None
        self.world_version = 0
        try:
            self.load_scenario(scenario)
        except Exception:
            self.close()
            raise

    def scenario_named(self, name: str) -> ConsoleScenario:
        for sc in self.scenarios:
            if sc.name == name:
                return sc
        raise ConfigError(f"unknown scenario {echo(name)}")

    def load_scenario(self, scenario: ConsoleScenario | str) -> ConsoleScenario:
        """Put the simulated robot at the scenario's start in its world (any running query is cancelled:
        zero command first). Takes a few seconds (the world's maps are built)."""
        from dearllava.robot.simbridge import SimBridgeConfig, SimRobotBridge

        sc = self.scenario_named(scenario) if isinstance(scenario, str) else scenario
        with self._world_lock:
            if self.bridge is not None:
                self.stop()
                self.bridge.close()  # its own node only; the in-process session stays open
                self.bridge = None
            bridge = SimRobotBridge(self.config, sc.world, sc.start, self._zenoh, self.bridge_config or SimBridgeConfig())
            grid = bridge.env.grid
            self._map = WorldMap(np.asarray(grid.occupied, dtype=bool), np.asarray(grid.origin, dtype=np.float64),
                                 float(grid.resolution))
            self.bridge, self.scenario = bridge, sc
            self.description = f"simulator {sc.world}"
            self.track.clear()
            self.feed.clear_plan()
            self.world_version += 1
            bridge.start()
        log.info("scenario %s: %s from %s", sc.name, sc.world, tuple(round(v, 2) for v in sc.start))
        return sc

    def world_map(self) -> WorldMap | None:
        return self._map

    def pedestrians(self) -> np.ndarray | None:
        bridge = self.bridge
        if bridge is None or not bridge.env.world.dynamic_entities:
            return None
        return bridge.env.world.pedestrian_discs(bridge.sim_time)

    def notes(self) -> str:
        bridge = self.bridge
        if bridge is not None and bridge.state.collided:
            x, y = bridge.state.collision_at
            return f"the simulated robot collided at ({x:.2f}, {y:.2f}) and stays there"
        return ""

    def sim_pose(self) -> tuple[float, float, float] | None:
        """The simulated robot's true pose (world frame)."""
        bridge = self.bridge
        if bridge is None:
            return None
        s = bridge.state.pose
        return (s.x, s.y, s.yaw)

    def close(self) -> None:
        if self._closed:
            return
        super().close()
        with self._world_lock:
            if self.bridge is not None:
                self.bridge.close()
                self.bridge = None
        time.sleep(0.05)
        self._zenoh.close()


def make_runtime(config, agent=None):
    """The :class:`~dearllava.robot.runtime.AgentRuntime` of a run configuration (the agent of its
    ``agent:`` section unless given), as ``dearllava robot run`` builds it."""
    from dearllava.robot.config import FramesConfig
    from dearllava.robot.node import build_agent
    from dearllava.robot.runtime import AgentRuntime

    agent = agent if agent is not None else build_agent(config.agent)
    return AgentRuntime(agent, config.robot.robot_config(), FramesConfig.matrix(config.frames.T_base_camera),
                        config.runtime)


def sim_session(config, scenario: ConsoleScenario, agent=None, scenarios=None, bridge_config=None) -> SimConsoleSession:
    """The simulator behind the page: the run configuration's runtime and node, the simulated robot at the
    scenario's start (not ticking yet: :meth:`ConsoleSession.start_loop`)."""
    return SimConsoleSession(config, make_runtime(config, agent), scenario, scenarios, bridge_config)


def robot_session(config, agent=None) -> RobotConsoleSession:
    """A robot behind the page: ``dearllava robot run``'s node on ``config.zenoh`` (not ticking yet)."""
    z = config.zenoh
    where = ", ".join(z.connect) or ", ".join(z.listen) or "zenoh"
    return RobotConsoleSession(config, make_runtime(config, agent), None, description=f"robot {where} ({z.mode})")
