"""Test doubles for the robot runtime: an agent whose grounding answer and plans are scripted, and a
minimal sensor feed on a simulated clock. The real grounder/planner classes are used unchanged
elsewhere (the end-to-end test); here only the safety logic is under test."""

from __future__ import annotations

import socket

import numpy as np

from dearllava.geometry.camera import PinholeCamera
from dearllava.geometry.frames import camera_mount
from dearllava.models.grounding.answer import Box, GroundingAnswer
from dearllava.models.grounding.projection import ProjectedGoal
from dearllava.planning import Plan
from dearllava.robot.messages import CameraIntrinsics, DepthImage, OdometryPose, RgbImage

CAMERA = PinholeCamera(64, 36, 40.0, 40.0, 32.0, 18.0)
T_BASE_CAMERA = camera_mount(0.5, 0.0)


def pose(x: float, y: float, yaw: float = 0.0) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = [x, y]
    return T


class ScriptedPlanner:
    """Straight line to the goal (base frame) with a fixed (or scripted) collision probability."""

    name = "scripted"

    def __init__(self, mu=0.0):
        self.mu = mu
        self.calls = []

    def plan(self, depth, goal, **kwargs):
        self.calls.append({"depth": np.asarray(depth).copy(), "goal": np.asarray(goal).copy(), **kwargs})
        g = np.asarray(goal, dtype=np.float64).reshape(3)
        n = max(int(np.linalg.norm(g[:2]) / 0.1), 2)
        traj = np.linspace(np.zeros(3), g, n)
        mu = self.mu(len(self.calls)) if callable(self.mu) else self.mu
        return Plan(traj[None, 1::max(n // 5, 1)][:, :5], traj[None], np.array([mu]))


class FakeAgent:
    """``ground`` answers ``status`` with a goal at ``goal_world``; ``planner`` is a :class:`ScriptedPlanner`.

    Records what ``ground`` saw (depth, pose) so tests can check sanitising and synchronisation."""

    def __init__(self, goal_world=(5.0, 0.0, 0.0), status="found", mu=0.0):
        self.goal_world = np.asarray(goal_world, dtype=np.float64)
        self.status = status
        self.planner = ScriptedPlanner(mu)
        self.grounded = []
        self.active = "planning"

    def use(self, adapter):
        self.active = adapter
        return 0.0

    def ground(self, rgb, depth, camera, T_world_base, T_base_camera, query, time_s=0.0, keep_images=True,
               footprint=None):
        from dearllava.agent.agent import GroundingOutcome

        self.grounded.append({"depth": np.asarray(depth).copy(), "pose": np.asarray(T_world_base).copy(),
                              "query": query, "time_s": time_s, "footprint": footprint})
        status = self.status(len(self.grounded)) if callable(self.status) else self.status
        if status == "found":
            ans = GroundingAnswer("found", Box(0.4, 0.4, 0.6, 0.6), "[0.40, 0.40, 0.60, 0.60]")
            goal = ProjectedGoal(self.goal_world.copy(), np.zeros(3), (32.0, 18.0), 3.0, 10, "depth_mode")
            return GroundingOutcome("found", ans, goal, "", T_world_base, time_s, 0.01, 0.0)
        if status == "not_found":
            ans = GroundingAnswer("not_found", None, "not found")
            return GroundingOutcome("not_found", ans, None, "target not found", T_world_base, time_s, 0.01, 0.0)
        ans = GroundingAnswer("found", Box(0.4, 0.4, 0.6, 0.6), "[0.40, 0.40, 0.60, 0.60]")
        return GroundingOutcome("no_valid_depth", ans, None, "no valid depth in the box", T_world_base, time_s,
                                0.01, 0.0)


class Feed:
    """Sends RGB, depth, camera info and odometry to a runtime on a simulated clock and integrates the
    commanded motion as a unicycle (x, y, yaw) with the commanded speed and yaw rate."""

    def __init__(self, runtime, x=0.0, y=0.0, yaw=0.0, depth_value=3.0):
        self.rt = runtime
        self.t = 0.0
        self.x, self.y, self.yaw = x, y, yaw
        self.depth_value = depth_value
        self.commands = []
        self.send_depth = True
        self.send_odom = True
        self.send_rgb = True
        self.depth_override = None

    def sensors(self):
        if self.send_odom:
            self.rt.on_odometry(OdometryPose(self.t, pose(self.x, self.y, self.yaw)))
        if self.send_depth:
            d = self.depth_override if self.depth_override is not None else np.full((36, 64), self.depth_value,
                                                                                    np.float32)
            self.rt.on_depth(DepthImage(self.t, d))
        if self.send_rgb:
            self.rt.on_rgb(RgbImage(self.t, np.zeros((36, 64, 3), np.uint8)))
        self.rt.on_camera_info(CameraIntrinsics(self.t, CAMERA))

    def step(self, dt=0.05):
        self.sensors()
        cmd = self.rt.tick(self.t)
        self.commands.append(cmd)
        self.x += cmd.v * dt * np.cos(self.yaw)
        self.y += cmd.v * dt * np.sin(self.yaw)
        self.yaw += cmd.yaw_rate * dt
        self.t += dt
        return cmd

    def run(self, seconds, dt=0.05):
        out = []
        for _ in range(round(seconds / dt)):
            out.append(self.step(dt))
        return out


def free_port() -> int:
    """A free TCP port on 127.0.0.1 (for a Zenoh peer to listen on)."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port
