"""The simulator as a ROS 2 robot: renders RGB-D from a world, publishes it with odometry and camera info
over Zenoh (rmw_zenoh's format, the topics of ``robot.yaml``) and drives its simulated base from
``/cmd_vel`` alone (``dearllava robot sim``).

It is the other end of ``dearllava robot run`` for trying the runtime without a robot, and of the
loopback end-to-end test. The kinematics are the simulator's (:class:`~dearllava.sim.robot.HunterSE`:
``cmd_vel`` speed + yaw rate -> steering angle with the bicycle model, or the steering angle itself with
``robot.angular_z: steering_angle``); a command older than ``cmd_timeout_s`` stops the base, as real base
drivers do. Collisions of the footprint with the world are recorded (the simulated robot stops there).

Frames: the world frame is the odom frame; odometry is ``T_odom_base`` of the base itself
(``child_frame_id`` = ``frames.base``). Stamps are ``time.time()``.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from dearllava.control.vehicle import HunterSEConfig, RobotState, ackermann_steer_for_yaw_rate
from dearllava.robot import ros_messages as rm
from dearllava.robot.config import FramesConfig, RobotRunConfig
from dearllava.robot.zenoh_node import ZenohNode

log = logging.getLogger(__name__)


@dataclass
class SimBridgeConfig:
    """Rates and sensor settings of the simulated robot.

    Attributes:
        camera_rate_hz: RGB, depth and camera info per second (10 Hz; the ZED runs at 15-30 Hz).
        odometry_rate_hz: odometry messages per second (50 Hz).
        physics_dt: integration step (s).
        image_scale: render at this fraction of iPlanner's 640x360 camera (0.5: the shipped adapters').
        depth_encoding: ``32FC1`` (metres, the ZED default) or ``16UC1`` (millimetres).
        cmd_timeout_s: a command older than this stops the base (0.5 s).
        node_name: the simulated robot's node name.
    """

    camera_rate_hz: float = 10.0
    odometry_rate_hz: float = 50.0
    physics_dt: float = 0.02
    image_scale: float = 0.5
    depth_encoding: str = "32FC1"
    cmd_timeout_s: float = 0.5
    node_name: str = "dearllava_sim_robot"


@dataclass
class SimState:
    """What the simulated robot did (world = odom frame)."""

    pose: RobotState
    driven_m: float = 0.0
    collided: bool = False
    collision_at: tuple[float, float] | None = None
    commands: int = 0
    last_command: tuple[float, float] | None = None
    path: list = field(default_factory=list)


class SimRobotBridge:
    """A simulated robot on a Zenoh session (see module doc).

    Args:
        config: the same :class:`RobotRunConfig` the agent uses (topics, frames, domain, robot limits).
        world: a built-in world ``name:seed`` or a world folder.
        start: world-frame ``(x, y, yaw)``.
        session: an open Zenoh session (the bridge does not close it unless ``own_session``).
    """

    def __init__(self, config: RobotRunConfig, world: str, start, session, bridge: SimBridgeConfig | None = None,
                 own_session: bool = False) -> None:
        from dearllava.eval.evalworld import EvalWorld, open_world
        from dearllava.geometry.camera import IPLANNER_SIM_CAMERA
        from dearllava.sim.camera import Renderer
        from dearllava.sim.robot import make_robot

        self.config = config
        self.bridge = bridge or SimBridgeConfig()
        self.env = EvalWorld(open_world(world), spec=world)
        cam = IPLANNER_SIM_CAMERA
        if self.bridge.image_scale != 1.0:
            cam = cam.resized(max(round(cam.width * self.bridge.image_scale), 1),
                              max(round(cam.height * self.bridge.image_scale), 1))
        self.camera = cam
        self.T_base_camera = FramesConfig.matrix(config.frames.T_base_camera)
        self.renderer = Renderer(self.env.world, cam, self.T_base_camera)
        self.robot_config = config.robot.robot_config()
        s0 = RobotState(*map(float, start))
        self.bot = make_robot(self.robot_config, RobotState(s0.x, s0.y, s0.yaw))
        self.state = SimState(RobotState(s0.x, s0.y, s0.yaw), path=[(s0.x, s0.y)])
        ros = config.ros
        self.node = ZenohNode(self.bridge.node_name, session, ros.namespace, ros.domain_id, ros.enclave, ros.distro,
                              own_session=own_session)
        self.codec = self.node.codec
        t = config.topics
        self.pub_rgb = self.node.create_publisher(t.rgb.name, rm.IMAGE, t.rgb.qos)
        self.pub_depth = self.node.create_publisher(t.depth.name, rm.IMAGE, t.depth.qos)
        self.pub_info = self.node.create_publisher(t.camera_info.name, rm.CAMERA_INFO, t.camera_info.qos)
        self.pub_odom = self.node.create_publisher(t.odometry.name, rm.ODOMETRY, t.odometry.qos)
        self._cmd_lock = threading.Lock()
        self._cmd: tuple[float, float, float] | None = None  # (v, angular_z, received)
        self.node.create_subscription(t.cmd_vel.name, rm.TWIST, self._on_cmd, t.cmd_vel.qos)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.sim_time = 0.0

    # ------------------------------------------------------------------ cmd_vel in
    def _on_cmd(self, msg, info) -> None:
        v, z = rm.twist_values(msg)
        with self._cmd_lock:
            self._cmd = (v, z, time.time())
            self.state.commands += 1
            self.state.last_command = (v, z)

    def _command(self, now: float) -> tuple[float, float]:
        """The simulator's command ``(v, steer)`` (Ackermann) or ``(v, omega)`` from the latest Twist."""
        with self._cmd_lock:
            cmd = self._cmd
        if cmd is None or now - cmd[2] > self.bridge.cmd_timeout_s:
            return (0.0, 0.0)
        v, z = cmd[0], cmd[1]
        if isinstance(self.robot_config, HunterSEConfig):
            if self.config.robot.angular_z == "steering_angle":
                return (v, z)
            return (v, ackermann_steer_for_yaw_rate(v, z, self.robot_config.wheelbase))
        return (v, z)

    # ------------------------------------------------------------------ sensors out
    def publish_odometry(self, stamp: float, v: float = 0.0, yaw_rate: float = 0.0) -> None:
        s = self.bot.state
        self.pub_odom.publish(self.codec.odometry(s.matrix(), stamp, self.config.frames.odom,
                                                  self.config.frames.base, v, yaw_rate))

    def publish_camera(self, stamp: float) -> None:
        frame = self.renderer.render(self.bot.state.matrix(), self.sim_time, rgb=True, labels=False)
        cam_frame = "camera_optical_frame"
        self.pub_rgb.publish(self.codec.image_rgb8(frame.rgb, stamp, cam_frame))
        self.pub_depth.publish(self.codec.image_depth(frame.depth, stamp, cam_frame, self.bridge.depth_encoding))
        self.pub_info.publish(self.codec.camera_info(self.camera, stamp, cam_frame))

    # ------------------------------------------------------------------ loop
    def step(self, now: float, dt: float) -> None:
        """Integrate the latest command for ``dt`` seconds and check the footprint for collisions."""
        if self.state.collided:
            return
        cmd = self._command(now)
        prev = self.bot.state
        new = self.bot.step(cmd, dt)
        self.sim_time += dt
        ds = math.hypot(new.x - prev.x, new.y - prev.y)
        self.state.driven_m += ds
        self.state.pose = RobotState(new.x, new.y, new.yaw)
        if ds > 0:
            self.state.path.append((new.x, new.y))
        if self.env.checker.collides(new, self.robot_config.footprint, self.sim_time):
            self.state.collided, self.state.collision_at = True, (new.x, new.y)
            log.warning("simulated robot collided at (%.2f, %.2f)", new.x, new.y)

    def run(self, duration_s: float | None = None, until=None) -> SimState:
        """Real-time loop: physics every ``physics_dt``, odometry and camera at their rates, until
        :meth:`stop`, ``duration_s`` or ``until(state)`` is true."""
        b = self.bridge
        t0 = time.time()
        next_phys = next_odom = next_cam = t0
        last = t0
        while not self._stop.is_set():
            now = time.time()
            if duration_s is not None and now - t0 > duration_s:
                break
            if until is not None and until(self.state):
                break
            if now >= next_phys:
                self.step(now, min(now - last, 0.1) if now > last else b.physics_dt)
                last = now
                next_phys += b.physics_dt
            if now >= next_odom:
                cmd = self._command(now)
                yaw_rate = cmd[1]
                if isinstance(self.robot_config, HunterSEConfig):
                    yaw_rate = self.bot.yaw_rate(*self.bot.clip(cmd))
                self.publish_odometry(now, cmd[0], yaw_rate)
                next_odom += 1.0 / b.odometry_rate_hz
            if now >= next_cam:
                self.publish_camera(now)
                next_cam += 1.0 / b.camera_rate_hz
            # fell far behind (a slow render, a busy CPU): skip ahead instead of bursting
            next_phys, next_odom, next_cam = (max(t, now - 0.5) for t in (next_phys, next_odom, next_cam))
            self._stop.wait(max(min(next_phys, next_odom, next_cam) - time.time(), 0.0))
        return self.state

    def start(self, **kwargs) -> None:
        """:meth:`run` in a background thread."""
        self._thread = threading.Thread(target=self.run, kwargs=kwargs, name="sim-robot", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def close(self) -> None:
        self.stop()
        self.node.close()


def target_position(world: str, entity_id: int) -> np.ndarray:
    """World-frame ``(x, y)`` of an entity (for checks of where the robot ended)."""
    from dearllava.eval.evalworld import open_world

    w = open_world(world)
    return np.asarray(w.entity(int(entity_id)).position_at(0.0), dtype=np.float64)[:2]
