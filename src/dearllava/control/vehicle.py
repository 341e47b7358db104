"""Vehicle descriptions shared by the simulator and the real-robot runtime: planar state, footprints,
the paper's AgileX Hunter SE (Ackermann) and a point/holonomic robot, and the Ackermann relations
between speed, steering angle, curvature and yaw rate.

Nothing here integrates motion (the simulator's kinematic models are :mod:`dearllava.sim.robot`) or
touches sensors: :mod:`dearllava.control.follower` (pure pursuit) and :mod:`dearllava.robot` import
this module without importing the simulator.

Frames and units
----------------
* A robot's state is its planar pose in the **world** (= odom) frame: ``x``, ``y`` (metres) of the
  base origin (floor point under the robot centre) and ``yaw`` (radians, counter-clockwise from +x).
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
# Ackermann relations (bicycle model, reference point half-way between the axles)
# ----------------------------------------------------------------------------------------------


def ackermann_yaw_rate(v: float, steer: float, wheelbase: float) -> float:
    """Yaw rate (rad/s) of the bicycle model at speed ``v`` (m/s) and steering angle ``steer`` (rad).

    With the reference point half-way between the axles the slip angle is
    ``beta = atan(tan(steer) / 2)`` and ``yaw_rate = v * cos(beta) * tan(steer) / wheelbase``.
    """
    beta = math.atan(0.5 * math.tan(steer))
    return v * math.cos(beta) * math.tan(steer) / wheelbase


def ackermann_steer_for_curvature(kappa: float, wheelbase: float) -> float:
    """Steering angle (rad) that makes the body centre of a bicycle model follow curvature ``kappa`` (1/m).

    With the reference point half-way between the axles, ``kappa = cos(beta) tan(steer) / L`` and
    ``tan(beta) = tan(steer) / 2``, which solves to ``tan(steer) = kL / sqrt(1 - (kL)^2 / 4)``.
    Curvatures beyond the model's reach (``|kL| >= 2``) give the largest representable angle.
    """
    kl = kappa * wheelbase
    q = 1.0 - 0.25 * kl * kl
    if q <= 1e-6:
        return math.copysign(math.pi / 2 - 1e-3, kl)
    return math.atan(kl / math.sqrt(q))


def ackermann_steer_for_yaw_rate(v: float, yaw_rate: float, wheelbase: float) -> float:
    """Steering angle (rad) giving ``yaw_rate`` (rad/s) at speed ``v`` (m/s): the inverse of
    :func:`ackermann_yaw_rate` (0 when ``v`` is 0: an Ackermann base cannot turn on the spot)."""
    if abs(v) < 1e-9:
        return 0.0
    return ackermann_steer_for_curvature(yaw_rate / v, wheelbase)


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
