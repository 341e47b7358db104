"""What one closed-loop episode is made of: its rules (:class:`EpisodeConfig`), what a planner is told
(:class:`PlannerState`), its outcome (:class:`EpisodeResult`) and its camera (:class:`ObservationSource`).

They sit below both loops' modules, :mod:`dearllava.eval.stepper` (the episode as a state machine)
and :mod:`dearllava.eval.episode` (:func:`~dearllava.eval.episode.run_episode`, which re-exports them,
so ``from dearllava.eval.episode import EpisodeConfig`` keeps working). World frame, metres, seconds.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from dearllava.control.follower import PurePursuitConfig
from dearllava.errors import ConfigError
from dearllava.sim.robot import RobotConfig, RobotState

END_REASONS = ("success", "collision", "fear_stop", "invalid_plan", "planner_error", "timeout")


@dataclass
class EpisodeConfig:
    """Episode rules (metres, seconds).

    Attributes:
        replan_distance: re-plan after this distance travelled (paper: 0.15 m).
        replan_interval_s: also re-plan after this long without reaching ``replan_distance``
            (e.g. while turning in place).
        success_radius: success when the base origin is within this distance of the goal (xy), 0.8 m.
        fear_threshold: stop when the planner's collision probability mu exceeds it (paper: 0.5).
        dt: integration / collision-check step (s); 0.05 s = 5 cm at 1 m/s.
        time_limit_s: time budget; None: ``time_base_s + time_per_metre_s * p`` (p = shortest path).
        time_base_s, time_per_metre_s: see ``time_limit_s``.
        max_plans: planner-call budget.
        camera_height, camera_tilt: camera mount (m, rad; tilt > 0 looks down) for rendering.
        image_scale: render at this fraction of iPlanner's 640x360 camera (same field of view, scaled
            intrinsics); use the scale the planner's training data was collected at (e.g. 0.5).
        record_plans_every: keep every k-th planned trajectory (world frame) for plots.
        follower: pure-pursuit settings.
    """

    replan_distance: float = 0.15
    replan_interval_s: float = 1.0
    success_radius: float = 0.8
    fear_threshold: float = 0.5
    dt: float = 0.05
    time_limit_s: float | None = None
    time_base_s: float = 30.0
    time_per_metre_s: float = 3.0
    max_plans: int = 5000
    camera_height: float = 0.5
    camera_tilt: float = 0.0
    image_scale: float = 1.0
    record_plans_every: int = 3
    follower: PurePursuitConfig = field(default_factory=PurePursuitConfig)

    def __post_init__(self) -> None:
        if isinstance(self.follower, dict):
            self.follower = PurePursuitConfig(**self.follower)
        for name in ("replan_distance", "success_radius", "dt", "replan_interval_s", "image_scale"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"EpisodeConfig.{name} must be positive, got {v!r}")

        if not (0.0 <= self.fear_threshold <= 1.0):
            raise ConfigError(f"EpisodeConfig.fear_threshold must be in [0, 1], got {self.fear_threshold!r}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class PlannerState:
    """Privileged simulator information passed to planners as ``state=`` (the oracle uses it).

    Attributes:
        pose: robot pose (world frame).
        goal_world: goal ``[3]`` (world frame, m).
        time_s: episode time (s).
        env: the :class:`~dearllava.eval.evalworld.EvalWorld`.
        robot: the robot config.
        seed: the episode's seed (for stochastic planners).
    """

    pose: RobotState
    goal_world: np.ndarray
    time_s: float
    env: object
    robot: RobotConfig
    seed: int = 0


@dataclass
class EpisodeResult:
    """Outcome of one episode (world frame, metres, seconds).

    ``driven_path [N, 2]`` is the base origin every step; ``plans`` the recorded planned trajectories
    ``[M, 2]`` in the world frame; ``latencies_s`` the planner wall time per call; ``goal_world`` the
    goal ``[3]`` the episode followed at its end (the given goal, or where a ``moves_goal`` planner's
    re-grounding moved it; not part of :meth:`to_dict`, whose records stay as they were).
    """

    success: bool
    reason: str
    message: str
    shortest_m: float
    driven_m: float
    spl: float
    time_s: float
    num_plans: int
    latencies_s: list[float]
    fear_max: float
    driven_path: np.ndarray
    plans: list[np.ndarray]
    final_pose: tuple[float, float, float]
    frames: list = field(default_factory=list)
    goal_world: np.ndarray | None = None

    def to_dict(self, decimals: int = 3) -> dict:
        """JSON-ready dict (paths rounded to ``decimals``)."""
        lat = self.latencies_s
        return {
            "success": bool(self.success),
            "reason": self.reason,
            "message": self.message,
            "spl": float(self.spl),
            "shortest_m": float(self.shortest_m),
            "driven_m": float(self.driven_m),
            "path_ratio": float(self.driven_m / self.shortest_m) if self.shortest_m > 0 else float("nan"),
            "collision": self.reason == "collision",
            "fear_stop": self.reason == "fear_stop",
            "time_s": float(self.time_s),
            "num_plans": int(self.num_plans),
            "latency_mean_s": float(np.mean(lat)) if lat else 0.0,
            "latency_max_s": float(np.max(lat)) if lat else 0.0,
            "fear_max": float(self.fear_max),
            "final_pose": [round(float(v), 4) for v in self.final_pose],
            "driven_path": _decimate(self.driven_path, 0.05).round(decimals).tolist(),
            "plans": [np.asarray(p).round(decimals).tolist() for p in self.plans],
        }


def _decimate(path: np.ndarray, min_step: float) -> np.ndarray:
    """Keep points at least ``min_step`` apart (first and last kept)."""
    if len(path) < 3:
        return np.asarray(path)
    keep = [0]
    last = path[0]
    for i in range(1, len(path) - 1):
        if np.hypot(*(path[i] - last)) >= min_step:
            keep.append(i)
            last = path[i]
    keep.append(len(path) - 1)
    return np.asarray(path)[keep]


class ObservationSource:
    """Renders camera frames for planners that need them (built lazily: rendering is optional).

    ``camera``: :class:`dearllava.geometry.camera.PinholeCamera` (default iPlanner's 640x360), mounted
    at ``config.camera_height`` / ``config.camera_tilt``.
    """

    def __init__(self, env, config: EpisodeConfig, camera=None) -> None:
        from dearllava.geometry.camera import IPLANNER_SIM_CAMERA
        from dearllava.geometry.frames import camera_mount
        from dearllava.sim.camera import Renderer

        if camera is None:
            camera = IPLANNER_SIM_CAMERA
            if config.image_scale != 1.0:
                camera = camera.resized(max(round(camera.width * config.image_scale), 1),
                                        max(round(camera.height * config.image_scale), 1))
        self.camera = camera
        self.renderer = Renderer(env.world, self.camera, camera_mount(config.camera_height, config.camera_tilt))

    def render(self, pose: RobotState, time_s: float):
        """``Frame`` (depth m, rgb uint8, ...) seen from ``pose`` (world) at ``time_s``."""
        return self.renderer.render(pose.matrix(), time_s)
