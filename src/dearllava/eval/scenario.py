"""Evaluation scenarios: a world plus episodes (start pose, goal), file format ``dearllava-scenario/1``.

File layout (JSON)::

    {"format": "dearllava-scenario/1",
     "name": "indoor-1000",                    # optional, default: file stem
     "world": "indoor:1000",                   # "<family>:<seed>" or a world folder / mesh (relative to the file)
     "pedestrians": true,                      # optional (default true): false removes walking people
     "episodes": [{"start": [x, y, yaw], "goal": [x, y, z]}, ...]}

Frames and units: ``start`` is the robot pose in the world frame (metres, yaw radians), ``goal`` a
world-frame point (metres). :func:`prepare_scenario` checks every start against the robot footprint
and computes the geodesic shortest path of every episode, rejecting unreachable goals.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dearllava.errors import DataFormatError, UnreachableGoalError, echo
from dearllava.sim.robot import RobotConfig, RobotState

SCENARIO_FORMAT = "dearllava-scenario/1"


@dataclass
class EpisodeSpec:
    """One navigation task. ``start`` world ``(x, y, yaw)`` (m, rad); ``goal`` world ``(x, y, z)`` (m)."""

    start: tuple[float, float, float]
    goal: tuple[float, float, float]

    @property
    def start_state(self) -> RobotState:
        return RobotState(*self.start)

    def to_json(self) -> dict:
        return {"start": [round(float(v), 6) for v in self.start], "goal": [round(float(v), 6) for v in self.goal]}


@dataclass
class Scenario:
    """A world and its episodes.

    Attributes:
        name: scenario name (used as key in results).
        world: world spec, ``"<family>:<seed>"`` or a world folder / mesh path.
        episodes: the tasks.
        source: file it was read from (for error messages), if any.
        world_object: an in-memory :class:`dearllava.sim.world.World` that replaces building ``world``
            (tests, user code); not saved.
        meta: free-form info (sampling parameters of built-in suites).
        pedestrians: keep the world's walking people (dynamic obstacles); False evaluates the static
            world only (the paper's test worlds are static).
        env: an already built :class:`~dearllava.eval.evalworld.EvalWorld` of this world (in memory,
            not saved), reused by :func:`prepare_scenario`.
    """

    name: str
    world: str
    episodes: list[EpisodeSpec]
    source: str | None = None
    world_object: object | None = None
    meta: dict = field(default_factory=dict)
    pedestrians: bool = True
    env: object | None = field(default=None, repr=False)

    def to_json(self) -> dict:
        out = {"format": SCENARIO_FORMAT, "name": self.name, "world": self.world, "pedestrians": self.pedestrians}
        if self.meta:
            out["meta"] = self.meta
        out["episodes"] = [e.to_json() for e in self.episodes]
        return out


def _numbers(value, n: int, where: str, error: type[Exception] = DataFormatError) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise error(f"{where} must be a list of {n} numbers, got {echo(value)}")
    out = []
    for v in value:
        try:
            ok = not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)
        except OverflowError:  # an integer too large for a float
            ok = False
        if not ok:
            raise error(f"{where} must hold {n} finite numbers, got {echo(value)}")
        out.append(float(v))
    return tuple(out)


def start_pose(start, where: str, error: type[Exception] = DataFormatError) -> tuple[float, float, float]:
    """``start`` as three finite floats ``(x, y, yaw)``, else ``error`` naming ``where`` (the first step
    of :func:`check_start`, which needs no world)."""
    if isinstance(start, (tuple, np.ndarray)):
        start = [float(v) if isinstance(v, (np.floating, np.integer)) else v for v in list(start)]
    return _numbers(start, 3, f"{where} [x, y, yaw]", error)


def check_start(env, start, robot: RobotConfig, where: str, error: type[Exception] = DataFormatError
                ) -> tuple[float, float, float]:
    """Check a start pose ``(x, y, yaw)`` (world frame, m / rad) on an :class:`~dearllava.eval.evalworld.EvalWorld`.

    The one check of every start the package accepts (scenario episodes, ``navigate`` / ``demo``
    ``--start``): three finite numbers, the position inside the world's map, and the ``robot``'s
    footprint free of static obstacles and pedestrians at t = 0. Returns the pose as floats.

    Raises:
        ``error`` (:class:`DataFormatError` by default) naming ``where`` and the pose.
    """
    pose = start_pose(start, where, error)
    grid = env.grid
    lo = np.asarray(grid.origin, dtype=np.float64)
    hi = lo + np.asarray(grid.occupied.shape, dtype=np.float64) * float(grid.resolution)
    if not (lo[0] <= pose[0] < hi[0] and lo[1] <= pose[1] < hi[1]):
        raise error(f"{where} {list(pose)} is outside the world (x {lo[0]:.2f}..{hi[0]:.2f} m, "
                    f"y {lo[1]:.2f}..{hi[1]:.2f} m)")
    if env.start_collides(RobotState(*pose), robot):
        raise error(f"{where} {list(pose)} puts the {robot.kind} robot's footprint into an obstacle")
    return pose


def scenario_from_json(data, source: str = "<scenario>") -> Scenario:
    """Validate a parsed scenario dict; errors name ``source`` and the offending entry."""
    if not isinstance(data, dict):
        raise DataFormatError(f"{source}: top level must be a JSON object")
    fmt = data.get("format")
    if fmt != SCENARIO_FORMAT:
        raise DataFormatError(f"{source}: \"format\" must be {SCENARIO_FORMAT!r}, got {echo(fmt)}")
    world = data.get("world")
    if not isinstance(world, str) or not world.strip():
        raise DataFormatError(f"{source}: \"world\" must be '<family>:<seed>' or a world folder path")
    episodes = data.get("episodes")
    if not isinstance(episodes, list) or not episodes:
        raise DataFormatError(f"{source}: \"episodes\" must be a non-empty list")
    specs = []
    for k, ep in enumerate(episodes):
        where = f"{source}: episodes[{k}]"
        if not isinstance(ep, dict):
            raise DataFormatError(f"{where} must be an object with \"start\" and \"goal\"")
        for key in ("start", "goal"):
            if key not in ep:
                raise DataFormatError(f"{where} has no \"{key}\"")
        specs.append(EpisodeSpec(_numbers(ep["start"], 3, f"{where}.start [x, y, yaw]"),
                                 _numbers(ep["goal"], 3, f"{where}.goal [x, y, z]")))
    name = data.get("name")
    if name is not None and not isinstance(name, str):
        raise DataFormatError(f"{source}: \"name\" must be a string")
    meta = data.get("meta", {})
    if not isinstance(meta, dict):
        raise DataFormatError(f"{source}: \"meta\" must be an object")
    pedestrians = data.get("pedestrians", True)
    if not isinstance(pedestrians, bool):
        raise DataFormatError(f"{source}: \"pedestrians\" must be true or false, got {echo(pedestrians)}")
    default_name = Path(source).stem if source and not source.startswith("<") else "scenario"
    return Scenario(name=name or default_name, world=world, episodes=specs, source=source, meta=meta,
                    pedestrians=pedestrians)


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Read and validate a scenario file (structure only; see :func:`prepare_scenario` for geometry).

    Raises:
        FileNotFoundError: no such file.
        DataFormatError: invalid JSON or content, naming the file (and line for JSON syntax errors).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"scenario file {p} does not exist")
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DataFormatError(f"{p}: invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
    except UnicodeDecodeError:
        raise DataFormatError(f"{p}: not a UTF-8 text file") from None
    except RecursionError:
        raise DataFormatError(f"{p}: invalid JSON (nested too deeply)") from None
    return scenario_from_json(data, source=str(p))


def save_scenario(scenario: Scenario, path: str | os.PathLike) -> Path:
    """Write ``scenario`` as ``dearllava-scenario/1`` JSON; returns the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(scenario.to_json(), indent=1) + "\n", encoding="utf-8")
    return p


@dataclass
class PreparedScenario:
    """A scenario with its world maps and the geodesic shortest path p (m) of each episode."""

    scenario: Scenario
    env: object  # dearllava.eval.evalworld.EvalWorld
    shortest: list[float]


def prepare_scenario(scenario: Scenario, robot: RobotConfig, env=None, world_config=None) -> PreparedScenario:
    """Build the world maps, check every start and compute every episode's shortest path.

    ``env`` reuses an already built :class:`~dearllava.eval.evalworld.EvalWorld`.

    Raises:
        UnreachableGoalError: a goal is inside an obstacle or not connected to its start; the message
            names the scenario file and the episode index.
        DataFormatError: a start pose lies outside the world or puts the robot footprint into an
            obstacle (:func:`check_start`).
    """
    from dearllava.eval.evalworld import EvalWorld, open_world

    source = scenario.source or scenario.name
    env = env if env is not None else scenario.env
    if env is None:
        if scenario.world_object is not None:
            world = scenario.world_object
        else:
            base = Path(scenario.source).parent if scenario.source and not scenario.source.startswith("<") else None
            world = open_world(scenario.world, base_dir=base)
        if not scenario.pedestrians:
            world = static_world(world)
        env = EvalWorld(world, spec=scenario.world, config=world_config)
    elif not scenario.pedestrians and env.world.dynamic_entities:
        raise DataFormatError(f"{source}: scenario says pedestrians=false but its prepared world has walking people")
    shortest = []
    radius = robot.geodesic_radius
    fields: dict[tuple, object] = {}
    for k, ep in enumerate(scenario.episodes):
        check_start(env, ep.start, robot, f"{source}: episodes[{k}].start")
        key = tuple(np.round(ep.goal[:2], 9))
        try:
            d = fields[key].distance_at(ep.start[:2]) if key in fields else math.inf
            if not math.isfinite(d):
                fields[key] = env.field_covering(ep.start[:2], ep.goal[:2], radius)
                d = fields[key].distance_at(ep.start[:2])
        except UnreachableGoalError as exc:
            raise UnreachableGoalError(f"{source}: episodes[{k}]: {exc}") from None
        if not math.isfinite(d):
            raise UnreachableGoalError(
                f"{source}: episodes[{k}]: goal {list(ep.goal[:2])} is unreachable from start {list(ep.start[:2])} "
                f"for the {robot.kind} robot (free space inflated by {radius} m)"
            )
        shortest.append(float(d))
    return PreparedScenario(scenario, env, shortest)


def static_world(world):
    """The same :class:`~dearllava.sim.world.World` without its dynamic entities (walking people)."""
    from dearllava.sim.world import World

    if not world.dynamic_entities:
        return world
    return World(world.name, world.static_entities, bounds=world.bounds, class_names=world.class_names,
                 meta=world.meta)


def sample_episodes(
    env,
    num_episodes: int,
    seed: int,
    min_distance: float = 4.0,
    max_distance: float = 15.0,
    clearance: float = 0.6,
    path_radius: float = 0.435,
    max_tries: int = 50,
) -> list[EpisodeSpec]:
    """Deterministic random episodes on the traversable floor of an :class:`EvalWorld`.

    Starts and goals are cell centres with more than ``clearance`` metres to every obstacle (0.6 m:
    the Hunter SE, half diagonal 0.6 m, and the point robot fit there at any yaw). Each start is
    drawn among those cells whose geodesic distance to its goal, on the free space inflated by
    ``path_radius`` (0.435 m, the Hunter SE's half width: a path both robots can drive), lies in
    ``[min_distance, max_distance]`` metres; start yaw is uniform. Goal z is 0 (floor). Starts and
    goals where a pedestrian stands at t = 0 are skipped.

    Raises:
        UnreachableGoalError: the world has no free space, or no start/goal pair in the distance range
            was found after ``max_tries`` goals per episode.
    """
    rng = np.random.default_rng(seed)
    free = env.free(clearance)
    cells = np.argwhere(free)
    if cells.size == 0:
        raise UnreachableGoalError(f"world {env.spec}: no floor cell with {clearance} m clearance to sample from")
    res, origin = env.resolution, env.origin
    from dearllava.sim.robot import DiscFootprint

    disc = DiscFootprint(clearance)

    def person_at(xy) -> bool:
        return env.checker.dynamic_collision(RobotState(float(xy[0]), float(xy[1]), 0.0), disc, 0.0)

    episodes: list[EpisodeSpec] = []
    while len(episodes) < num_episodes:
        for _ in range(max_tries):
            goal = origin + (cells[rng.integers(len(cells))] + 0.5) * res
            if person_at(goal):
                continue
            field = env.field(goal, path_radius, max_distance=max_distance + 1.0)
            ok = np.argwhere(free & (field.distance >= min_distance) & (field.distance <= max_distance))
            if ok.size:
                start = origin + (ok[rng.integers(len(ok))] + 0.5) * res
                if person_at(start):
                    continue
                yaw = float(rng.uniform(-math.pi, math.pi))
                episodes.append(EpisodeSpec((float(start[0]), float(start[1]), yaw), (float(goal[0]), float(goal[1]), 0.0)))
                break
        else:
            raise UnreachableGoalError(
                f"world {env.spec}: no start/goal pair {min_distance}-{max_distance} m apart found in {max_tries} tries"
            )
    return episodes
