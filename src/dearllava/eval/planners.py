"""Planners by name for evaluation: ``oracle``, ``straight``, ``iplanner:CKPT``, ``vlm:CKPT``.

All return :class:`dearllava.planning.Plan` in the **base frame of the robot at planning time**
(metres). A planner's ``needs_observations`` attribute (default True when absent) tells the episode
loop whether to render depth/RGB before calling it; the oracle and the straight-line planner work
from ``goal`` and the privileged ``state`` (:class:`dearllava.eval.episode.PlannerState`) only, so
evaluating them never ray-casts.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from dearllava.errors import ConfigError, UnreachableGoalError
from dearllava.planning import Plan


def _keypoints_along(traj: np.ndarray, k: int) -> np.ndarray:
    """``k`` points evenly spaced in arc length along ``traj [M, 3]`` (excluding the first point)."""
    seg = np.linalg.norm(np.diff(traj[:, :2], axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 1e-9:
        return np.repeat(traj[-1:], k, axis=0)
    q = np.linspace(s[-1] / k, s[-1], k)
    return np.stack([np.interp(q, s, traj[:, d]) for d in range(3)], axis=-1)


def _resample(points: np.ndarray, step: float) -> np.ndarray:
    """Polyline ``[N, D]`` resampled every ``step`` metres of xy arc length (end point kept)."""
    seg = np.linalg.norm(np.diff(points[:, :2], axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 1e-9:
        return points[-1:].copy()
    q = np.append(np.arange(0.0, s[-1], step), s[-1])
    return np.stack([np.interp(q, s, points[:, d]) for d in range(points.shape[1])], axis=-1)


class StraightPlanner:
    """Lower bound: a straight trajectory from the robot to the goal (base frame), fear 0.

    Args:
        num_keypoints: keypoints returned (evenly along the line).
        step: trajectory sampling (m).
    """

    needs_observations = False

    def __init__(self, num_keypoints: int = 5, step: float = 0.1) -> None:
        self.name = "straight"
        self.num_keypoints = num_keypoints
        self.step = step

    def plan(self, depth, goal, **kwargs) -> Plan:
        """Straight line to ``goal [3]`` (base frame, m)."""
        g = np.asarray(goal, dtype=np.float64).reshape(-1)[:3]
        line = np.stack([np.zeros(3), g])
        traj = _resample(line, self.step)
        if traj.shape[0] < 2:
            traj = line
        return Plan(_keypoints_along(traj, self.num_keypoints)[None], traj[None], np.zeros(1))


class OraclePlanner:
    """Privileged planner: follows the geodesic shortest path to the goal (SPL close to 1).

    On the first call of an episode (or when the goal changes) it computes a fast-marching
    travel-time field to the goal on the free space inflated by the footprint's circumscribed radius
    (the robot's geodesic radius if the goal is not reachable so), with speed growing with the
    clearance up to ``margin`` metres beyond it (:meth:`EvalWorld.clearance_field`): the path is
    near-shortest but keeps clear of walls and goes through the middle of doors. It descends that
    field from the robot. Each call returns the next
    ``horizon`` metres of that path in the current base frame; if the robot has drifted more than
    ``replan_deviation`` from the path, the path is re-extracted from the current position.

    Args:
        margin: clearance (m) beyond the inflation radius at which the path runs at full speed.
        horizon: trajectory length returned per call (m).
        num_keypoints: keypoints per plan (evenly along the trajectory).
        step: trajectory sampling (m).
        replan_deviation: distance (m) from the path that triggers re-extraction.
    """

    needs_observations = False

    def __init__(self, margin: float = 0.3, horizon: float = 4.0, num_keypoints: int = 5, step: float = 0.1,
                 replan_deviation: float = 0.3) -> None:
        self.name = "oracle"
        self.margin = margin
        self.horizon = horizon
        self.num_keypoints = num_keypoints
        self.step = step
        self.replan_deviation = replan_deviation
        self.reset()

    def reset(self) -> None:
        """Forget the cached field/path (called by the episode loop at every episode start)."""
        self._key = None
        self._field = None
        self._path = np.zeros((0, 2))
        self._s = np.zeros(0)
        self._progress = 0.0

    def _prepare(self, state) -> None:
        env, robot = state.env, state.robot
        goal = np.asarray(state.goal_world, dtype=np.float64)[:2]
        key = (id(env), round(float(goal[0]), 6), round(float(goal[1]), 6))
        if key == self._key:
            return
        pos = np.array([state.pose.x, state.pose.y])
        field = None
        outer = robot.footprint.circumscribed_radius
        field = None
        for radius in (outer, robot.geodesic_radius):
            try:
                f = env.clearance_field(pos, goal, radius, self.margin)
            except UnreachableGoalError:
                continue
            if math.isfinite(f.distance_at(pos)):
                field = f
                break
        if field is None:
            raise UnreachableGoalError(f"oracle: goal {goal.tolist()} unreachable from {pos.tolist()}")
        self._field, self._key = field, key
        self._set_path(field.path_from(pos))

    def _set_path(self, path: np.ndarray) -> None:
        self._path = _resample(path, self.step)
        seg = np.linalg.norm(np.diff(self._path, axis=0), axis=1)
        self._s = np.concatenate([[0.0], np.cumsum(seg)])
        self._progress = 0.0

    def plan(self, depth, goal, state=None, **kwargs) -> Plan:
        """Next ``horizon`` metres of the geodesic path, base frame of ``state.pose`` (metres)."""
        if state is None:
            raise ConfigError("oracle planner needs the simulator state (state=PlannerState); it cannot run on a real robot")
        self._prepare(state)
        pos = np.array([state.pose.x, state.pose.y])
        # progress: closest path vertex within the next few metres (monotone)
        lo = int(np.searchsorted(self._s, self._progress))
        hi = int(np.searchsorted(self._s, self._progress + 3.0)) + 1
        window = self._path[lo:hi]
        d = np.linalg.norm(window - pos, axis=1)
        k = int(np.argmin(d))
        if d[k] > self.replan_deviation:
            self._set_path(self._field.path_from(pos, snap_radius=1.0))
            lo, k = 0, 0
        self._progress = float(self._s[lo + k])
        end = int(np.searchsorted(self._s, self._progress + self.horizon, side="right"))
        ahead = self._path[lo + k : max(end, lo + k + 2)]
        pts = np.concatenate([pos[None], ahead], axis=0)
        traj_world = np.column_stack([pts, np.full(len(pts), 0.0)])
        traj = state.pose.to_base(traj_world)
        traj[0] = 0.0
        traj = _resample(traj, self.step)
        if traj.shape[0] < 2:
            traj = np.vstack([np.zeros(3), traj])
        return Plan(_keypoints_along(traj, self.num_keypoints)[None], traj[None], np.zeros(1))


BUILTIN_PLANNERS: dict[str, Callable[[], object]] = {
    "oracle": OraclePlanner,
    "straight": StraightPlanner,
}


def make_planner(spec: str, device: str = "cpu"):
    """Planner for a command-line spec: ``oracle``, ``straight``, or a checkpoint ``iplanner:DIR``,
    ``vlm:DIR`` (loaded through :func:`dearllava.models.registry.load_planner`, imported lazily)."""
    if spec in BUILTIN_PLANNERS:
        return BUILTIN_PLANNERS[spec]()
    if ":" not in spec and not spec:
        raise ConfigError("empty planner spec")
    try:
        from dearllava.models.registry import load_planner
    except ImportError as exc:  # models package not available
        raise ConfigError(f"planner {spec!r}: checkpoint planners need dearllava.models ({exc})") from None
    return load_planner(spec, device)
