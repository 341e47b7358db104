"""``robot.yaml``: topics, frames, domain, QoS, robot limits and runtime rules of ``dearllava robot run``,
as one typed dataclass tree (:class:`RobotRunConfig`) with documented defaults.

:data:`DEFAULT_CONFIG_YAML` is the commented default file (``dearllava robot config --out robot.yaml``
writes it); reading it gives exactly ``RobotRunConfig()``. Every key is optional; an unknown key or a
wrong value is a :class:`~dearllava.errors.ConfigError` naming the key path (``topics.rgb.qos.depth``).
Sensor topics default to the ZED ROS 2 wrapper's (v5.x names; 4.x names in the comments).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dearllava.control.follower import PurePursuitConfig
from dearllava.control.vehicle import HunterSEConfig, PointRobotConfig
from dearllava.errors import ConfigError, echo
from dearllava.models.grounding.mirror import (
    AGENT_FUSE,
    AGENT_NOT_FOUND_VOTES,
    AGENT_SHIFT_MIRROR,
    AGENT_VIEW_SHIFT_PX,
    MirrorConfig,
)
from dearllava.robot.rmw_zenoh import Qos
from dearllava.robot.runtime import RuntimeConfig
from dearllava.robot.zenoh_node import ZenohSessionConfig


def _qos(reliability="reliable", depth=10, durability="volatile", history="keep_last") -> Qos:
    return Qos(reliability=reliability, durability=durability, history=history, depth=depth)


@dataclass
class TopicConfig:
    """One topic: its name (absolute, or relative to ``ros.namespace``) and QoS (announced in the
    liveliness token; reliability and history also set the Zenoh publisher's behaviour)."""

    name: str
    qos: Qos = field(default_factory=_qos)


def _topic(name: str, reliability: str, depth: int):
    return field(default_factory=lambda: TopicConfig(name, _qos(reliability=reliability, depth=depth)))


@dataclass
class TopicsConfig:
    """Topics read (rgb, depth, camera_info, odometry, query) and written (path, cmd_vel, status, debug_image)."""

    rgb: TopicConfig = _topic("/zed/zed_node/rgb/color/rect/image", "best_effort", 5)  # noqa: RUF009
    depth: TopicConfig = _topic("/zed/zed_node/depth/depth_registered", "best_effort", 5)  # noqa: RUF009
    camera_info: TopicConfig = _topic("/zed/zed_node/depth/camera_info", "best_effort", 5)  # noqa: RUF009
    odometry: TopicConfig = _topic("/odom", "best_effort", 5)  # noqa: RUF009
    query: TopicConfig = _topic("/dearllava/query", "reliable", 10)  # noqa: RUF009
    path: TopicConfig = _topic("/dearllava/path", "reliable", 10)  # noqa: RUF009
    cmd_vel: TopicConfig = _topic("/cmd_vel", "reliable", 10)  # noqa: RUF009
    status: TopicConfig = _topic("/dearllava/status", "reliable", 10)  # noqa: RUF009
    debug_image: TopicConfig = _topic("/dearllava/debug_image", "best_effort", 1)  # noqa: RUF009


#: The camera optical frame 0.5 m above the base origin, looking along +x (the simulator's mount).
DEFAULT_T_BASE_CAMERA = (0.0, 0.0, 0.5, -0.5, 0.5, -0.5, 0.5)
IDENTITY7 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)


@dataclass
class FramesConfig:
    """Frames (TF names) and the static transforms, each ``[x, y, z, qx, qy, qz, qw]`` (metres; the
    order ``tf2_echo`` prints: translation, then quaternion x, y, z, w).

    Attributes:
        odom: frame of the published path (the odometry's frame).
        base: the robot base frame (x forward, y left, z up, origin on the floor under the robot centre).
        T_base_camera: pose of the depth image's optical frame (x right, y down, z forward) in ``base``
            (``tf2_echo base_link zed_left_camera_optical_frame``).
        T_base_odom_child: pose of the odometry message's child frame in ``base`` (identity when the
            odometry is of the base itself; the ZED's own ``~/odom`` is of ``zed_camera_link``).
    """

    odom: str = "odom"
    base: str = "base_link"
    T_base_camera: tuple[float, ...] = DEFAULT_T_BASE_CAMERA
    T_base_odom_child: tuple[float, ...] = IDENTITY7

    def __post_init__(self) -> None:
        for name in ("T_base_camera", "T_base_odom_child"):
            v = tuple(getattr(self, name))
            if len(v) != 7 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v):
                raise ConfigError(f"frames.{name} must be 7 numbers [x, y, z, qx, qy, qz, qw], got {echo(v)}")
            if np.linalg.norm(v[3:]) < 1e-6:
                raise ConfigError(f"frames.{name}: the quaternion is zero")
            setattr(self, name, tuple(float(x) for x in v))

    @staticmethod
    def matrix(v7) -> np.ndarray:
        from scipy.spatial.transform import Rotation

        T = np.eye(4)
        q = np.asarray(v7[3:], dtype=np.float64)
        T[:3, :3] = Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()
        T[:3, 3] = v7[:3]
        return T


@dataclass
class RosConfig:
    """The node as ROS 2 sees it.

    Attributes:
        domain_id: ``ROS_DOMAIN_ID`` (0).
        namespace: node namespace (``/``); relative topic names go under it.
        node_name: the node's name (``dearllava_agent``).
        enclave: SROS enclave (``/``: none).
        distro: whose message definitions give the type hashes: ``jazzy`` or ``kilted`` (identical for
            every type used here), ``latest``.
        stamps: ``header`` (message ages from ``header.stamp``, clocks synchronised with this machine)
            or ``receipt`` (ages from the arrival time: a robot clock that is not synchronised, sim time).
        status_rate_hz: status messages per second (every control tick is still in the runtime's events).
        publish_debug_image: publish the RGB image with the grounded box after every grounding.
    """

    domain_id: int = 0
    namespace: str = "/"
    node_name: str = "dearllava_agent"
    enclave: str = "/"
    distro: str = "jazzy"
    stamps: str = "header"
    status_rate_hz: float = 5.0
    publish_debug_image: bool = True

    def __post_init__(self) -> None:
        from dearllava.robot import rmw_zenoh as rz

        if not isinstance(self.domain_id, int) or not 0 <= self.domain_id <= 232:
            raise ConfigError(f"ros.domain_id must be an integer in 0..232, got {echo(self.domain_id)}")
        rz.check_namespace(self.namespace)
        rz.check_node_name(self.node_name)
        if self.stamps not in ("header", "receipt"):
            raise ConfigError(f"ros.stamps must be 'header' or 'receipt', got {echo(self.stamps)}")
        if self.distro not in ("humble", "jazzy", "kilted", "latest"):
            raise ConfigError(f"ros.distro must be jazzy, kilted, humble or latest, got {echo(self.distro)}")
        if not self.status_rate_hz > 0:
            raise ConfigError(f"ros.status_rate_hz must be positive, got {echo(self.status_rate_hz)}")


@dataclass
class RobotLimits:
    """The base and how ``cmd_vel`` is written.

    Attributes:
        kind: ``hunter`` (AgileX Hunter SE, Ackermann) or ``point`` (turns in place).
        max_speed: m/s (1.0). max_reverse_speed: m/s (0.5; the runtime never reverses by default).
        max_steer: steering limit of the virtual central front wheel, rad (0.45). wheelbase: m (0.61).
        max_yaw_rate: rad/s, point robots only (1.5).
        angular_z: what ``cmd_vel.angular.z`` carries: ``yaw_rate`` (rad/s, REP-103 convention) or
            ``steering_angle`` (rad: AgileX's hunter_base driver reads angular.z as the central steering
            angle).
    """

    kind: str = "hunter"
    max_speed: float = 1.0
    max_reverse_speed: float = 0.5
    max_steer: float = 0.45
    wheelbase: float = 0.61
    max_yaw_rate: float = 1.5
    angular_z: str = "yaw_rate"

    def __post_init__(self) -> None:
        if self.kind not in ("hunter", "point"):
            raise ConfigError(f"robot.kind must be 'hunter' or 'point', got {echo(self.kind)}")
        if self.angular_z not in ("yaw_rate", "steering_angle"):
            raise ConfigError(f"robot.angular_z must be 'yaw_rate' or 'steering_angle', got {echo(self.angular_z)}")
        if self.angular_z == "steering_angle" and self.kind != "hunter":
            raise ConfigError("robot.angular_z: steering_angle needs robot.kind: hunter")
        self.robot_config()

    def robot_config(self):
        if self.kind == "hunter":
            return HunterSEConfig(max_speed=self.max_speed, max_reverse_speed=self.max_reverse_speed,
                                  max_steer=self.max_steer, wheelbase=self.wheelbase)
        return PointRobotConfig(max_speed=self.max_speed, max_yaw_rate=self.max_yaw_rate)


@dataclass
class GroundingViewsSection:
    """The views the grounding adds to the camera's and how their boxes are fused (beyond the paper; the
    fields of :class:`~dearllava.models.grounding.mirror.MirrorConfig`). The defaults are the agent's own
    (``AgentConfig.mirror``): the view and its mirror image, each also shifted 8 px left and right, six views
    fused by consensus, the camera's view alone deciding "not found".

    Attributes:
        mirror: also ground the mirrored view (left and right swapped in the query) (``MirrorConfig.enabled``).
        shift_px: also ground the view shifted this many pixels of the 320 x 180 grounding view left and
            right (0: no shifts).
        shift_mirror: shift the mirrored view too (six views in all).
        fuse: ``consensus`` (the box most views agree with) or ``first`` (the camera's view leads).
        not_found_votes: 0: the camera's view alone decides "not found"; k >= 1: every view is grounded and
            the answer is "not found" where at least k of them found nothing (at most the number of views).
        min_agreement: the IoU a further box needs with the leading one to be averaged in.
    """

    mirror: bool = True
    shift_px: int = AGENT_VIEW_SHIFT_PX
    shift_mirror: bool = AGENT_SHIFT_MIRROR
    fuse: str = AGENT_FUSE
    not_found_votes: int = AGENT_NOT_FOUND_VOTES
    min_agreement: float = MirrorConfig.min_agreement

    def __post_init__(self) -> None:
        for key in ("mirror", "shift_mirror"):
            if not isinstance(getattr(self, key), bool):
                raise ConfigError(f"{key} must be true or false, got {echo(getattr(self, key))}")
        for key in ("shift_px", "not_found_votes"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"{key} must be an integer, got {echo(value)}")
        if isinstance(self.min_agreement, bool) or not isinstance(self.min_agreement, (int, float)):
            raise ConfigError(f"min_agreement must be a number, got {echo(self.min_agreement)}")
        if not isinstance(self.fuse, str):
            raise ConfigError(f"fuse must be a string, got {echo(self.fuse)}")
        self.mirror_config()  # the rules on values (ranges, fuse names, votes against views) are MirrorConfig's

    def mirror_config(self) -> MirrorConfig:
        """The agent's :class:`~dearllava.models.grounding.mirror.MirrorConfig` of these keys."""
        return MirrorConfig(enabled=self.mirror, min_agreement=float(self.min_agreement), shift_px=self.shift_px,
                            fuse=self.fuse, shift_mirror=self.shift_mirror, not_found_votes=self.not_found_votes)


@dataclass
class AgentSection:
    """The models.

    Attributes:
        checkpoint: folder with ``planning/`` and ``grounding/`` (None: the shipped tiny checkpoints).
        device: ``cpu``, ``cuda``, ``cuda:1`` ...
        planner: ``agent`` (the planning adapter) or ``straight`` (a straight line to the grounded goal:
            a transport check that needs no trained planner; never on a real robot near obstacles).
        torch_threads: CPU threads for torch (None: torch's default).
        refine: the plan refinement on the cost map of each depth image, with the camera mounting
            of ``frames.T_base_camera`` (:mod:`dearllava.refine`): ``KEY=VALUE,...`` options (``""``,
            the default: the agent's defaults; the evaluator's ``refine[...]`` keys), or None (off:
            the network's plans and fear as they are, the paper's agent).
        goal_clearance: move the grounded goal back towards the robot until its footprint there touches
            nothing the depth image shows (``AgentConfig.goal_clearance``; default true; false: the stand-off alone).
        mirror_plans: also plan on each depth image's mirror image and average the plans that agree
            (``AgentConfig.mirror_plans``): ``KEY=VALUE,...`` options (``""``: the defaults, ``agree_m=M``), or
            None (the default: one plan per image).
        grounding_views: the grounding's test-time views and their fusion (:class:`GroundingViewsSection`;
            the agent's defaults).
        projection: the box -> goal projection (``AgentConfig.projection``): ``RULE`` or ``RULE[KEY=VALUE,...]``
            with a KEY a field of :class:`~dearllava.models.grounding.projection.ProjectionConfig` (default
            ``depth_mode``, its defaults).
    """

    checkpoint: str | None = None
    device: str = "cpu"
    planner: str = "agent"
    torch_threads: int | None = None
    refine: str | None = ""
    goal_clearance: bool = True
    mirror_plans: str | None = None
    grounding_views: GroundingViewsSection = field(default_factory=GroundingViewsSection)
    projection: str = "depth_mode"

    def __post_init__(self) -> None:
        if not isinstance(self.goal_clearance, bool):
            raise ConfigError(f"agent.goal_clearance must be true or false, got {echo(self.goal_clearance)}")
        if self.planner not in ("agent", "straight"):
            raise ConfigError(f"agent.planner must be 'agent' or 'straight', got {echo(self.planner)}")
        if self.refine is not None:
            from dearllava.eval.planners import refine_config

            refine_config(str(self.refine))  # a bad option fails when the file is read
        if self.mirror_plans is not None:
            from dearllava.eval.planners import mirror_config

            mirror_config(str(self.mirror_plans))
        from dearllava.eval.planners import projection_config

        projection_config(str(self.projection))


@dataclass
class ZenohSection:
    """Zenoh transport (see :class:`~dearllava.robot.zenoh_node.ZenohSessionConfig`); ``--zenoh`` on the
    command line replaces ``connect``."""

    connect: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    listen: tuple[str, ...] = ()
    mode: str = "peer"

    def session_config(self) -> ZenohSessionConfig:
        return ZenohSessionConfig(connect=tuple(self.connect), listen=tuple(self.listen), mode=self.mode)

    def __post_init__(self) -> None:
        if isinstance(self.connect, str):
            self.connect = (self.connect,)
        if isinstance(self.listen, str):
            self.listen = (self.listen,)
        self.session_config()


@dataclass
class RobotRunConfig:
    """Everything ``dearllava robot run`` needs (sections as in :data:`DEFAULT_CONFIG_YAML`)."""

    zenoh: ZenohSection = field(default_factory=ZenohSection)
    ros: RosConfig = field(default_factory=RosConfig)
    topics: TopicsConfig = field(default_factory=TopicsConfig)
    frames: FramesConfig = field(default_factory=FramesConfig)
    robot: RobotLimits = field(default_factory=RobotLimits)
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    agent: AgentSection = field(default_factory=AgentSection)

    @classmethod
    def from_dict(cls, d: dict | None) -> RobotRunConfig:
        return _build(cls, d or {}, "")

    @classmethod
    def from_yaml_text(cls, text: str, source: str = "robot.yaml") -> RobotRunConfig:
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ConfigError(f"{source}: not valid YAML ({exc})") from None
        if data is not None and not isinstance(data, dict):
            raise ConfigError(f"{source}: the top level must be a mapping of sections, got {type(data).__name__}")
        try:
            return cls.from_dict(data)
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None

    @classmethod
    def from_yaml(cls, path) -> RobotRunConfig:
        p = Path(path)
        if not p.is_file():
            raise ConfigError(f"config file {p} does not exist (write the defaults with `dearllava robot config "
                              f"--out {p}`)")
        return cls.from_yaml_text(p.read_text(), str(p))

    def to_dict(self) -> dict:
        return _plain(self)


def _plain(obj):
    if dataclasses.is_dataclass(obj):
        return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    return obj


_NESTED = {Qos, TopicConfig, TopicsConfig, FramesConfig, RosConfig, RobotLimits, RuntimeConfig, AgentSection,
           GroundingViewsSection, ZenohSection, PurePursuitConfig}


def _build(cls, data, path: str):
    """``cls(**data)`` recursively, with unknown keys and bad types reported by key path."""
    if not isinstance(data, dict):
        raise ConfigError(f"{path or 'config'} must be a mapping, got {echo(data)}")
    import typing

    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    kwargs = {}
    for key, value in data.items():
        where = f"{path}.{key}" if path else str(key)
        if key not in fields:
            raise ConfigError(f"unknown key {where!r} (known: {', '.join(fields)})")
        hint = hints.get(key)
        sub = next((t for t in _NESTED if hint is t), None)
        if sub is not None:
            if cls is TopicsConfig and isinstance(value, str):
                value = {"name": value}
            if sub is TopicConfig:
                default = getattr(cls(), key) if cls is TopicsConfig else None
                value = dict(value) if isinstance(value, dict) else value
                if isinstance(value, dict) and default is not None:
                    value.setdefault("name", default.name)
                    qos = value.get("qos", {})
                    if isinstance(qos, dict):  # keys given replace the topic's default QoS, one by one
                        value["qos"] = {**_plain(default.qos), **qos}
            value = _build(sub, value, where)
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[key] = value
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"{path + ': ' if path else ''}{exc}") from None
    except TypeError as exc:
        raise ConfigError(f"{path or 'config'}: {exc}") from None


DEFAULT_CONFIG_YAML = """\
# dearllava robot run --config robot.yaml: every key is optional; these are the defaults.
zenoh:
  connect: [tcp/127.0.0.1:7447]    # rmw_zenoh's router (ros2 run rmw_zenoh_cpp rmw_zenohd); --zenoh replaces it
  listen: []                       # e.g. [tcp/0.0.0.0:0] to accept direct peer connections
  mode: peer                       # peer (as rmw_zenoh's sessions) or client (everything via the router)
ros:
  domain_id: 0                     # ROS_DOMAIN_ID
  namespace: /
  node_name: dearllava_agent
  enclave: /
  distro: jazzy                    # message definitions for the type hashes (jazzy = kilted for these types)
  stamps: header                   # header: ages from header.stamp (synchronised clocks); receipt: arrival time
  status_rate_hz: 5.0
  publish_debug_image: true
topics:                            # name, or {name: ..., qos: {reliability, durability, history, depth}}
  rgb:                             # sensor_msgs/Image (rgb8, bgr8, rgba8, bgra8, mono8)
    name: /zed/zed_node/rgb/color/rect/image        # ZED wrapper 4.x: /zed/zed_node/rgb/image_rect_color
    qos: {reliability: best_effort, depth: 5}
  depth:                           # sensor_msgs/Image, 32FC1 metres or 16UC1 millimetres, registered to rgb
    name: /zed/zed_node/depth/depth_registered
    qos: {reliability: best_effort, depth: 5}
  camera_info:                     # sensor_msgs/CameraInfo of the depth image
    name: /zed/zed_node/depth/camera_info
    qos: {reliability: best_effort, depth: 5}
  odometry:                        # nav_msgs/Odometry: T_odom_child (see frames.T_base_odom_child)
    name: /odom
    qos: {reliability: best_effort, depth: 5}
  query:                           # std_msgs/String: the target in words; an empty string cancels
    name: /dearllava/query
    qos: {reliability: reliable, depth: 10}
  path:                            # nav_msgs/Path, frames.odom
    name: /dearllava/path
    qos: {reliability: reliable, depth: 10}
  cmd_vel:                         # geometry_msgs/Twist: linear.x m/s, angular.z (robot.angular_z)
    name: /cmd_vel
    qos: {reliability: reliable, depth: 10}
  status:                          # std_msgs/String: JSON status record
    name: /dearllava/status
    qos: {reliability: reliable, depth: 10}
  debug_image:                     # sensor_msgs/Image rgb8: the grounding image with the box drawn
    name: /dearllava/debug_image
    qos: {reliability: best_effort, depth: 1}
frames:
  odom: odom
  base: base_link
  T_base_camera: [0.0, 0.0, 0.5, -0.5, 0.5, -0.5, 0.5]   # optical frame in base: x y z qx qy qz qw
  T_base_odom_child: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0] # the odometry's child frame in base
robot:
  kind: hunter                     # hunter (AgileX Hunter SE, Ackermann) or point
  max_speed: 1.0                   # m/s
  max_reverse_speed: 0.5           # m/s
  max_steer: 0.45                  # rad, central front wheel
  wheelbase: 0.61                  # m
  max_yaw_rate: 1.5                # rad/s (point robots)
  angular_z: yaw_rate              # yaw_rate (rad/s) or steering_angle (rad, AgileX hunter_base driver)
runtime:
  replan_distance: 0.15            # m, paper
  replan_interval_s: 1.0           # s, re-plan on a timer when standing
  success_radius: 0.8              # m, paper
  fear_threshold: 0.5              # stop when mu > 0.5, paper
  sensor_timeout_s: 0.5            # depth/odometry older than this -> zero command
  sync_tolerance_s: 0.1
  rgb_depth_tolerance_s: 0.1
  max_depth: 10.0                  # m, beyond = no return (as the training data)
  control_rate_hz: 20.0
  max_ground_attempts: 2
  reground_every_m: null
  odometry_history_s: 2.0
  stop_distance_m: 0.3             # m, depth bumper: stop when something is this close ahead of the front (null: off)
  bumper:                          # which depth returns are in the way: height above the floor, corridor margin
    min_height_m: 0.1
    max_height_m: 1.6
    side_margin_m: 0.05
    min_points: 5
agent:
  checkpoint: null                 # folder with planning/ and grounding/ (null: the shipped tiny checkpoints)
  device: cpu
  planner: agent                   # agent, or straight (transport check only)
  refine: ""                       # plan refinement on the depth image's cost map: "" (defaults), "KEY=VALUE,..." or null (off)
  goal_clearance: true             # goal moved back until the footprint there touches nothing the depth image shows
  mirror_plans: null               # also plan on the mirrored depth image: null (off), "" (defaults) or "agree_m=M"
  grounding_views:                 # the grounding's test-time views (beyond the paper), their boxes fused
    mirror: true                   # also ground the mirrored view (left and right swapped in the query)
    shift_px: 8                    # px of the 320x180 view: also the views shifted left and right (0: none)
    shift_mirror: true             # shift the mirrored view too (six views in all)
    fuse: consensus                # consensus (the box most views agree with) or first (the camera's view leads)
    not_found_votes: 0             # 0: the camera's view decides "not found"; k: where k views find nothing
    min_agreement: 0.2             # IoU a box needs with the leading box to be averaged in
  projection: depth_mode           # box -> 3D goal: depth_mode or centre_window, or "depth_mode[KEY=VALUE,...]"
  torch_threads: null
"""
