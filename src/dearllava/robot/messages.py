"""What the runtime consumes and produces: plain, middleware-free records (no ROS, no Zenoh).

Inputs are timestamped sensor messages; outputs are a velocity command, the planned path and a status
record, all delivered as :class:`RuntimeEvent` objects to whoever subscribes to the runtime
(the ROS 2 node, a browser console, a test).

Frames and units
----------------
* ``stamp_s``: seconds, in the clock the runtime's ``tick(now_s)`` uses (wall clock for a robot, the
  simulation clock for the simulator); ages and the 0.5 s staleness limit are measured in it.
* Odometry: ``T_odom_base`` 4x4, the robot base (x forward, y left, z up, origin on the floor under the
  robot centre) in the odom frame, metres. Goals and paths are odom-frame, metres.
* Images: RGB ``uint8 [H, W, 3]``; depth ``float32 [H, W]`` metres along the optical z axis
  (0 = no return; NaN/inf allowed on input, sanitised by the runtime).
* Commands: ``v`` m/s along the base x axis, ``yaw_rate`` rad/s (counter-clockwise), ``steer`` rad
  (the virtual central front-wheel angle of an Ackermann base; None for a point robot).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class RgbImage:
    """A colour image: ``rgb uint8 [H, W, 3]`` taken at ``stamp_s``."""

    stamp_s: float
    rgb: np.ndarray
    frame_id: str = ""


@dataclass
class DepthImage:
    """A depth image registered to the RGB camera: ``depth float32 [H, W]`` metres (0/NaN/inf = no return)."""

    stamp_s: float
    depth: np.ndarray
    frame_id: str = ""


@dataclass
class CameraIntrinsics:
    """Pinhole intrinsics of the depth image (:class:`dearllava.geometry.camera.PinholeCamera`)."""

    stamp_s: float
    camera: object
    frame_id: str = ""


@dataclass
class OdometryPose:
    """``T_odom_base [4, 4]`` (metres) at ``stamp_s``."""

    stamp_s: float
    T_odom_base: np.ndarray

    @property
    def xy_yaw(self) -> tuple[float, float, float]:
        """Planar pose ``(x, y, yaw)`` (m, m, rad) of the base in the odom frame."""
        T = self.T_odom_base
        return float(T[0, 3]), float(T[1, 3]), math.atan2(float(T[1, 0]), float(T[0, 0]))


@dataclass
class VelocityCommand:
    """One command to the base (see module doc for units). ``reason`` says why it is zero, if it is."""

    stamp_s: float
    v: float = 0.0
    yaw_rate: float = 0.0
    steer: float | None = None
    reason: str = ""

    @property
    def is_zero(self) -> bool:
        return self.v == 0.0 and self.yaw_rate == 0.0

    def to_dict(self) -> dict:
        return {"stamp_s": self.stamp_s, "v": round(self.v, 4), "yaw_rate": round(self.yaw_rate, 4),
                "steer": None if self.steer is None else round(self.steer, 4), "reason": self.reason}


@dataclass
class PlannedPath:
    """A new plan: the spline samples in the odom frame ``points_odom [M, 3]`` (and the base frame at
    planning time, ``points_base``), its keypoints (base frame), the collision probability ``mu`` and the
    pose ``T_odom_base`` it was planned from (at the depth image's stamp)."""

    stamp_s: float
    points_odom: np.ndarray
    points_base: np.ndarray
    keypoints_base: np.ndarray
    mu: float
    T_odom_base: np.ndarray

    def to_dict(self) -> dict:
        return {"stamp_s": self.stamp_s, "mu": round(float(self.mu), 4),
                "points_odom": np.asarray(self.points_odom).round(3).tolist()}


@dataclass
class GroundingResult:
    """One grounding of the query: the answer, the normalised box ``[x1, y1, x2, y2]`` (None when not
    found), the odom-frame goal, and the RGB image it was found in (for a debug image)."""

    stamp_s: float
    query: str
    status: str
    raw: str
    box: list[float] | None
    goal_odom: np.ndarray | None
    message: str
    latency_s: float
    rgb: np.ndarray | None = None

    def to_dict(self) -> dict:
        return {"stamp_s": self.stamp_s, "query": self.query, "status": self.status, "raw": self.raw,
                "box": self.box, "goal_odom": None if self.goal_odom is None else
                np.asarray(self.goal_odom).round(3).tolist(), "message": self.message,
                "latency_s": round(self.latency_s, 4)}


@dataclass
class StatusRecord:
    """The runtime's state after one tick (JSON-ready through :meth:`to_dict`).

    Attributes:
        phase: ``idle`` (no query), ``grounding``, ``driving``, ``holding`` (a query is active but a sensor
            is stale or missing: zero command until it is fresh again), ``stopped`` (the query ended, see
            ``reason``), ``shutdown``.
        reason: short code: ``success``, ``fear_stop``, ``not_found``, ``no_valid_depth``,
            ``invalid_plan``, ``planner_error``, ``cancelled``, ``preempted``, ``stale_depth``,
            ``stale_odometry``, ``no_camera_info``, ``waiting_for_images``, ``shutdown`` (empty while
            everything is fine).
        message: one readable line.
        query: the active (or last) query; box: its normalised box; goal_odom: the goal (odom frame, m).
        mu: the last plan's collision probability; distance_to_goal_m: planar distance (m).
        driven_m: distance driven since the query started; plans: planner calls for this query.
        latencies_s: last ``ground``, ``plan`` (model), ``sanitise``, ``tick`` times and whatever the
            transport adds (``decode_*``, ``encode_*``), seconds.
        ages_s: age of the newest depth, RGB and odometry at this tick (None: never received).
        command: the command of this tick.
    """

    stamp_s: float
    phase: str
    reason: str = ""
    message: str = ""
    query: str | None = None
    box: list[float] | None = None
    goal_odom: list[float] | None = None
    mu: float | None = None
    distance_to_goal_m: float | None = None
    driven_m: float = 0.0
    plans: int = 0
    latencies_s: dict = field(default_factory=dict)
    ages_s: dict = field(default_factory=dict)
    command: dict | None = None

    def to_dict(self) -> dict:
        def r(x, n=4):
            return None if x is None else round(float(x), n)

        return {
            "stamp_s": self.stamp_s, "phase": self.phase, "reason": self.reason, "message": self.message,
            "query": self.query, "box": self.box,
            "goal_odom": None if self.goal_odom is None else [round(float(v), 3) for v in self.goal_odom],
            "mu": r(self.mu), "distance_to_goal_m": r(self.distance_to_goal_m, 3), "driven_m": round(self.driven_m, 3),
            "plans": self.plans, "latencies_s": {k: r(v, 5) for k, v in self.latencies_s.items()},
            "ages_s": {k: r(v, 3) for k, v in self.ages_s.items()}, "command": self.command,
        }


#: Event kinds a runtime emits, in the order they can appear within one tick.
EVENT_KINDS = ("grounding", "path", "command", "status")


@dataclass
class RuntimeEvent:
    """One thing the runtime produced. ``kind`` is one of :data:`EVENT_KINDS`; ``data`` is a
    :class:`GroundingResult`, :class:`PlannedPath`, :class:`VelocityCommand` or :class:`StatusRecord`
    (each has ``to_dict()`` for JSON)."""

    kind: str
    stamp_s: float
    data: object

    def to_dict(self) -> dict:
        return {"kind": self.kind, "stamp_s": self.stamp_s, "data": self.data.to_dict()}
