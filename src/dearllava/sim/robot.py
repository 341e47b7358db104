"""Kinematic robots: the paper's AgileX Hunter SE (Ackermann) and a point/holonomic robot.

Frames and units
----------------
* A robot's state is its planar pose in the **world** frame: ``x``, ``y`` (metres) of the base origin
  (floor point under the robot centre) and ``yaw`` (radians, counter-clockwise from world +x).
* Commands: ``(v, omega)`` (m/s, rad/s) for :class:`PointRobot`, ``(v, steer)`` (m/s, rad) for
  :class:`HunterSE`. ``dt`` is seconds.
* Footprints are expressed in the **base** frame (x forward, y left), see :class:`RectangleFootprint`
  and :class:`DiscFootprint`.

Hunter SE values (paper, Sec. "Real-world experiments" and AgileX data sheet)
---------------------------------------------------------------------------
Footprint 0.87 m wide x 0.82 m long, wheelbase 0.61 m. AgileX lists a minimum turning radius of
about 1.2-1.9 m depending on the variant; we use a steering limit of 0.45 rad (front-axle
bicycle model), i.e. a minimum turning radius of ``0.61 / tan(0.45) = 1.26 m`` for the rear-axle
centre and 1.30 m for the body centre. The maximum speed is limited to 1.0 m/s (the vehicle's 4.8 m/s top speed is never used
for indoor navigation; the paper does not state the driving speed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dearllava.errors import ConfigError

# ----------------------------------------------------------------------------------------------
# State and footprints
# ----------------------------------------------------------------------------------------------


@dataclass
class RobotState:
    """Planar pose of the base origin in the world frame (metres, radians)."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0

    def as_array(self) -> np.ndarray:
        """``[x, y, yaw]`` (world frame, metres / radians)."""
        return np.array([self.x, self.y, self.yaw], dtype=np.float64)

    def matrix(self, z: float = 0.0) -> np.ndarray:
        """``T_world_base`` as a 4x4 matrix (base origin at height ``z`` metres)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        T = np.eye(4)
        T[:2, :2] = [[c, -s], [s, c]]
        T[:3, 3] = [self.x, self.y, z]
        return T

    def to_base(self, points_world: np.ndarray) -> np.ndarray:
        """Express world-frame points ``[..., >=2]`` (metres) in this pose's base frame.

        Only x and y are rotated; further columns (e.g. z) are passed through unchanged.
        """
        p = np.array(points_world, dtype=np.float64, copy=True)
        dx, dy = p[..., 0] - self.x, p[..., 1] - self.y
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        p[..., 0] = c * dx + s * dy
        p[..., 1] = -s * dx + c * dy
        return p

    def to_world(self, points_base: np.ndarray) -> np.ndarray:
        """Express base-frame points ``[..., >=2]`` (metres) in the world frame (inverse of :meth:`to_base`)."""
        p = np.array(points_base, dtype=np.float64, copy=True)
        bx, by = p[..., 0].copy(), p[..., 1].copy()
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        p[..., 0] = self.x + c * bx - s * by
        p[..., 1] = self.y + s * bx + c * by
        return p


@dataclass(frozen=True)
class RectangleFootprint:
    """Axis-aligned rectangle in the base frame: ``length`` along x, ``width`` along y (metres).

    ``center_x`` is the rectangle centre's x in the base frame (0: base origin at the middle).
    """

    length: float
    width: float
    center_x: float = 0.0

    @property
    def inscribed_radius(self) -> float:
        """Radius (m) of the largest disc around the rectangle centre that fits inside."""
        return 0.5 * min(self.length, self.width)

    @property
    def circumscribed_radius(self) -> float:
        """Radius (m) around the **base origin** that contains the whole rectangle."""
        return math.hypot(0.5 * self.length + abs(self.center_x), 0.5 * self.width)

    def corners(self) -> np.ndarray:
        """``[4, 2]`` corners in the base frame (metres), counter-clockwise from front-left."""
        hl, hw = 0.5 * self.length, 0.5 * self.width
        c = self.center_x
        return np.array([[c + hl, hw], [c - hl, hw], [c - hl, -hw], [c + hl, -hw]])


@dataclass(frozen=True)
class DiscFootprint:
    """Disc of ``radius`` metres centred on the base origin."""

    radius: float

    @property
    def inscribed_radius(self) -> float:
        return self.radius

    @property
    def circumscribed_radius(self) -> float:
        return self.radius


Footprint = RectangleFootprint | DiscFootprint


# ----------------------------------------------------------------------------------------------
# Configs
# ----------------------------------------------------------------------------------------------


@dataclass
class HunterSEConfig:
    """AgileX Hunter SE (Ackermann). Defaults: the paper's footprint and wheelbase (see module doc).

    Attributes:
        width: footprint width (m), paper: 0.87.
        length: footprint length (m), paper: 0.82.
        wheelbase: front-rear axle distance (m), paper: 0.61.
        max_steer: steering angle limit (rad) of the bicycle model; 0.45 rad -> 1.26 m turning radius.
        max_speed: forward speed limit (m/s).
        max_reverse_speed: reverse speed limit (m/s, >= 0).
        max_steer_rate: steering rate limit (rad/s); ``inf`` disables it.
        geodesic_radius: inflation radius (m) of the free space used for shortest paths (SPL's p_i);
            half the width, i.e. the robot fits through any gap the geodesic passes.
    """

    width: float = 0.87
    length: float = 0.82
    wheelbase: float = 0.61
    max_steer: float = 0.45
    max_speed: float = 1.0
    max_reverse_speed: float = 0.5
    max_steer_rate: float = math.inf
    geodesic_radius: float = 0.435
    kind: str = field(default="hunter", init=False)

    def __post_init__(self) -> None:
        for name in ("width", "length", "wheelbase", "max_steer", "max_speed", "geodesic_radius"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"HunterSEConfig.{name} must be a positive finite number, got {value!r}")
        if self.max_steer >= math.pi / 2:
            raise ConfigError(f"HunterSEConfig.max_steer must be < pi/2 rad, got {self.max_steer}")

    @property
    def min_turning_radius(self) -> float:
        """Minimum turning radius (m) of the base origin (body centre, half-way between the axles):
        ``wheelbase / (cos(beta) tan(max_steer))`` with ``tan(beta) = tan(max_steer) / 2`` (1.30 m)."""
        beta = math.atan(0.5 * math.tan(self.max_steer))
        return self.wheelbase / (math.cos(beta) * math.tan(self.max_steer))

    @property
    def footprint(self) -> RectangleFootprint:
        return RectangleFootprint(length=self.length, width=self.width)


@dataclass
class PointRobotConfig:
    """Point/holonomic-like robot for iPlanner-style runs: a disc that can turn in place.

    Attributes:
        radius: footprint radius (m); also the inflation radius of the geodesic free space.
        max_speed: forward speed limit (m/s).
        max_yaw_rate: turn-rate limit (rad/s).
    """

    radius: float = 0.3
    max_speed: float = 1.0
    max_yaw_rate: float = 1.5
    kind: str = field(default="point", init=False)

    def __post_init__(self) -> None:
        for name in ("radius", "max_speed", "max_yaw_rate"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"PointRobotConfig.{name} must be a positive finite number, got {value!r}")

    @property
    def geodesic_radius(self) -> float:
        return self.radius

    @property
    def footprint(self) -> DiscFootprint:
        return DiscFootprint(radius=self.radius)


RobotConfig = HunterSEConfig | PointRobotConfig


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
        beta = math.atan(0.5 * math.tan(steer))
        return v * math.cos(beta) * math.tan(steer) / self.config.wheelbase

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


def robot_config_by_name(name: str) -> RobotConfig:
    """``"hunter"`` -> :class:`HunterSEConfig`, ``"point"`` or ``"point:R"`` (radius R metres) -> :class:`PointRobotConfig`."""
    if name == "hunter":
        return HunterSEConfig()
    if name == "point":
        return PointRobotConfig()
    if name.startswith("point:"):
        try:
            radius = float(name.split(":", 1)[1])
        except ValueError:
            raise ConfigError(f"robot {name!r}: radius after 'point:' must be a number (metres)") from None
        return PointRobotConfig(radius=radius)
    raise ConfigError(f"unknown robot {name!r}; choose 'hunter', 'point' or 'point:RADIUS'")
