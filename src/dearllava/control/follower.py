"""Pure-pursuit path follower with a speed profile (shared by the simulator's episodes and the robot runtime).

Frames and units
----------------
* :meth:`PurePursuit.set_trajectory` takes a planned trajectory ``[M, 2|3]`` in the **base frame of
  the robot at planning time** (metres; the planner's output) and that pose (world frame); the
  follower keeps the path in the world frame, so it stays valid while the robot moves.
* :meth:`PurePursuit.command` returns ``(v, omega)`` (m/s, rad/s) for a point robot or
  ``(v, steer)`` (m/s, rad) for an Ackermann base (:class:`~dearllava.control.vehicle.HunterSEConfig`).

Speed profile: ``v = min(max_speed, sqrt(max_lateral_accel / |kappa|), v_end)`` where ``kappa`` is the
largest curvature among the pursuit arc and the path's own curvature within ``curvature_horizon``
ahead, and ``v_end`` ramps linearly from ``max_speed`` down to ``min_speed`` over the last
``slowdown_distance`` metres before the path end or the goal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dearllava.control.vehicle import (
    HunterSEConfig,
    PointRobotConfig,
    RobotConfig,
    RobotState,
    ackermann_steer_for_curvature,
)
from dearllava.errors import ConfigError


@dataclass
class PurePursuitConfig:
    """Follower settings (metres, seconds, radians).

    Attributes:
        lookahead: minimum lookahead distance (m).
        lookahead_time: the lookahead grows by ``speed * lookahead_time`` (s).
        max_speed: speed cap (m/s); the robot's own limit also applies.
        min_speed: speed floor while driving (m/s), near the end of the path.
        max_lateral_accel: lateral acceleration limit ``v^2 * kappa`` (m/s^2).
        curvature_horizon: how far ahead along the path (m) curvature slows the robot.
        slowdown_distance: linear slow-down over the last metres before the path end / goal.
        end_tolerance: the path counts as finished within this distance (m) of its end.
        turn_in_place_angle: a point robot rotates in place when the pursuit point is more than this
            angle (rad) off its heading.
        yaw_gain: proportional turn rate (1/s) while rotating in place.
        reverse_speed: an Ackermann robot whose pursuit point is behind it or needs more curvature
            than its steering allows backs up at this speed (m/s) with opposite lock (a multi-point
            turn) until the point is reachable; 0 disables reversing.
        reverse_on: what starts a multi-point turn: ``"behind_or_sharp"`` (the pursuit point is behind the
            robot or needs more curvature than its steering allows) or ``"behind"`` (only a point behind it).
    """

    lookahead: float = 0.5
    lookahead_time: float = 0.3
    max_speed: float = 1.0
    min_speed: float = 0.15
    max_lateral_accel: float = 0.8
    curvature_horizon: float = 1.0
    slowdown_distance: float = 0.6
    end_tolerance: float = 0.05
    turn_in_place_angle: float = 0.35
    yaw_gain: float = 2.5
    reverse_speed: float = 0.0
    reverse_on: str = "behind_or_sharp"

    def __post_init__(self) -> None:
        for name in ("lookahead", "max_speed", "min_speed", "max_lateral_accel", "end_tolerance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"PurePursuitConfig.{name} must be positive, got {value!r}")
        if self.reverse_on not in ("behind_or_sharp", "behind"):
            raise ConfigError(f"PurePursuitConfig.reverse_on must be 'behind_or_sharp' or 'behind', got {self.reverse_on!r}")
        if not (math.isfinite(self.reverse_speed) and self.reverse_speed >= 0):
            raise ConfigError(f"PurePursuitConfig.reverse_speed must be >= 0 (m/s; 0: never), got {self.reverse_speed!r}")


class PurePursuit:
    """Turns a planned trajectory into velocity commands for one robot (see module doc)."""

    def __init__(self, robot: RobotConfig, config: PurePursuitConfig | None = None) -> None:
        self.robot = robot
        self.config = config or PurePursuitConfig()
        self.path = np.zeros((0, 2))
        self._s = np.zeros(0)
        self._progress = 0.0
        self._reversing = False

    # ------------------------------------------------------------------ path
    def set_trajectory(self, trajectory_base: np.ndarray, pose_at_plan: RobotState) -> None:
        """Follow ``trajectory_base [M, 2|3]`` (base frame at ``pose_at_plan``, metres) from now on.

        The robot's position at planning time (the base origin) is prepended when the trajectory does
        not start there, as the planners' splines start at the origin.
        """
        traj = np.asarray(trajectory_base, dtype=np.float64).reshape(-1, np.shape(trajectory_base)[-1])[:, :2]
        if traj.shape[0] == 0 or np.hypot(*traj[0]) > 1e-6:
            traj = np.vstack([np.zeros((1, 2)), traj])
        self.set_path_world(pose_at_plan.to_world(traj))

    def set_path_world(self, path_world: np.ndarray) -> None:
        """Follow a world-frame polyline ``[M, 2]`` (metres); repeated points are dropped."""
        p = np.asarray(path_world, dtype=np.float64)[:, :2]
        if p.shape[0] > 1:
            keep = np.ones(p.shape[0], dtype=bool)
            keep[1:] = np.hypot(*np.diff(p, axis=0).T) > 1e-9
            p = p[keep]
        self.path = p
        seg = np.hypot(*np.diff(p, axis=0).T) if p.shape[0] > 1 else np.zeros(0)
        self._s = np.concatenate([[0.0], np.cumsum(seg)])
        self._progress = 0.0

    @property
    def length(self) -> float:
        """Arc length (m) of the current path."""
        return float(self._s[-1]) if self._s.size else 0.0

    def remaining(self) -> float:
        """Arc length (m) from the last projected robot position to the path end."""
        return max(self.length - self._progress, 0.0)

    @property
    def finished(self) -> bool:
        """True when there is no path or the robot reached its end (within ``end_tolerance``)."""
        return self.path.shape[0] < 2 or self.remaining() <= self.config.end_tolerance

    def _project(self, xy: np.ndarray) -> float:
        """Arc length of the closest path point at or after the current progress (monotone)."""
        p, s = self.path, self._s
        a, b = p[:-1], p[1:]
        d = b - a
        L2 = np.maximum((d * d).sum(1), 1e-12)
        t = np.clip(((xy - a) * d).sum(1) / L2, 0.0, 1.0)
        q = a + t[:, None] * d
        dist = np.hypot(*(q - xy).T)
        s_q = s[:-1] + t * np.sqrt(L2)
        # only look forward, and not further than a few metres (avoids jumping across loops)
        ok = (s_q >= self._progress - 1e-9) & (s_q <= self._progress + 3.0)
        if not ok.any():
            return self._progress
        dist = np.where(ok, dist, np.inf)
        k = int(np.argmin(dist))
        return float(s_q[k])

    def _point_at(self, s_query: float) -> np.ndarray:
        s = min(max(s_query, 0.0), self.length)
        return np.array([np.interp(s, self._s, self.path[:, 0]), np.interp(s, self._s, self.path[:, 1])])

    def _path_curvature(self, s0: float, horizon: float) -> float:
        """Largest discrete curvature (1/m) of the path between arc lengths ``s0`` and ``s0 + horizon``."""
        if self.path.shape[0] < 3 or horizon <= 0:
            return 0.0
        idx = np.nonzero((self._s[1:-1] >= s0) & (self._s[1:-1] <= s0 + horizon))[0] + 1
        if idx.size == 0:
            return 0.0
        a, b, c = self.path[idx - 1], self.path[idx], self.path[idx + 1]
        ab, bc = b - a, c - b
        cross = ab[:, 0] * bc[:, 1] - ab[:, 1] * bc[:, 0]
        dot = (ab * bc).sum(1)
        turn = np.abs(np.arctan2(cross, dot))
        ds = 0.5 * (np.hypot(*ab.T) + np.hypot(*bc.T))
        # turning angle over a very short segment is noise of the spline sampling; smooth over >= 5 cm
        return float((turn / np.maximum(ds, 0.05)).max())

    # --------------------------------------------------------------- command
    def command(self, state: RobotState, goal_xy: np.ndarray | None = None) -> tuple[float, float]:
        """Command for the robot at ``state`` (world): ``(v, omega)`` for a point robot, ``(v, steer)``
        for Ackermann. Zero speed when the path is finished. ``goal_xy`` (world, metres) adds the
        slow-down near the goal."""
        cfg = self.config
        if self.path.shape[0] < 2:
            return (0.0, 0.0)
        xy = np.array([state.x, state.y])
        self._progress = self._project(xy)
        remaining = self.remaining()
        if remaining <= cfg.end_tolerance:
            return (0.0, 0.0)
        v_cap = min(cfg.max_speed, self.robot.max_speed)
        lookahead = cfg.lookahead + cfg.lookahead_time * v_cap
        target = self._point_at(self._progress + lookahead)
        local = state.to_base(target[None])[0]
        lx, ly = float(local[0]), float(local[1])
        ld2 = max(lx * lx + ly * ly, 1e-9)
        kappa = 2.0 * ly / ld2
        alpha = math.atan2(ly, lx)

        # speed profile
        k_max = max(abs(kappa), self._path_curvature(self._progress, cfg.curvature_horizon))
        v = v_cap
        if k_max > 1e-6:
            v = min(v, math.sqrt(cfg.max_lateral_accel / k_max))
        end_dist = remaining
        if goal_xy is not None:
            end_dist = min(end_dist, float(np.hypot(*(np.asarray(goal_xy)[:2] - xy))))
        if end_dist < cfg.slowdown_distance:
            v = min(v, max(cfg.min_speed, v_cap * end_dist / cfg.slowdown_distance))
        v = max(v, min(cfg.min_speed, v_cap))

        if isinstance(self.robot, PointRobotConfig):
            if abs(alpha) > cfg.turn_in_place_angle:
                w = max(-self.robot.max_yaw_rate, min(self.robot.max_yaw_rate, cfg.yaw_gain * alpha))
                return (0.0, w)
            w = v * kappa
            if abs(w) > self.robot.max_yaw_rate:  # keep the arc: slow down instead of under-steering
                v *= self.robot.max_yaw_rate / abs(w)
                w = math.copysign(self.robot.max_yaw_rate, w)
            return (v, w)
        if isinstance(self.robot, HunterSEConfig):
            k_reach = 1.0 / self.robot.min_turning_radius
            side = ly if abs(ly) > 1e-9 else 1.0
            if cfg.reverse_speed > 0:
                sharp = cfg.reverse_on == "behind_or_sharp" and abs(kappa) > 1.05 * k_reach
                if lx <= 0.0 or sharp:
                    self._reversing = True
                elif self._reversing and lx > 0.0 and abs(kappa) < 0.6 * k_reach:
                    self._reversing = False
                if self._reversing:  # back up with opposite lock: the nose swings towards the target
                    return (-min(cfg.reverse_speed, self.robot.max_reverse_speed), -math.copysign(self.robot.max_steer, side))
            if lx <= 0.0:  # target behind and no reversing: full lock towards it
                steer = math.copysign(self.robot.max_steer, side)
            else:
                steer = ackermann_steer_for_curvature(kappa, self.robot.wheelbase)
            steer = max(-self.robot.max_steer, min(self.robot.max_steer, steer))
            return (v, steer)
        raise ConfigError(f"PurePursuit: unsupported robot config {type(self.robot).__name__}")
