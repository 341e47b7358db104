"""``dearllava robot run``: the :class:`~dearllava.robot.runtime.AgentRuntime` as a ROS 2 node over Zenoh.

:class:`RobotNode` subscribes to the sensor and query topics of :class:`~dearllava.robot.config.RobotRunConfig`
(deserialising CDR with rosbags), feeds the runtime, runs its control loop at ``runtime.control_rate_hz``
and publishes what the runtime emits: ``geometry_msgs/Twist`` on every tick, ``nav_msgs/Path`` on every
plan, the status record as JSON (``std_msgs/String``) and, after a grounding, the RGB image with the box
(``sensor_msgs/Image``). On :meth:`RobotNode.stop` (SIGINT/SIGTERM in the CLI) it publishes a zero
command before closing its Zenoh session.
"""

from __future__ import annotations

import json
import logging
import threading
import time

import numpy as np

from dearllava.robot import ros_messages as rm
from dearllava.robot.config import FramesConfig, RobotRunConfig
from dearllava.robot.messages import CameraIntrinsics, DepthImage, OdometryPose, RgbImage
from dearllava.robot.runtime import AgentRuntime
from dearllava.robot.zenoh_node import ZenohNode, open_session

log = logging.getLogger(__name__)

#: Zero commands published on shutdown (several, in case one is dropped on a best-effort link).
SHUTDOWN_ZERO_COMMANDS = 3


def build_agent(section, verbose: bool = False):
    """The agent of an ``agent:`` config section: the shipped (or given) checkpoints, one backbone with
    both adapters; ``planner: straight`` swaps the planning phase for a straight line (transport checks)."""
    import torch

    from dearllava.agent.agent import Agent, AgentConfig
    from dearllava.agent.checkpoints import resolve_checkpoints

    if section.torch_threads:
        torch.set_num_threads(int(section.torch_threads))
    planning_dir, grounding_dir = resolve_checkpoints(section.checkpoint)
    from dearllava.eval.planners import mirror_config, projection_config, refine_config

    config = AgentConfig(refine=None if section.refine is None else refine_config(str(section.refine)),
                         goal_clearance=section.goal_clearance,
                         mirror_plans=None if section.mirror_plans is None else mirror_config(str(section.mirror_plans)),
                         mirror=section.grounding_views.mirror_config(),
                         projection=projection_config(str(section.projection)))
    agent = Agent.from_checkpoints(planning_dir, grounding_dir, section.device, config)
    if section.planner == "straight":
        from dearllava.eval.planners import StraightPlanner

        agent.planner = StraightPlanner()
    return agent


class RobotNode:
    """Wires a :class:`ZenohNode` to an :class:`AgentRuntime` (see module doc).

    Args:
        config: the run configuration.
        runtime: the runtime to drive (its events are published).
        session: an open Zenoh session (None: opened from ``config.zenoh``).
    """

    def __init__(self, config: RobotRunConfig, runtime: AgentRuntime, session=None) -> None:
        self.config = config
        self.runtime = runtime
        own = session is None
        session = session if session is not None else open_session(config.zenoh.session_config())
        ros = config.ros
        self.node = ZenohNode(ros.node_name, session, ros.namespace, ros.domain_id, ros.enclave, ros.distro,
                              own_session=own)
        self.codec = self.node.codec
        self.T_base_odom_child = FramesConfig.matrix(config.frames.T_base_odom_child)
        self._T_child_base = np.linalg.inv(self.T_base_odom_child)
        t = config.topics
        self.pub_cmd = self.node.create_publisher(t.cmd_vel.name, rm.TWIST, t.cmd_vel.qos)
        self.pub_path = self.node.create_publisher(t.path.name, rm.PATH, t.path.qos)
        self.pub_status = self.node.create_publisher(t.status.name, rm.STRING, t.status.qos)
        self.pub_debug = self.node.create_publisher(t.debug_image.name, rm.IMAGE, t.debug_image.qos)
        self.node.create_subscription(t.rgb.name, rm.IMAGE, self._on_rgb, t.rgb.qos)
        self.node.create_subscription(t.depth.name, rm.IMAGE, self._on_depth, t.depth.qos)
        self.node.create_subscription(t.camera_info.name, rm.CAMERA_INFO, self._on_info, t.camera_info.qos)
        self.node.create_subscription(t.odometry.name, rm.ODOMETRY, self._on_odom, t.odometry.qos)
        self.node.create_subscription(t.query.name, rm.STRING, self._on_query, t.query.qos)
        self._last_status = -np.inf
        self.commands_sent = 0
        self._stop = threading.Event()
        self._closed = False
        runtime.subscribe(self._on_event)

    # ------------------------------------------------------------------ inputs (Zenoh threads)
    def _stamp(self, msg, info) -> float:
        return rm.stamp_of(msg) if self.config.ros.stamps == "header" else info.received_s

    def _on_rgb(self, msg, info) -> None:
        t = time.perf_counter()
        rgb = rm.rgb_from_image(msg)
        self.runtime.note_latency("decode_rgb", info.decode_s + time.perf_counter() - t)
        self.runtime.on_rgb(RgbImage(self._stamp(msg, info), rgb, msg.header.frame_id))

    def _on_depth(self, msg, info) -> None:
        t = time.perf_counter()
        depth = rm.depth_from_image(msg)
        self.runtime.note_latency("decode_depth", info.decode_s + time.perf_counter() - t)
        self.runtime.on_depth(DepthImage(self._stamp(msg, info), depth, msg.header.frame_id))

    def _on_info(self, msg, info) -> None:
        self.runtime.on_camera_info(CameraIntrinsics(self._stamp(msg, info), rm.camera_from_info(msg),
                                                     msg.header.frame_id))

    def _on_odom(self, msg, info) -> None:
        T_odom_child = rm.pose_from_odometry(msg)
        self.runtime.note_latency("decode_odometry", info.decode_s)
        self.runtime.on_odometry(OdometryPose(self._stamp(msg, info), T_odom_child @ self._T_child_base))

    def _on_query(self, msg, info) -> None:
        log.info("query %r", msg.data)
        self.runtime.on_query(msg.data, info.received_s if self.config.ros.stamps == "receipt" else time.time())

    # ------------------------------------------------------------------ outputs (tick thread)
    def _on_event(self, ev) -> None:
        frames = self.config.frames
        if ev.kind == "command":
            c = ev.data
            z = c.yaw_rate
            if self.config.robot.angular_z == "steering_angle":
                z = c.steer if c.steer is not None else 0.0
            t = time.perf_counter()
            self.pub_cmd.publish(self.codec.twist(c.v, z))
            self.runtime.note_latency("encode_cmd_vel", time.perf_counter() - t)
            self.commands_sent += 1
        elif ev.kind == "path":
            t = time.perf_counter()
            self.pub_path.publish(self.codec.path(ev.data.points_odom, ev.data.stamp_s, frames.odom))
            self.runtime.note_latency("encode_path", time.perf_counter() - t)
        elif ev.kind == "status":
            if ev.stamp_s - self._last_status >= 1.0 / self.config.ros.status_rate_hz or \
                    ev.data.phase in ("stopped", "shutdown"):
                self._last_status = ev.stamp_s
                self.pub_status.publish(self.codec.string(json.dumps(ev.data.to_dict())))
        elif ev.kind == "grounding" and self.config.ros.publish_debug_image and ev.data.rgb is not None:
            img = rm.draw_box(ev.data.rgb, ev.data.box)
            self.pub_debug.publish(self.codec.image_rgb8(img, ev.data.stamp_s, frames.base))

    # ------------------------------------------------------------------ loop
    def spin(self, duration_s: float | None = None, clock=time.time) -> None:
        """Tick the runtime at ``control_rate_hz`` until :meth:`stop` (or ``duration_s``), then shut down."""
        period = 1.0 / self.runtime.config.control_rate_hz
        end = None if duration_s is None else clock() + duration_s
        next_t = clock()
        try:
            while not self._stop.is_set() and (end is None or clock() < end):
                self.runtime.tick(clock())
                next_t += period
                delay = next_t - clock()
                if delay < -period:  # a slow plan: do not try to catch up with a burst of ticks
                    next_t = clock()
                    delay = 0.0
                self._stop.wait(max(delay, 0.0))
        finally:
            self.shutdown(clock())

    def stop(self) -> None:
        """Ask :meth:`spin` to end (safe from a signal handler or another thread)."""
        self._stop.set()

    def shutdown(self, now_s: float | None = None) -> None:
        """Zero command (published :data:`SHUTDOWN_ZERO_COMMANDS` times), then close the node."""
        if self._closed:
            return
        self._closed = True
        self.runtime.shutdown(now_s if now_s is not None else time.time())  # emits and publishes one zero command
        for _ in range(SHUTDOWN_ZERO_COMMANDS - 1):
            self.pub_cmd.publish(self.codec.twist(0.0, 0.0))
            time.sleep(0.01)
        time.sleep(0.05)  # let the last samples leave before the session closes
        self.node.close()
