"""One navigation run of the agent in the simulator: world + query -> grounding -> driving -> trace.

Shared by ``dearllava navigate`` and ``dearllava demo`` (the CLI commands only parse and print).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from dearllava.errors import ConfigError, echo

START_WHERE = "--start"
"""How errors name a given start pose (``navigate`` / ``demo`` take it as ``--start X,Y,YAW``)."""


@dataclass
class NavigationRun:
    """What one run produced: the agent's result, the I/R/S/SR indicators, the start used and the
    entities the query describes (``targets``: I is judged against all of them)."""

    result: object
    indicators: dict
    start: tuple[float, float, float]
    out_dir: Path
    targets: list = field(default_factory=list)


AGENT_DEFAULT = object()  # navigate_once(refine=...) not given: the agent configuration's default


def navigate_once(world: str, query: str, out_dir, start=None, checkpoint=None, robot: str = "hunter",
                  reground_every_m: float | None = None, seed: int = 0, device: str = "cpu",
                  image_scale: float = 0.5, progress: bool = False, target_id: int | None = None,
                  projection=None, reground=None, refine=AGENT_DEFAULT, follower=None,
                  mirror=AGENT_DEFAULT, goal_clearance: bool = True, mirror_plans=AGENT_DEFAULT) -> NavigationRun:
    """Ground ``query`` in ``world`` (built-in ``name:seed`` or a folder) and drive there; write a trace.

    Args:
        start: world-frame ``(x, y, yaw)`` (m, rad); None picks a free pose that sees the target
            (needs the query to name exactly one entity of the world). A given start is checked as a
            scenario's (:func:`dearllava.eval.scenario.check_start`: finite, inside the world, the
            robot's footprint free); a bad one raises :class:`ConfigError` naming ``--start``.
        checkpoint: folder with ``planning/`` and ``grounding/`` (None: the shipped checkpoints).
        robot: ``"hunter"`` (Hunter SE, Ackermann) or ``"point"``.
        image_scale: camera resolution as a fraction of 640x360 (the shipped adapters were trained at 0.5).
        projection: :class:`~dearllava.models.grounding.projection.ProjectionConfig` (None: the default rule).
        reground: :class:`~dearllava.agent.agent.RegroundConfig` (None: the default, near-target
            re-grounding with jump rejection; ``reground_every_m`` then sets its periodic rule).
        refine: :class:`~dearllava.refine.RefineConfig` of the plan refinement on the depth image's
            cost map (default: the agent's, :class:`~dearllava.agent.agent.AgentConfig`; None: the
            network's plans and fear as they are, as in the paper).
        mirror: :class:`~dearllava.models.grounding.mirror.MirrorConfig` of the test-time mirrored view
            (default: the agent's; ``NO_MIRROR``: the view alone).
        goal_clearance: ``AgentConfig.goal_clearance`` (the goal kept clear of what the depth image shows).
        mirror_plans: ``AgentConfig.mirror_plans`` (:class:`~dearllava.refine.mirror.MirrorPlanConfig`: also plan
            on the mirrored depth image; default: the agent's; None: one plan per image).
        follower: :class:`~dearllava.control.follower.PurePursuitConfig` of the path follower (None: its
            defaults; ``reverse_speed`` > 0 lets the Hunter SE back up in a multi-point turn).
        target_id: the entity the start must face when the query names several (and, if the query does
            not name it by the generator's rules, the entity I is judged against). Otherwise I is
            judged against every entity the query describes.
    """
    from dearllava.agent.agent import Agent, AgentConfig
    from dearllava.agent.checkpoints import resolve_checkpoints
    from dearllava.agent.indicators import resolve_target, trial_indicators
    from dearllava.agent.trace import write_trace
    from dearllava.eval.episode import EpisodeConfig
    from dearllava.eval.evalworld import EvalWorld, open_world
    from dearllava.eval.scenario import check_start, start_pose
    from dearllava.models.grounding.prompt import clean_query
    from dearllava.safeio import prepare_output_dir
    from dearllava.sim.robot import HunterSEConfig, PointRobotConfig

    query = clean_query(query)  # an empty query fails before anything is loaded
    prepare_output_dir(out_dir)  # the trace folder must be writable before the episode is driven
    if robot not in ("hunter", "point"):
        raise ConfigError(f"robot must be 'hunter' or 'point', got {echo(robot)}")
    robot_config = HunterSEConfig() if robot == "hunter" else PointRobotConfig()
    if start is not None:  # finite numbers before anything is loaded; the world checks follow below
        start = start_pose(start, START_WHERE, ConfigError)
    planning_dir, grounding_dir = resolve_checkpoints(checkpoint)
    env = EvalWorld(open_world(world), spec=world)
    targets = resolve_target(env.world, query)  # every entity the query describes: I counts any of them
    target = targets[0] if len(targets) == 1 else None
    if target_id is not None:
        target = env.world.entity(int(target_id))
        if all(t.id != target.id for t in targets):
            targets = [target]
    if start is None:
        if target is None:
            raise ConfigError(f"a start pose is needed: the query {echo(query)} does not name exactly one entity of "
                              f"{echo(world)} (found {len(targets)}), so no start facing it can be chosen")
        from dearllava.eval.suites_realworld import start_facing

        start = start_facing(env, target, seed)
    else:  # the same check as a scenario's starts: inside the world, footprint free
        start = check_start(env, start, robot_config, START_WHERE, ConfigError)
    config = AgentConfig(reground_every_m=reground_every_m, **({} if reground is None else {"reground": reground}))
    if projection is not None:
        config.projection = projection
    if refine is not AGENT_DEFAULT:
        config.refine = refine
    if mirror is not AGENT_DEFAULT:
        config.mirror = mirror
    if mirror_plans is not AGENT_DEFAULT:
        config.mirror_plans = mirror_plans
    config.goal_clearance = bool(goal_clearance)
    agent = Agent.from_checkpoints(planning_dir, grounding_dir, device, config)
    episode = EpisodeConfig(image_scale=image_scale, **({} if follower is None else {"follower": follower}))
    result = agent.run(env, start, query, robot_config, episode,
                       record_frames=True, progress=progress)
    indicators = trial_indicators(result, targets, world=env.world)
    write_trace(result, env, out_dir, indicators, targets, start)
    return NavigationRun(result, indicators, tuple(float(v) for v in start), Path(out_dir), targets)
