"""The agent on live sensors: :class:`AgentRuntime` turns timestamped messages into commands.

It is the closed loop of :func:`dearllava.eval.episode.run_episode` with the simulator taken out: the
same grounding (:meth:`dearllava.agent.agent.Agent.ground`), the same grounded planner
(:class:`dearllava.agent.agent.GroundedPlanner`: at every plan the runtime passes its kept odom-frame
goal to ``update_goal`` (re-grounding may move it) and plans to the goal that returns, re-expressed
in the base frame), the same re-planning rule (:func:`dearllava.control.loop.replan_due`: every
0.15 m driven, or on a timer while the robot stands), the same plan check
(:func:`dearllava.planning.check_plan`) and the same pure-pursuit follower
(:class:`dearllava.control.follower.PurePursuit`). Sensors arrive asynchronously (``on_rgb`` /
``on_depth`` / ``on_camera_info`` / ``on_odometry`` / ``on_query``, from any thread);
:meth:`AgentRuntime.tick` (one thread, the control loop, ``RuntimeConfig.control_rate_hz``)
decides, plans and commands. What it produces goes to every subscriber as :class:`RuntimeEvent`
(``grounding``, ``path``, ``command``, ``status``): the ROS 2 node publishes them, a console can show
them, for the robot and the simulator alike.

Safety rules (each has a test in ``tests/robot/test_runtime.py``):

* odometry or depth older than ``sensor_timeout_s`` (0.5 s) or never received -> zero command
  (phase ``holding``); once both are fresh again the robot re-plans from a new depth image before it moves;
* mu > ``fear_threshold`` (0.5) -> stop (``fear_stop``); the query ends;
* the grounding answers "not found" (or the box holds no target) -> no motion (``not_found``);
* within ``success_radius`` (0.8 m) of the goal -> stop (``success``);
* the depth bumper (:func:`dearllava.control.bumper.free_distance_ahead`): while the robot is commanded
  forward and the latest depth image shows something at the footprint's height, inside its width, less
  than ``stop_distance_m`` (0.3 m) ahead of its front edge -> stop: ``success`` when the goal lies within
  ``success_radius`` of what blocks (the target itself is in the way: a person lying across the approach
  stops the base before its origin is 0.8 m from a goal on her), else ``obstacle_stop``. The simulator's
  episodes (the paper's evaluation) have no bumper, so their collisions stay the planner's own;
* a new query pre-empts the current one at once (zero command while it is grounded); an empty query
  cancels; one that arrives while a tick is planning turns that tick's command to zero already;
* :meth:`shutdown` emits a zero command (the node publishes it on SIGINT/SIGTERM before it exits);
* depth is sanitised as the training data is (:func:`dearllava.data.processor.clean_depth`: NaN, inf,
  negative and > ``max_depth`` -> 0) before grounding or planning sees it.

Frames: odometry ``T_odom_base``; the camera mount ``T_base_camera``; goals and paths odom frame; the
planner gets goals in the base frame of the depth image's pose. Metres, radians, seconds.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from dearllava.control.bumper import BumperConfig, free_distance_ahead, front_and_half_width
from dearllava.control.follower import PurePursuit, PurePursuitConfig
from dearllava.control.loop import FEAR_THRESHOLD, REPLAN_DISTANCE_M, SUCCESS_RADIUS_M, replan_due
from dearllava.control.vehicle import (
    HunterSEConfig,
    RobotConfig,
    RobotState,
    ackermann_yaw_rate,
)
from dearllava.data.processor import clean_depth
from dearllava.errors import ConfigError
from dearllava.planning import check_plan
from dearllava.robot.messages import (
    CameraIntrinsics,
    DepthImage,
    GroundingResult,
    OdometryPose,
    PlannedPath,
    RgbImage,
    RuntimeEvent,
    StatusRecord,
    VelocityCommand,
)

log = logging.getLogger(__name__)

PHASES = ("idle", "grounding", "driving", "holding", "stopped", "shutdown")


@dataclass
class RuntimeConfig:
    """Runtime rules (metres, seconds). Defaults are the paper's closed loop and the issue's safety limits.

    Attributes:
        replan_distance: re-plan after this distance driven (paper: 0.15 m).
        replan_interval_s: also re-plan after this long without one (a standing or slow robot) (1.0 s,
            as the simulator's episodes).
        success_radius: stop within this planar distance of the goal (paper: 0.8 m).
        fear_threshold: stop when the plan's collision probability mu exceeds it (paper: 0.5).
        sensor_timeout_s: depth or odometry older than this -> zero command (0.5 s).
        sync_tolerance_s: the pose of an image is the odometry interpolated at its stamp; an image more
            than this outside the odometry history is not used (0.1 s).
        rgb_depth_tolerance_s: grounding pairs an RGB and a depth image at most this far apart (0.1 s).
        max_depth: depth beyond this (m) counts as no return, as in the training data (10 m).
        control_rate_hz: ticks per second of the control loop (the command rate) (20 Hz).
        max_ground_attempts: groundings per query while the box's depth holds no valid pixels (2, as
            ``AgentConfig``).
        reground_every_m: also ground the target again after this distance driven (None: off). The
            agent's own re-grounding rule (``AgentConfig.reground``, default: when the remaining distance
            falls below 4 m and 2.5 m) applies either way, exactly as in the simulator's episodes.
        odometry_history_s: odometry kept for interpolation (2 s).
        stop_distance_m: the depth bumper's stop distance ahead of the footprint's front edge (0.3 m;
            None: no bumper). See the module doc.
        bumper: which depth returns the bumper counts (:class:`~dearllava.control.bumper.BumperConfig`).
        follower: pure pursuit settings (:class:`PurePursuitConfig`).
    """

    replan_distance: float = REPLAN_DISTANCE_M
    replan_interval_s: float = 1.0
    success_radius: float = SUCCESS_RADIUS_M
    fear_threshold: float = FEAR_THRESHOLD
    sensor_timeout_s: float = 0.5
    sync_tolerance_s: float = 0.1
    rgb_depth_tolerance_s: float = 0.1
    max_depth: float = 10.0
    control_rate_hz: float = 20.0
    max_ground_attempts: int = 2
    reground_every_m: float | None = None
    odometry_history_s: float = 2.0
    stop_distance_m: float | None = 0.3
    bumper: BumperConfig = field(default_factory=BumperConfig)
    follower: PurePursuitConfig = field(default_factory=PurePursuitConfig)

    def __post_init__(self) -> None:
        if isinstance(self.follower, dict):
            self.follower = PurePursuitConfig(**self.follower)
        if isinstance(self.bumper, dict):
            self.bumper = BumperConfig(**self.bumper)
        if self.stop_distance_m is not None and not (
                isinstance(self.stop_distance_m, (int, float)) and math.isfinite(self.stop_distance_m)
                and self.stop_distance_m >= 0):
            raise ConfigError(f"RuntimeConfig.stop_distance_m must be >= 0 or null, got {self.stop_distance_m!r}")
        for name in ("replan_distance", "replan_interval_s", "success_radius", "sensor_timeout_s",
                     "sync_tolerance_s", "rgb_depth_tolerance_s", "max_depth", "control_rate_hz",
                     "odometry_history_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"RuntimeConfig.{name} must be a positive number, got {v!r}")
        if not (0.0 <= self.fear_threshold <= 1.0):
            raise ConfigError(f"RuntimeConfig.fear_threshold must be in [0, 1], got {self.fear_threshold!r}")
        if int(self.max_ground_attempts) < 1:
            raise ConfigError("RuntimeConfig.max_ground_attempts must be >= 1")
        if self.reground_every_m is not None and not self.reground_every_m > 0:
            raise ConfigError(f"RuntimeConfig.reground_every_m must be positive or None, got {self.reground_every_m}")


@dataclass
class OdomPose(RobotState):
    """A :class:`RobotState` (planar ``x, y, yaw``) that keeps the full ``T_odom_base`` it came from, so
    the planner's goal is expressed with the full 3D pose (a robot on a slope), not its planar shadow."""

    T: np.ndarray | None = None

    @classmethod
    def from_matrix(cls, T: np.ndarray) -> OdomPose:
        T = np.asarray(T, dtype=np.float64)
        return cls(float(T[0, 3]), float(T[1, 3]), math.atan2(float(T[1, 0]), float(T[0, 0])), T)

    def matrix(self, z: float | None = None) -> np.ndarray:
        return self.T.copy()

    def to_base(self, points_world: np.ndarray) -> np.ndarray:
        p = np.array(points_world, dtype=np.float64, copy=True)
        R, t = self.T[:3, :3], self.T[:3, 3]
        p[..., :3] = (p[..., :3] - t) @ R  # R^T (p - t), row vectors
        return p

    def to_world(self, points_base: np.ndarray) -> np.ndarray:
        p = np.array(points_base, dtype=np.float64, copy=True)
        if p.shape[-1] == 2:
            p = np.concatenate([p, np.zeros(p.shape[:-1] + (1,))], axis=-1)
            return (p @ self.T[:3, :3].T + self.T[:3, 3])[..., :2]
        p[..., :3] = p[..., :3] @ self.T[:3, :3].T + self.T[:3, 3]
        return p


@dataclass
class PlanningState:
    """What the grounded planner reads from ``state=``: the pose of the depth image and its stamp."""

    pose: OdomPose
    time_s: float


class OdometryBuffer:
    """Recent odometry; :meth:`pose_at` interpolates ``T_odom_base`` at a stamp (linear translation,
    quaternion slerp), so an image is paired with the pose it was taken from."""

    def __init__(self, history_s: float = 2.0) -> None:
        self.history_s = history_s
        self._items: deque[OdometryPose] = deque()

    def add(self, msg: OdometryPose) -> None:
        if self._items and msg.stamp_s < self._items[-1].stamp_s:
            self._items.clear()  # time went backwards (a bag restarted, a simulator reset): start over
        self._items.append(msg)
        while self._items and self._items[-1].stamp_s - self._items[0].stamp_s > self.history_s:
            self._items.popleft()

    @property
    def latest(self) -> OdometryPose | None:
        return self._items[-1] if self._items else None

    def pose_at(self, stamp_s: float, tolerance_s: float) -> np.ndarray | None:
        """``T_odom_base`` at ``stamp_s``, or None when ``stamp_s`` lies more than ``tolerance_s`` outside
        the history."""
        items = self._items
        if not items:
            return None
        if stamp_s >= items[-1].stamp_s:
            return items[-1].T_odom_base.copy() if stamp_s - items[-1].stamp_s <= tolerance_s else None
        if stamp_s <= items[0].stamp_s:
            return items[0].T_odom_base.copy() if items[0].stamp_s - stamp_s <= tolerance_s else None
        for a, b in zip(list(items)[:-1], list(items)[1:]):
            if a.stamp_s <= stamp_s <= b.stamp_s:
                w = (stamp_s - a.stamp_s) / max(b.stamp_s - a.stamp_s, 1e-12)
                return _interpolate(a.T_odom_base, b.T_odom_base, w)
        return items[-1].T_odom_base.copy()


def _interpolate(Ta: np.ndarray, Tb: np.ndarray, w: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation, Slerp

    rots = Rotation.from_matrix(np.stack([Ta[:3, :3], Tb[:3, :3]]))
    T = np.eye(4)
    T[:3, :3] = Slerp([0.0, 1.0], rots)([w]).as_matrix()[0]
    T[:3, 3] = (1 - w) * Ta[:3, 3] + w * Tb[:3, 3]
    return T


class AgentRuntime:
    """The two-phase agent driven by sensor messages (see module doc).

    Args:
        agent: an :class:`~dearllava.agent.agent.Agent` (or any object with its ``ground(...)``,
            ``use(adapter)`` and ``planner``): grounding and planning come from it unchanged.
        robot: the base (:class:`HunterSEConfig`: commands are speed + yaw rate from pure pursuit,
            steering limit respected; or :class:`~dearllava.control.vehicle.PointRobotConfig`).
        T_base_camera: the static camera mount (4x4, metres): camera optical frame -> base frame.
        config: :class:`RuntimeConfig`.
        clock: ``clock() -> seconds`` used by :meth:`shutdown` and :meth:`on_query` without a stamp
            (default ``time.time``); ticks take ``now_s`` explicitly.
    """

    def __init__(self, agent, robot: RobotConfig | None = None, T_base_camera: np.ndarray | None = None,
                 config: RuntimeConfig | None = None, clock=time.time) -> None:
        from dearllava.geometry.frames import camera_mount

        self.agent = agent
        self.robot = robot or HunterSEConfig()
        self.T_base_camera = np.asarray(T_base_camera if T_base_camera is not None else camera_mount(0.5, 0.0),
                                        dtype=np.float64)
        if self.T_base_camera.shape != (4, 4):
            raise ConfigError(f"T_base_camera must be 4x4, got shape {self.T_base_camera.shape}")
        self.config = config or RuntimeConfig()
        self.clock = clock
        self._lock = threading.Lock()
        self._subscribers: list[tuple[object, tuple[str, ...] | None]] = []
        # latest inputs (written by sensor callbacks under the lock)
        self._rgb: RgbImage | None = None
        self._depth: DepthImage | None = None
        self._camera: CameraIntrinsics | None = None
        self._odom = OdometryBuffer(self.config.odometry_history_s)
        self._pending_query: tuple[str, float] | None = None
        # control state (tick thread only)
        self._phase = "idle"
        self._reason, self._message = "", ""
        self._query: str | None = None
        self._planner = None
        self._goal_odom: np.ndarray | None = None
        self._box: list[float] | None = None
        self._follower = PurePursuit(self.robot, self.config.follower)
        self._mu: float | None = None
        self._plans = 0
        self._driven_m = 0.0
        self._last_xy: np.ndarray | None = None
        self._since_plan_m = math.inf
        self._last_plan_t = -math.inf
        self._last_depth_used = -math.inf
        self._last_rgb_grounded = -math.inf
        self._ground_attempts = 0
        self._need_fresh_plan = True
        self._regroundings_seen = 0
        self._bumper_depth_t = -math.inf  # stamp of the depth image the bumper last read
        self._free_ahead_m: float | None = None
        self._bumper_pose: OdomPose | None = None
        self._clean_depth: tuple[DepthImage, np.ndarray] | None = None  # (message, its cleaned depth)
        self.latencies_s: dict[str, float] = {}

    # ------------------------------------------------------------------ events
    def subscribe(self, callback, kinds=None):
        """Call ``callback(event: RuntimeEvent)`` for every event (or only ``kinds``); returns a function
        that unsubscribes. Callbacks run in the tick thread; an exception in one is logged, not raised."""
        entry = (callback, tuple(kinds) if kinds is not None else None)
        self._subscribers.append(entry)

        def unsubscribe() -> None:
            if entry in self._subscribers:
                self._subscribers.remove(entry)

        return unsubscribe

    def _emit(self, kind: str, stamp_s: float, data) -> RuntimeEvent:
        ev = RuntimeEvent(kind, stamp_s, data)
        for cb, kinds in list(self._subscribers):
            if kinds is None or kind in kinds:
                try:
                    cb(ev)
                except Exception:
                    log.exception("runtime event subscriber failed on %s", kind)
        return ev

    # ------------------------------------------------------------------ inputs (any thread)
    def on_rgb(self, msg: RgbImage) -> None:
        rgb = np.asarray(msg.rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ConfigError(f"RGB image must be uint8 [H, W, 3], got {rgb.dtype} {list(rgb.shape)}")
        with self._lock:
            self._rgb = msg

    def on_depth(self, msg: DepthImage) -> None:
        d = np.asarray(msg.depth)
        if d.ndim != 2:
            raise ConfigError(f"depth image must be [H, W], got shape {list(d.shape)}")
        with self._lock:
            self._depth = msg

    def on_camera_info(self, msg: CameraIntrinsics) -> None:
        with self._lock:
            self._camera = msg

    def on_odometry(self, msg: OdometryPose) -> None:
        T = np.asarray(msg.T_odom_base, dtype=np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            log.warning("odometry with a non-finite or malformed pose ignored")
            return
        with self._lock:
            self._odom.add(OdometryPose(float(msg.stamp_s), T))

    def on_query(self, text: str, stamp_s: float | None = None) -> None:
        """A new target in words; pre-empts the current one at the next tick. Empty text cancels."""
        with self._lock:
            self._pending_query = (str(text), float(stamp_s if stamp_s is not None else self.clock()))

    def cancel(self) -> None:
        """Stop the current query (zero command from the next tick on)."""
        self.on_query("")

    # ------------------------------------------------------------------ state
    @property
    def phase(self) -> str:
        return self._phase

    @property
    def goal_odom(self) -> np.ndarray | None:
        return None if self._goal_odom is None else self._goal_odom.copy()

    def latest_inputs(self) -> tuple[RgbImage | None, DepthImage | None, OdometryPose | None]:
        """The newest RGB image, depth image and odometry received (None: none yet), as they arrived
        (depth not sanitised). For displays such as the browser console; any thread, never blocks the tick."""
        with self._lock:
            return self._rgb, self._depth, self._odom.latest

    def note_latency(self, name: str, seconds: float) -> None:
        """Record a transport latency (``decode_depth``, ``encode_path``, ...) for the status record (any thread)."""
        with self._lock:
            self.latencies_s[name] = float(seconds)

    # ------------------------------------------------------------------ control loop
    def tick(self, now_s: float) -> VelocityCommand:
        """One control step at ``now_s``: pre-emption, watchdogs, grounding, re-planning, command.

        Emits the events of this step and returns its command (zero unless the robot is driving on a
        plan made from fresh sensors)."""
        tic = time.perf_counter()
        with self._lock:
            rgb, depth, cam = self._rgb, self._depth, self._camera
            odom = self._odom.latest
            pending, self._pending_query = self._pending_query, None
        if pending is not None:
            self._start_query(pending[0], pending[1])

        cmd = self._step(now_s, rgb, depth, cam, odom)
        with self._lock:
            arrived = self._pending_query
        if arrived is not None and not cmd.is_zero:
            # a stop (or a new query) arrived while this tick planned: its command is stale, send zero
            cmd = VelocityCommand(now_s, reason="preempted" if arrived[0].strip() else "cancelled")
        self.latencies_s["tick"] = time.perf_counter() - tic
        self._emit("command", now_s, cmd)
        self._emit("status", now_s, self._status(now_s, rgb, depth, odom, cmd))
        return cmd

    def shutdown(self, now_s: float | None = None, reason: str = "shutdown") -> VelocityCommand:
        """End everything: phase ``shutdown``, a zero command is emitted (and returned)."""
        now = self.clock() if now_s is None else now_s
        self._phase, self._reason, self._message = "shutdown", "shutdown", reason
        self._follower.set_path_world(np.zeros((0, 2)))
        cmd = VelocityCommand(now, reason="shutdown")
        self._emit("command", now, cmd)
        with self._lock:
            rgb, depth, odom = self._rgb, self._depth, self._odom.latest
        self._emit("status", now, self._status(now, rgb, depth, odom, cmd))
        return cmd

    # ------------------------------------------------------------------ internals
    def _start_query(self, text: str, stamp_s: float) -> None:
        from dearllava.models.grounding.prompt import clean_query

        was_active = self._phase in ("grounding", "driving")
        self._reset_query_state()
        if not text.strip():
            self._query = None
            self._phase, self._reason = ("stopped", "cancelled") if was_active else ("idle", "")
            self._message = "query cancelled" if was_active else ""
            return
        try:
            q = clean_query(text)
        except Exception as exc:  # noqa: BLE001 - a bad query from the network stops, never crashes
            self._phase, self._reason, self._message = "stopped", "bad_query", str(exc)
            return
        self._query = q
        self._phase = "grounding"
        self._reason = "preempted" if was_active else ""
        self._message = "previous query pre-empted" if was_active else ""
        self._last_rgb_grounded = stamp_s - 1e-9  # ground on an image taken after the query arrived
        self._ground_attempts = 0

    def _reset_query_state(self) -> None:
        self._planner = None
        self._goal_odom = None
        self._box = None
        self._mu = None
        self._plans = 0
        self._driven_m = 0.0
        self._last_xy = None
        self._since_plan_m = math.inf
        self._last_plan_t = -math.inf
        self._need_fresh_plan = True
        self._follower = PurePursuit(self.robot, self.config.follower)

    def _stop(self, now_s: float, reason: str, message: str) -> VelocityCommand:
        self._phase, self._reason, self._message = "stopped", reason, message
        self._follower.set_path_world(np.zeros((0, 2)))
        return VelocityCommand(now_s, reason=reason)

    def _hold(self, now_s: float, reason: str, message: str) -> VelocityCommand:
        self._reason, self._message = reason, message
        self._need_fresh_plan = True
        return VelocityCommand(now_s, reason=reason)

    def _age(self, now_s: float, msg) -> float | None:
        return None if msg is None else now_s - float(msg.stamp_s)

    def _step(self, now_s, rgb, depth, cam, odom) -> VelocityCommand:
        if self._phase in ("idle", "stopped", "shutdown"):
            return VelocityCommand(now_s, reason=self._reason or self._phase)
        cfg = self.config
        # --- watchdogs: a query is active
        odom_age = self._age(now_s, odom)
        if odom_age is None or odom_age > cfg.sensor_timeout_s:
            what = "no odometry received" if odom is None else f"odometry {odom_age:.2f} s old"
            return self._hold(now_s, "stale_odometry", f"{what} (limit {cfg.sensor_timeout_s} s): zero command")
        depth_age = self._age(now_s, depth)
        if depth_age is None or depth_age > cfg.sensor_timeout_s:
            what = "no depth image received" if depth is None else f"depth {depth_age:.2f} s old"
            return self._hold(now_s, "stale_depth", f"{what} (limit {cfg.sensor_timeout_s} s): zero command")
        if cam is None:
            return self._hold(now_s, "no_camera_info", "no camera intrinsics received: zero command")
        pose_now = OdomPose.from_matrix(odom.T_odom_base)
        self._accumulate(pose_now)
        if self._phase == "grounding":
            return self._ground(now_s, rgb, depth, cam)
        return self._drive(now_s, rgb, depth, cam, pose_now)

    def _accumulate(self, pose: OdomPose) -> None:
        xy = np.array([pose.x, pose.y])
        if self._last_xy is not None:
            d = float(np.hypot(*(xy - self._last_xy)))
            self._driven_m += d
            self._since_plan_m += d
        self._last_xy = xy

    def _camera_for(self, cam: CameraIntrinsics, shape) -> object:
        camera = cam.camera
        h, w = int(shape[0]), int(shape[1])
        if (camera.width, camera.height) != (w, h):
            camera = camera.resized(w, h)  # same field of view, intrinsics scaled to the depth image
        return camera

    def _sanitised(self, depth: DepthImage) -> np.ndarray:
        """``depth`` cleaned once per message (the plan and the bumper read the same image)."""
        if self._clean_depth is not None and self._clean_depth[0] is depth:
            return self._clean_depth[1]
        t = time.perf_counter()
        d = clean_depth(depth.depth, self.config.max_depth)
        self.latencies_s["sanitise"] = time.perf_counter() - t
        self._clean_depth = (depth, d)
        return d

    def _ground(self, now_s, rgb, depth, cam) -> VelocityCommand:
        cfg = self.config
        if rgb is None or rgb.stamp_s <= self._last_rgb_grounded or now_s - rgb.stamp_s > cfg.sensor_timeout_s:
            return self._hold(now_s, "waiting_for_images", "waiting for an RGB image taken after the query")
        if abs(rgb.stamp_s - depth.stamp_s) > cfg.rgb_depth_tolerance_s:
            return self._hold(now_s, "waiting_for_images",
                              f"RGB and depth {abs(rgb.stamp_s - depth.stamp_s):.2f} s apart (limit "
                              f"{cfg.rgb_depth_tolerance_s} s)")
        with self._lock:
            T = self._odom.pose_at(rgb.stamp_s, cfg.sync_tolerance_s)
        if T is None:
            return self._hold(now_s, "waiting_for_images", "no odometry at the RGB image's stamp")
        self._last_rgb_grounded = rgb.stamp_s
        d = self._sanitised(depth)
        camera = self._camera_for(cam, d.shape)
        t = time.perf_counter()
        try:
            g = self.agent.ground(rgb.rgb, d, camera, T, self.T_base_camera, self._query, rgb.stamp_s,
                                  keep_images=False, footprint=self.robot.footprint)
        except Exception as exc:  # noqa: BLE001 - the model failing stops the robot, never crashes the loop
            self.latencies_s["ground"] = time.perf_counter() - t
            return self._stop(now_s, "planner_error", f"grounding failed: {type(exc).__name__}: {exc}")
        self.latencies_s["ground"] = time.perf_counter() - t
        self._ground_attempts += 1
        box = g.answer.box.as_list() if g.answer.box is not None else None
        goal = None if g.goal is None else np.asarray(g.goal.goal_world, dtype=np.float64)
        self._box = box
        self._emit("grounding", now_s, GroundingResult(rgb.stamp_s, self._query, g.status, g.answer.raw, box, goal,
                                                       g.message, float(g.latency_s), rgb.rgb))
        if g.status == "not_found":
            return self._stop(now_s, "not_found", g.message or "target not found: no motion")
        if g.status != "found":
            if self._ground_attempts < cfg.max_ground_attempts:
                return self._hold(now_s, "waiting_for_images", f"{g.message}; grounding again on the next image")
            return self._stop(now_s, "no_valid_depth", g.message or "no valid depth at the target")
        from dearllava.agent.agent import GroundedPlanner

        self._goal_odom = goal
        self._planner = GroundedPlanner(self.agent, self._query, camera, self.T_base_camera, cfg.reground_every_m,
                                        target_world=g.goal.target_point, footprint=self.robot.footprint)
        self._regroundings_seen = 0
        self._phase, self._reason, self._message = "driving", "", ""
        self._need_fresh_plan = True
        self._since_plan_m = math.inf
        return VelocityCommand(now_s, reason="planning")

    def _drive(self, now_s, rgb, depth, cam, pose_now: OdomPose) -> VelocityCommand:
        cfg = self.config
        goal = self._goal_odom
        if math.hypot(pose_now.x - goal[0], pose_now.y - goal[1]) <= cfg.success_radius:
            return self._stop(now_s, "success", f"goal reached (within {cfg.success_radius} m)")
        due = self._need_fresh_plan or replan_due(self._since_plan_m, now_s - self._last_plan_t,
                                                  self._follower.finished, cfg.replan_distance,
                                                  cfg.replan_interval_s)
        if due and depth.stamp_s > self._last_depth_used:
            with self._lock:
                T = self._odom.pose_at(depth.stamp_s, cfg.sync_tolerance_s)
            if T is not None:
                stop = self._plan(now_s, rgb, depth, cam, T)
                if stop is not None:
                    return stop
        if self._need_fresh_plan:  # no plan from the current sensors yet: stand still
            self._reason, self._message = "waiting_for_images", "waiting for a depth image to plan from"
            return VelocityCommand(now_s, reason="planning")
        self._reason, self._message = "", ""
        cmd = self._command(now_s, pose_now)
        blocked = self._bumper(now_s, depth, cam, pose_now, cmd)
        return blocked if blocked is not None else cmd

    def _bumper(self, now_s, depth, cam, pose_now: OdomPose, cmd: VelocityCommand) -> VelocityCommand | None:
        """The depth bumper (module doc): a stop command, or None to drive on."""
        cfg = self.config
        if cfg.stop_distance_m is None:
            return None
        if depth.stamp_s > self._bumper_depth_t:  # each depth image is read once
            self._bumper_depth_t = depth.stamp_s
            d = self._sanitised(depth)
            t = time.perf_counter()
            self._free_ahead_m = free_distance_ahead(d, self._camera_for(cam, d.shape), self.T_base_camera,
                                                     self.robot.footprint, cfg.bumper)
            self.latencies_s["bumper"] = time.perf_counter() - t
            with self._lock:
                T = self._odom.pose_at(depth.stamp_s, cfg.sync_tolerance_s)
            self._bumper_pose = OdomPose.from_matrix(T) if T is not None else pose_now  # where the image was taken
        free = self._free_ahead_m
        if cmd.v <= 0.0 or free is None:
            return None
        # what is left now: less what the base drove since the image, and what this command drives until the
        # next tick (a late image on a loaded machine stops the base earlier, not later)
        img = self._bumper_pose
        free_now = free - math.hypot(pose_now.x - img.x, pose_now.y - img.y) - cmd.v / cfg.control_rate_hz
        if free_now >= cfg.stop_distance_m:
            return None
        ahead = front_and_half_width(self.robot.footprint)[0] + free  # the blocking return, ahead of the image's pose
        blocker = np.array([img.x + ahead * math.cos(img.yaw), img.y + ahead * math.sin(img.yaw)])
        to_goal = float(np.hypot(*(blocker - self._goal_odom[:2])))
        left = math.hypot(pose_now.x - self._goal_odom[0], pose_now.y - self._goal_odom[1])
        if to_goal <= cfg.success_radius:
            return self._stop(now_s, "success", f"goal reached: stopped {max(free_now, 0.0):.2f} m short of the "
                              f"target, which blocks the way ({left:.2f} m from the goal)")
        return self._stop(now_s, "obstacle_stop", f"obstacle {max(free_now, 0.0):.2f} m ahead of the bumper (limit "
                          f"{cfg.stop_distance_m} m), {left:.2f} m from the goal")

    def _plan(self, now_s, rgb, depth, cam, T) -> VelocityCommand | None:
        cfg = self.config
        d = self._sanitised(depth)
        camera = self._camera_for(cam, d.shape)
        pose = OdomPose.from_matrix(T)
        state = PlanningState(pose, float(depth.stamp_s))
        rgb_img = rgb.rgb if rgb is not None and abs(rgb.stamp_s - depth.stamp_s) <= cfg.rgb_depth_tolerance_s else None
        self._last_depth_used = depth.stamp_s
        t = time.perf_counter()
        try:  # the goal (re-grounding may move it), then the plan to it in the depth image's base frame
            goal_odom = self._planner.update_goal(self._goal_odom, d, rgb=rgb_img, camera=camera, state=state)
            goal_base = pose.to_base(np.asarray(goal_odom, dtype=np.float64)[None])[0].astype(np.float32)
            plan = self._planner.plan(d, goal_base, rgb=rgb_img, camera=camera, state=state,
                                      footprint=self.robot.footprint)
        except Exception as exc:  # noqa: BLE001
            self.latencies_s["plan"] = time.perf_counter() - t
            return self._stop(now_s, "planner_error", f"{type(exc).__name__}: {exc}")
        self.latencies_s["plan"] = time.perf_counter() - t
        self._plans += 1
        regrounded = getattr(self._planner, "regroundings", [])
        for g in regrounded[self._regroundings_seen:]:  # the grounded planner grounded the target again
            box = g.answer.box.as_list() if g.answer.box is not None else None
            goal = None if g.goal is None else np.asarray(g.goal.goal_world, dtype=np.float64)
            if g.status == "found":
                self._box = box
            self._emit("grounding", now_s, GroundingResult(float(depth.stamp_s), self._query, g.status, g.answer.raw,
                                                           box, goal, g.message, float(g.latency_s), rgb_img))
        self._regroundings_seen = len(regrounded)
        problem = check_plan(plan)
        if problem:
            return self._stop(now_s, "invalid_plan", problem)
        self._goal_odom = np.asarray(goal_odom, dtype=np.float64)  # the goal this plan was made for
        mu = float(plan.fear[0])
        self._mu = mu
        traj = np.asarray(plan.trajectory[0], dtype=np.float64)
        if traj.shape[1] == 2:
            traj = np.concatenate([traj, np.zeros((len(traj), 1))], axis=1)
        pts_odom = traj @ T[:3, :3].T + T[:3, 3]
        self._emit("path", now_s, PlannedPath(float(depth.stamp_s), pts_odom, traj,
                                              np.asarray(plan.keypoints[0]), mu, T))
        if mu > cfg.fear_threshold:
            return self._stop(now_s, "fear_stop", f"collision probability {mu:.2f} > {cfg.fear_threshold}")
        self._follower.set_trajectory(traj, RobotState(pose.x, pose.y, pose.yaw))
        self._since_plan_m = 0.0
        self._last_plan_t = now_s
        self._need_fresh_plan = False
        return None

    def _command(self, now_s: float, pose_now: OdomPose) -> VelocityCommand:
        state = RobotState(pose_now.x, pose_now.y, pose_now.yaw)
        a, b = self._follower.command(state, self._goal_odom[:2])
        if isinstance(self.robot, HunterSEConfig):
            v = max(-self.robot.max_reverse_speed, min(self.robot.max_speed, float(a)))
            steer = max(-self.robot.max_steer, min(self.robot.max_steer, float(b)))
            return VelocityCommand(now_s, v, ackermann_yaw_rate(v, steer, self.robot.wheelbase), steer)
        v = max(0.0, min(self.robot.max_speed, float(a)))
        w = max(-self.robot.max_yaw_rate, min(self.robot.max_yaw_rate, float(b)))
        return VelocityCommand(now_s, v, w, None)

    def _status(self, now_s, rgb, depth, odom, cmd: VelocityCommand) -> StatusRecord:
        phase = self._phase
        if phase in ("grounding", "driving") and self._reason in ("stale_odometry", "stale_depth", "no_camera_info"):
            phase = "holding"
        dist = None
        if self._goal_odom is not None and odom is not None:
            x, y, _ = odom.xy_yaw
            dist = math.hypot(x - self._goal_odom[0], y - self._goal_odom[1])
        with self._lock:
            latencies = dict(self.latencies_s)
        return StatusRecord(
            stamp_s=now_s, phase=phase, reason=self._reason, message=self._message, query=self._query,
            box=self._box, goal_odom=None if self._goal_odom is None else self._goal_odom.tolist(), mu=self._mu,
            distance_to_goal_m=dist, driven_m=self._driven_m, plans=self._plans, latencies_s=latencies,
            ages_s={"depth": self._age(now_s, depth), "rgb": self._age(now_s, rgb), "odometry": self._age(now_s, odom)},
            command=cmd.to_dict(),
        )
