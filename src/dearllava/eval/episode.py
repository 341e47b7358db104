"""One closed-loop episode: re-plan every 0.15 m, follow with pure pursuit, check collisions.

The loop (world frame, metres, seconds), as :func:`run_episode` reads::

    episode = EpisodeStepper(...)                        # start pose, goal, rules
    while (request := episode.request()) is not None:    # 1. drive until a plan is due
        answer = replan(planner, request)                # 2. the re-plan step
        episode.settle(answer)                           # 3. take its goal and plan, drive on
    return episode.result()

1. :meth:`~dearllava.eval.stepper.EpisodeStepper.request` integrates the robot with step ``dt``
   under the follower's command; after every step the whole footprint is checked against static
   obstacles and pedestrians at the current time. It stops at a re-planning point (start, every
   ``replan_distance`` metres travelled, every ``replan_interval_s`` seconds while turning in place,
   or when the follower reached the end of its trajectory) with a
   :class:`~dearllava.eval.stepper.PlanRequest`: depth/RGB rendered if the planner
   ``needs_observations``, the episode's current world goal and that goal in the current base frame.
2. :func:`~dearllava.eval.stepper.replan`: a planner with ``moves_goal`` (the agent's
   :class:`~dearllava.agent.agent.GroundedPlanner`, which re-grounds its target on the way) first
   says which world goal to plan to (``update_goal``); then ``planner.plan(depth, goal, rgb=...,
   camera=..., state=...)`` with that goal in the base frame.
3. :meth:`~dearllava.eval.stepper.EpisodeStepper.settle`: the episode takes the answer's goal (so
   it follows, and stops at, the goal it was planned to), checks the plan (invalid, fear stop) and
   hands its trajectory (base frame at planning time) to
   :class:`~dearllava.control.follower.PurePursuit`.

End reasons: ``success`` (within ``success_radius`` of the goal), ``collision``, ``fear_stop``
(planner's mu > ``fear_threshold``), ``invalid_plan`` (NaN/inf or malformed output),
``planner_error`` (the planner raised; message recorded), ``timeout`` (time or plan budget).

:func:`dearllava.eval.batched.run_batched` is the lock-step driver of the same stepper and step: it
plans many episodes' requests in one batched call, with the same results.

The episode's value types live in :mod:`dearllava.eval.episode_types` and are re-exported here.
"""

from __future__ import annotations

from dearllava.eval.episode_types import (
    END_REASONS,
    EpisodeConfig,
    EpisodeResult,
    ObservationSource,
    PlannerState,
)
from dearllava.eval.stepper import EpisodeStepper, replan
from dearllava.sim.robot import RobotConfig, RobotState

__all__ = ["END_REASONS", "EpisodeConfig", "EpisodeResult", "ObservationSource", "PlannerState", "run_episode"]


def run_episode(
    env,
    start: RobotState | tuple,
    goal,
    planner,
    robot: RobotConfig,
    config: EpisodeConfig | None = None,
    shortest_m: float | None = None,
    observations: ObservationSource | None = None,
    seed: int = 0,
    record_frames: bool = False,
    progress: bool = False,
) -> EpisodeResult:
    """Drive one episode closed loop and return its :class:`EpisodeResult`.

    Args:
        env: :class:`~dearllava.eval.evalworld.EvalWorld` (maps, collision checker, world).
        start: world pose ``(x, y, yaw)``.
        goal: world point ``[3]`` (m).
        planner: a :class:`dearllava.planning.Planner`; ``needs_observations`` False skips rendering.
            A planner with ``moves_goal`` True (the agent's :class:`~dearllava.agent.agent.GroundedPlanner`,
            which may re-ground its target) is asked at every re-plan which goal to plan to
            (``update_goal(goal_world, depth, rgb=, camera=, state=) -> goal_world``): the loop
            follows, and stops at, the goal it returns (``result.goal_world`` at the end).
        robot: robot config (``HunterSEConfig`` / ``PointRobotConfig``).
        config: :class:`EpisodeConfig`.
        shortest_m: geodesic p (m); computed here if None.
        observations: renderer (built on first need if None and the planner needs observations).
        seed: episode seed, passed to the planner in ``state``.
        record_frames: render at every re-planning point even for planners without observations and
            keep ``(frame, pose, index into driven_path)`` in ``result.frames`` (for GIFs).
        progress: show a tqdm bar of the distance driven (metres) against the shortest path.
    """
    episode = EpisodeStepper(env, start, goal, planner, robot, config, shortest_m=shortest_m,
                             observations=observations, seed=seed, record_frames=record_frames, progress=progress)
    while (request := episode.request()) is not None:
        answer = replan(planner, request)
        episode.settle(answer)
    return episode.result()
