"""Kinematic robot models of the simulator: the paper's AgileX Hunter SE (Ackermann) and a point robot.

The vehicle descriptions (state, footprints, configs, Ackermann relations) live in
:mod:`dearllava.control.vehicle`, shared with the real-robot runtime; they are re-exported here so
``from dearllava.sim.robot import HunterSEConfig, RobotState`` keeps working.

Frames and units
----------------
* A robot's state is its planar pose in the **world** frame (:class:`RobotState`).
* Commands: ``(v, omega)`` (m/s, rad/s) for :class:`PointRobot`, ``(v, steer)`` (m/s, rad) for
  :class:`HunterSE`. ``dt`` is seconds.
"""

from __future__ import annotations

import math

from dearllava.control.vehicle import (  # noqa: F401 - re-exported
    DiscFootprint,
    Footprint,
    HunterSEConfig,
    PointRobotConfig,
    RectangleFootprint,
    RobotConfig,
    RobotState,
    ackermann_yaw_rate,
    robot_config_by_name,
)
from dearllava.errors import ConfigError

# ----------------------------------------------------------------------------------------------
# Robots
# ----------------------------------------------------------------------------------------------


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


class PointRobot:
    """Unicycle kinematics with turn-in-place: ``step((v, omega), dt)``; v >= 0 is forward speed (m/s)."""

    def __init__(self, config: PointRobotConfig | None = None, state: RobotState | None = None) -> None:
        self.config = config or PointRobotConfig()
        self.state = state or RobotState()

    @property
    def footprint(self) -> DiscFootprint:
        return self.config.footprint

    def clip(self, command: tuple[float, float]) -> tuple[float, float]:
        """Clip ``(v, omega)`` to the limits (m/s, rad/s). Reverse driving is not allowed (v >= 0)."""
        v, w = float(command[0]), float(command[1])
        return (min(max(v, 0.0), self.config.max_speed), min(max(w, -self.config.max_yaw_rate), self.config.max_yaw_rate))

    def step(self, command: tuple[float, float], dt: float) -> RobotState:
        """Integrate ``(v, omega)`` for ``dt`` seconds (exact arc integration); returns the new world state."""
        v, w = self.clip(command)
        s = self.state
        if abs(w) < 1e-9:
            nx, ny = s.x + v * dt * math.cos(s.yaw), s.y + v * dt * math.sin(s.yaw)
        else:
            r = v / w
            nyaw = s.yaw + w * dt
            nx = s.x + r * (math.sin(nyaw) - math.sin(s.yaw))
            ny = s.y - r * (math.cos(nyaw) - math.cos(s.yaw))
        self.state = RobotState(nx, ny, _wrap(s.yaw + w * dt))
        return self.state


class HunterSE:
    """Ackermann (kinematic bicycle) model of the AgileX Hunter SE: ``step((v, steer), dt)``.

    The base origin is the footprint centre; the bicycle model's rear axle is ``wheelbase / 2``
    behind it (the Hunter SE's axles are symmetric about the body centre). ``v`` (m/s) is the speed
    of the base origin along the heading, ``steer`` (rad) the virtual front-wheel angle.
    """

    def __init__(self, config: HunterSEConfig | None = None, state: RobotState | None = None) -> None:
        self.config = config or HunterSEConfig()
        self.state = state or RobotState()
        self.steer = 0.0

    @property
    def footprint(self) -> RectangleFootprint:
        return self.config.footprint

    def clip(self, command: tuple[float, float]) -> tuple[float, float]:
        """Clip ``(v, steer)`` to speed (m/s) and steering (rad) limits."""
        c = self.config
        v = min(max(float(command[0]), -c.max_reverse_speed), c.max_speed)
        steer = min(max(float(command[1]), -c.max_steer), c.max_steer)
        return v, steer

    def yaw_rate(self, v: float, steer: float) -> float:
        """Yaw rate (rad/s) of the bicycle model with the reference at the body centre.

        With the reference point half-way between the axles the slip angle is
        ``beta = atan(tan(steer) / 2)`` and ``yaw_rate = v * cos(beta) * tan(steer) / wheelbase``.
        """
        return ackermann_yaw_rate(v, steer, self.config.wheelbase)

    def step(self, command: tuple[float, float], dt: float) -> RobotState:
        """Integrate ``(v, steer)`` for ``dt`` seconds (midpoint rule); returns the new world state."""
        v, steer = self.clip(command)
        if math.isfinite(self.config.max_steer_rate):
            d = self.config.max_steer_rate * dt
            steer = min(max(steer, self.steer - d), self.steer + d)
        self.steer = steer
        beta = math.atan(0.5 * math.tan(steer))
        w = self.yaw_rate(v, steer)
        s = self.state
        mid_yaw = s.yaw + 0.5 * w * dt
        nx = s.x + v * dt * math.cos(mid_yaw + beta)
        ny = s.y + v * dt * math.sin(mid_yaw + beta)
        self.state = RobotState(nx, ny, _wrap(s.yaw + w * dt))
        return self.state


Robot = PointRobot | HunterSE


def make_robot(config: RobotConfig, state: RobotState | None = None) -> Robot:
    """Robot instance for a config (:class:`HunterSEConfig` -> :class:`HunterSE`, else :class:`PointRobot`)."""
    if isinstance(config, HunterSEConfig):
        return HunterSE(config, state)
    if isinstance(config, PointRobotConfig):
        return PointRobot(config, state)
    raise ConfigError(f"unknown robot config {type(config).__name__}")
