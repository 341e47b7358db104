"""Planners by name for evaluation: ``oracle``, ``straight``, ``lossopt[:KEY=VALUE,...]``, ``iplanner:CKPT``,
``vlm:CKPT``.

All return :class:`dearllava.planning.Plan` in the **base frame of the robot at planning time**
(metres). A planner's ``needs_observations`` attribute (default True when absent) tells the episode
loop whether to render depth/RGB before calling it; the oracle and the straight-line planner work
from ``goal`` and the privileged ``state`` (:class:`dearllava.eval.episode.PlannerState`) only, so
evaluating them never ray-casts.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from dearllava.errors import ConfigError, UnreachableGoalError, echo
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


class LossOptPlanner:
    """Privileged reference: the imperative loss's own optimum, re-solved at every plan call.

    The learned planners are trained to minimise :func:`dearllava.losses.imperative_loss` on the
    training cost maps; this planner minimises that loss directly
    (:func:`dearllava.losses.optimum.optimise_keypoints`) on the **world's true cost map**, so it
    shows what a planner that had perfectly learned the loss would do (including where the loss
    itself, e.g. its weights, leads it into walls). Each call: odometry from ``state.pose``, the
    goal in the current base frame, starts = straight line, lateral detours and (``warm_start``)
    the previous plan's keypoints moved into the current base frame; it returns the best keypoints,
    their spline trajectory (base frame, metres) and the fear label of that trajectory as ``fear``
    (so the episode's fear stop fires where the loss's own label says "collision ahead").

    The cost map is built once per evaluation world (cached by ``id(env)``):

    * ``costmap="training"`` (default): exactly the map ``dearllava collect`` writes for the world's
      training data, ``costmap_from_occupancy`` on the world's occupancy in the collector's
      :class:`~dearllava.costmap.CostMapConfig` height band and padding
      (``env.world.costmap(CollectConfig().costmap)``);
    * ``costmap="eval"``: ``costmap_from_occupancy`` with the same ``CostMapConfig`` on the
      EvalWorld's own occupancy grid (the collision checker's, height band 0.1-1.5 m: also the low
      obstacles the training maps leave out).

    Args:
        loss: loss weights (default :class:`~dearllava.losses.ImperativeLossConfig`, the training loss).
        solver: optimiser settings (default :class:`~dearllava.losses.optimum.LossOptConfig`).
        costmap: ``"training"`` or ``"eval"`` (see above).
        fear: ``"label"`` (report the optimum's fear label as mu) or ``"off"`` (always mu = 0: never
            fear-stops, to see where the trajectory alone leads).
        warm_start: add the previous plan (same goal) as an extra start.

    Spec (``make_planner``): ``lossopt`` or ``lossopt:KEY=VALUE,KEY=VALUE`` where a KEY is a field of
    ``ImperativeLossConfig`` (``alpha``, ``beta``, ``gamma``, ``fear_weight``, ...), of
    ``LossOptConfig`` (``iterations``, ``lr``, ``lateral_offsets`` as ``1/2.5``, ...) or one of
    ``costmap``, ``fear``, ``warm_start``; e.g. ``lossopt:gamma=0.5,iterations=50``. Booleans are
    ``true/false/1/0``.
    """

    needs_observations = False
    OPTIONS = ("costmap", "fear", "warm_start")

    def __init__(self, loss=None, solver=None, costmap: str = "training", fear: str = "label",
                 warm_start: bool = True, name: str = "lossopt") -> None:
        from dearllava.losses import ImperativeLossConfig
        from dearllava.losses.optimum import LossOptConfig

        if costmap not in ("training", "eval"):
            raise ConfigError(f"lossopt: costmap must be 'training' or 'eval', got {echo(costmap)}")
        if fear not in ("label", "off"):
            raise ConfigError(f"lossopt: fear must be 'label' or 'off', got {echo(fear)}")
        self.name = name
        self.loss = loss or ImperativeLossConfig()
        self.solver = solver or LossOptConfig()
        self.costmap = costmap
        self.fear = fear
        self.warm_start = bool(warm_start)
        self._banks: dict[int, tuple[object, object]] = {}
        self.last_result = None
        self.reset()

    @classmethod
    def from_options(cls, text: str, name: str | None = None) -> LossOptPlanner:
        """Planner from ``"KEY=VALUE,KEY=VALUE"`` (see the class docstring); ConfigError on unknown keys."""
        from dearllava.losses import ImperativeLossConfig
        from dearllava.losses.optimum import LossOptConfig

        groups = {"loss": {}, "solver": {}, "planner": {}}
        loss_fields = {f.name: f for f in dataclasses.fields(ImperativeLossConfig)}
        solver_fields = {f.name: f for f in dataclasses.fields(LossOptConfig)}
        for key, value in option_items(text, "lossopt"):
            if key in loss_fields:
                groups["loss"][key] = _parse_option(key, value, getattr(ImperativeLossConfig(), key))
            elif key in solver_fields:
                groups["solver"][key] = _parse_option(key, value, getattr(LossOptConfig(), key))
            elif key in cls.OPTIONS:
                default = {"costmap": "training", "fear": "label", "warm_start": True}[key]
                groups["planner"][key] = _parse_option(key, value, default)
            else:
                known = sorted(loss_fields) + sorted(solver_fields) + list(cls.OPTIONS)
                raise ConfigError(f"lossopt: unknown option {echo(key)}; known: {', '.join(known)}")
        try:
            loss = ImperativeLossConfig(**groups["loss"])
            solver = LossOptConfig(**groups["solver"])
        except TypeError as exc:
            raise ConfigError(f"lossopt options {echo(text)}: {exc}") from None
        return cls(loss, solver, name=name or ("lossopt:" + text if text else "lossopt"), **groups["planner"])

    def reset(self) -> None:
        """Forget the previous plan (called at every episode start); cost maps stay cached."""
        self._prev_world = None  # previous keypoints [K, 3], world frame
        self._prev_goal = None

    def bank(self, env):
        """The :class:`~dearllava.costmap.CostMapBank` of ``env``'s world (built on first use, cached)."""
        key = id(env)
        hit = self._banks.get(key)
        if hit is not None and hit[0] is env:
            return hit[1]
        from dearllava.costmap import CostMapBank, costmap_from_occupancy
        from dearllava.sim.collect import CollectConfig

        config = CollectConfig().costmap
        if self.costmap == "training":
            cm = env.world.costmap(config)
        else:
            grid = env.grid
            cm = costmap_from_occupancy(grid.occupied, tuple(grid.origin), grid.resolution, config)
        bank = CostMapBank([cm])
        if len(self._banks) >= 8:
            self._banks.pop(next(iter(self._banks)))
        self._banks[key] = (env, bank)  # keeps env alive, so its id cannot be reused
        return bank

    def plan(self, depth, goal, state=None, **kwargs) -> Plan:
        """Loss-optimal keypoints to ``goal [3]`` (base frame of ``state.pose``, metres)."""
        import torch

        from dearllava.geometry.frames import matrix_to_pose7
        from dearllava.losses.optimum import optimise_keypoints

        if state is None or getattr(state, "env", None) is None:
            raise ConfigError("lossopt planner needs the simulator state (state=PlannerState) for the true cost map")
        bank = self.bank(state.env)
        pose = state.pose
        g = np.asarray(goal, dtype=np.float64).reshape(-1)
        if g.shape[0] == 2:
            g = np.append(g, 0.0)
        goal_t = torch.tensor(g[:3], dtype=torch.float64)[None]
        odom = torch.tensor(matrix_to_pose7(pose.matrix()), dtype=torch.float64)[None]
        goal_world = np.asarray(state.goal_world, dtype=np.float64).reshape(-1)[:2]
        extra = None
        same_goal = self._prev_goal is not None and np.allclose(self._prev_goal, goal_world, atol=1e-6)
        if self.warm_start and same_goal and self._prev_world is not None:
            extra = torch.tensor(pose.to_base(self._prev_world), dtype=torch.float64)[None]
        result = optimise_keypoints(goal_t, odom, bank, 0, self.loss, self.solver, extra_starts=extra)
        self.last_result = result
        kp = result.keypoints[0].double().numpy()
        self._prev_world, self._prev_goal = pose.to_world(kp), goal_world.copy()
        fear = result.fear.double().numpy() if self.fear == "label" else np.zeros(1)
        return Plan(kp[None], result.trajectory.double().numpy(), fear)


def option_items(text: str, what: str) -> list[tuple[str, str]]:
    """``"KEY=VALUE,KEY=VALUE"`` -> ``[(KEY, VALUE), ...]`` (stripped; empty items skipped); a ConfigError
    naming ``what`` for an item that is not KEY=VALUE."""
    items = []
    for item in (p.strip() for p in text.split(",")):
        if not item:
            continue
        key, eq, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not eq or not key or not value:
            raise ConfigError(f"{what} option {echo(item)}: expected KEY=VALUE")
        items.append((key, value))
    return items


def _parse_option(key: str, value: str, default):
    """``value`` converted to the type of ``default`` (bool, int, float, str, tuple of floats)."""
    try:
        if isinstance(default, bool):
            low = value.lower()
            if low not in ("true", "false", "1", "0", "yes", "no", "on", "off"):
                raise ValueError(value)
            return low in ("true", "1", "yes", "on")
        if isinstance(default, int):
            return int(value)
        if isinstance(default, float):
            return float(value)
        if isinstance(default, tuple):
            return tuple(float(v) for v in value.split("/") if v.strip())
        return value
    except ValueError:
        raise ConfigError(f"lossopt option {echo(key + '=' + str(value))}: expected {type(default).__name__}") from None


BUILTIN_PLANNERS: dict[str, Callable[[], object]] = {
    "oracle": OraclePlanner,
    "straight": StraightPlanner,
    "lossopt": LossOptPlanner,
}


REFINE_PREFIX = "refine"
MIRROR_PREFIX = "mirror"
WRAPPER_PREFIXES = (REFINE_PREFIX, MIRROR_PREFIX)


def split_wrapper_spec(spec: str) -> tuple[str, str, str] | None:
    """``"refine:INNER"`` -> ``("refine", "", INNER)``, ``"mirror[KEY=VALUE,...]:INNER"`` -> ``("mirror",
    "KEY=VALUE,...", INNER)``: a planner wrapped by a test-time wrapper; None for a spec that is not
    one. ConfigError for a malformed one."""
    for prefix in WRAPPER_PREFIXES:
        if spec.startswith(prefix) and spec[len(prefix):len(prefix) + 1] in (":", "["):
            break
    else:
        return None
    rest = spec[len(prefix):]
    options = ""
    if rest.startswith("["):
        close = rest.find("]")
        if close < 0:
            raise ConfigError(f"planner {echo(spec)}: '[' without ']' (expected {prefix}[KEY=VALUE,...]:INNER)")
        options, rest = rest[1:close], rest[close + 1:]
    if not rest.startswith(":") or not rest[1:]:
        raise ConfigError(f"planner {echo(spec)}: expected {prefix}:INNER or {prefix}[KEY=VALUE,...]:INNER")
    return prefix, options, rest[1:]


def unwrapped_spec(spec: str) -> str:
    """The planner inside every test-time wrapper of ``spec`` (``refine:mirror:vlm:DIR`` -> ``vlm:DIR``)."""
    while (wrapped := split_wrapper_spec(spec)) is not None:
        spec = wrapped[2]
    return spec


def mirror_config(text: str):
    """:class:`~dearllava.refine.mirror.MirrorPlanConfig` from ``"KEY=VALUE,..."`` (``agree_m``)."""
    from dearllava.refine.mirror import MirrorPlanConfig

    values = {}
    for key, value in option_items(text, "mirror"):
        if key != "agree_m":
            raise ConfigError(f"mirror: unknown option {echo(key)}; known: agree_m")
        values[key] = _parse_option(key, value, MirrorPlanConfig.agree_m)
    return MirrorPlanConfig(**values)


def projection_config(text: str):
    """:class:`~dearllava.models.grounding.projection.ProjectionConfig` from ``RULE`` or ``RULE[KEY=VALUE,...]``,
    a KEY being a field of ``ProjectionConfig`` (``depth_mode[mode_line_share=0.25,mode_fallback=widest]``)."""
    from dearllava.models.grounding.projection import PROJECTION_RULES, ProjectionConfig

    rule, bracket, rest = text.strip().partition("[")
    rule = rule.strip()
    if rule not in PROJECTION_RULES:
        raise ConfigError(f"unknown projection rule {echo(rule)} (have {', '.join(PROJECTION_RULES)})")
    values = {}
    if bracket:
        if not rest.endswith("]"):
            raise ConfigError(f"projection {echo(text)}: expected RULE[KEY=VALUE,...]")
        defaults = {f.name: f.default for f in dataclasses.fields(ProjectionConfig) if f.name != "rule"}
        for key, value in option_items(rest[:-1], "projection"):
            if key not in defaults:
                raise ConfigError(f"projection: unknown option {echo(key)}; known: {', '.join(defaults)}")
            values[key] = _parse_option(key, value, defaults[key])
    return ProjectionConfig(rule=rule, **values)


def refine_config(text: str):
    """:class:`~dearllava.refine.RefineConfig` from ``"KEY=VALUE,..."`` (the loss defaults to the
    shipped adapter's training loss, gamma 0.5; pass another checkpoint's weights as options): a KEY is a field of
    ``RefineConfig`` (``fear``, ``camera_height_m``, ``camera_tilt_rad``), of ``DepthCostMapConfig``
    (``resolution``, ``surface_thickness_m``, ...), the local map's ``robot_radius``, ``safety_margin``,
    ``smoothing_sigma`` and obstacle band (``CostMapConfig``), of ``LossOptConfig`` (``iterations``,
    ``lateral_offsets`` as ``1/2.5``, ...) or of ``ImperativeLossConfig`` (``alpha``, ``gamma``, ...).
    A KEY given twice takes its last value."""
    from dearllava.refine import RefineConfig

    base = RefineConfig()
    parts = {"top": (base, {}), "depth_map": (base.depth_map, {}), "solver": (base.solver, {}),
             "loss": (base.loss, {}), "costmap": (base.depth_map.costmap, {})}
    owners = {}
    for part, (obj, _) in parts.items():
        for f in dataclasses.fields(obj):
            if part == "top" and f.name in ("depth_map", "loss", "solver"):
                continue
            if part == "depth_map" and f.name == "costmap":
                continue
            if part == "costmap" and f.name not in ("robot_radius", "safety_margin", "smoothing_sigma",
                                                    "obstacle_z_min", "obstacle_z_max"):
                continue  # the local map's own resolution and extent are depth_map's
            owners.setdefault(f.name, part)
    for key, value in option_items(text, "refine"):
        if key not in owners:
            raise ConfigError(f"refine: unknown option {echo(key)}; known: {', '.join(sorted(owners))}")
        obj, values = parts[owners[key]]
        values[key] = _parse_option(key, value, getattr(obj, key))
    try:
        return RefineConfig(
            depth_map=dataclasses.replace(base.depth_map, **parts["depth_map"][1],
                                          costmap=dataclasses.replace(base.depth_map.costmap, **parts["costmap"][1])),
            loss=dataclasses.replace(base.loss, **parts["loss"][1]),
            solver=dataclasses.replace(base.solver, **parts["solver"][1]),
            **parts["top"][1],
        )
    except TypeError as exc:
        raise ConfigError(f"refine options {echo(text)}: {exc}") from None


def make_planner(spec: str, device: str = "cpu"):
    """Planner for a command-line spec: ``oracle``, ``straight``, ``lossopt`` (options as
    ``lossopt:KEY=VALUE,...``, see :class:`LossOptPlanner`), a checkpoint ``iplanner:DIR``,
    ``vlm:DIR`` (loaded through :func:`dearllava.models.registry.load_planner`, imported lazily), or
    any of them refined on its depth image's cost map, ``refine:INNER`` / ``refine[KEY=VALUE,...]:INNER``
    (:class:`dearllava.refine.DepthRefinedPlanner`, options: :func:`refine_config`), or a checkpoint
    planner asked on its view and the view's mirror image, ``mirror:INNER`` / ``mirror[agree_m=M]:INNER``
    (:class:`dearllava.refine.mirror.MirroredPlanner`, options: :func:`mirror_config`)."""
    wrapped = split_wrapper_spec(spec)
    if wrapped is not None:
        kind, options, inner = wrapped
        if kind == MIRROR_PREFIX:
            from dearllava.refine.mirror import MirroredPlanner

            config = mirror_config(options)
            return MirroredPlanner(make_planner(inner, device), config, name=spec)
        from dearllava.refine import DepthRefinedPlanner

        config = refine_config(options)
        return DepthRefinedPlanner(make_planner(inner, device), config, name=spec)
    if spec in BUILTIN_PLANNERS:
        return BUILTIN_PLANNERS[spec]()
    head, sep, options = spec.partition(":")
    if sep and head in BUILTIN_PLANNERS:
        factory = BUILTIN_PLANNERS[head]
        if not hasattr(factory, "from_options"):
            raise ConfigError(f"planner {echo(head)} takes no options (got {echo(spec)})")
        return factory.from_options(options, name=spec)
    if ":" not in spec and not spec:
        raise ConfigError("empty planner spec")
    try:
        from dearllava.models.registry import load_planner
    except ImportError as exc:  # models package not available
        raise ConfigError(f"planner {spec!r}: checkpoint planners need dearllava.models ({exc})") from None
    return load_planner(spec, device)


def planner_fingerprint(spec: str) -> str | None:
    """SHA-256 of a checkpoint planner's folder (every file: weights and config), the identity an
    evaluation resumes on (:mod:`dearllava.eval.runner`); None for built-in planners, whose spec
    string is the whole identity (a refinement: its inner planner's). Raises CheckpointError for a
    spec naming no checkpoint."""
    wrapped = split_wrapper_spec(spec)
    if wrapped is not None:
        return planner_fingerprint(wrapped[2])
    head = spec.partition(":")[0]
    if spec in BUILTIN_PLANNERS or head in BUILTIN_PLANNERS or not spec:
        return None
    from dearllava.models.registry import parse_spec
    from dearllava.safeio import folder_digest

    _, directory = parse_spec(spec)
    return folder_digest(directory)
