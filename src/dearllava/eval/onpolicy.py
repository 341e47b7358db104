"""Training frames where a planner drives: its own closed-loop episodes written as an iPlanner env folder.

``dearllava collect`` writes frames along collision-free routes, the states an expert driver would
visit. A learned planner in closed loop visits others: close to an obstacle after a bad plan, facing
a wall, turning back. Its errors there compound, and it never trained on such frames. This module
drives a planner's own episodes in a training world (random start and goal, 4-15 m geodesic, as the
evaluation suites draw them) and keeps the depth frames of its re-planning points, so the next pass
trains on the states the planner itself reaches (the data side of DAgger). No expert labels them:
the imperative loss scores any frame and goal on the folder's cost map, so the frames are trained
on exactly as collected ones are (beyond the paper, which trains on recorded paths only).

Each episode is one drive of the folder (``segments.txt``,
:class:`~dearllava.data.iplanner_format.EnvFolder`), so odometry goals (later poses of the same drive)
never jump from one episode to the next. Free-space goals (``--goal-source freespace|mixed``) are drawn
from the cost map around every frame as for any folder.

Frames and units: poses ``T_world_base`` (world z up, metres), flat floor (the robot state is planar);
the camera is the evaluation's (:class:`~dearllava.eval.episode_types.ObservationSource`: iPlanner's
camera scaled by ``image_scale``, mounted 0.5 m up, level).
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from dearllava.costmap import CostMapConfig
from dearllava.data.iplanner_format import EnvFolderWriter, map_name_for_world
from dearllava.errors import ConfigError
from dearllava.eval.batched import run_batched
from dearllava.eval.episode_types import EpisodeConfig, ObservationSource
from dearllava.eval.evalworld import EvalWorld, open_world
from dearllava.eval.scenario import sample_episodes, static_world
from dearllava.eval.stepper import EpisodeStepper
from dearllava.geometry.frames import matrix_to_pose7

log = logging.getLogger(__name__)


@dataclass
class OnPolicyConfig:
    """Settings of :func:`collect_on_policy` (metres, seconds).

    Attributes:
        frames: frames to write; episodes are drawn in rounds of ``batch_episodes`` until there are
            this many (the last episode's frames are cut to fit).
        seed: seeds the episodes (round ``r`` draws with ``seed * 1000 + r``) and the planner's state.
        frame_every: keep every k-th re-planning point of an episode. The loop re-plans once
            ``episode.replan_distance`` (0.15 m) is driven, checked every 0.05 m step, which in these
            drives falls about 0.2 m apart; 3 keeps a frame about every 0.6 m (median measured on
            ``office:176``), near ``dearllava collect``'s 0.4 m, so odometry goals ``ahead`` frames later
            lie about as far as in collected folders.
        min_distance_m, max_distance_m: geodesic start-goal range of the episodes (the suites' 4-15 m).
        batch_episodes: episodes planned together (a batched planner runs them in one call).
        robot: ``"point"`` (the ``paper`` suite's) or ``"hunter"``.
        max_rounds: give up (``ConfigError``) after this many rounds without ``frames`` frames.
        episode: the closed-loop rules. Its ``fear_threshold`` defaults to 1 here (never stop for
            fear): a stop would end the episode before the states the plans lead to.
        costmap: cost map written to ``maps/`` (:class:`~dearllava.costmap.CostMapConfig`, the same
            default as ``dearllava collect``).
    """

    frames: int = 250
    seed: int = 0
    frame_every: int = 3
    min_distance_m: float = 4.0
    max_distance_m: float = 15.0
    batch_episodes: int = 8
    robot: str = "point"
    max_rounds: int = 200
    episode: EpisodeConfig = field(default_factory=lambda: EpisodeConfig(image_scale=0.5, fear_threshold=1.0))
    costmap: CostMapConfig = field(default_factory=CostMapConfig)

    def __post_init__(self) -> None:
        if self.frames < 1 or self.frame_every < 1 or self.batch_episodes < 1 or self.max_rounds < 1:
            raise ConfigError(f"bad OnPolicyConfig: frames={self.frames}, frame_every={self.frame_every}, "
                              f"batch_episodes={self.batch_episodes}, max_rounds={self.max_rounds}")
        if not 0 < self.min_distance_m < self.max_distance_m:
            raise ConfigError(f"OnPolicyConfig: need 0 < min_distance_m < max_distance_m, got "
                              f"{self.min_distance_m}, {self.max_distance_m}")


def collect_on_policy(world, planner, out_dir, config: OnPolicyConfig | None = None) -> dict:
    """Drive ``planner``'s own episodes in ``world`` (``"<family>:<seed>"``, a world folder or a
    :class:`~dearllava.sim.world.World`; walking people removed) and write the frames of its
    re-planning points to the env folder ``out_dir``.

    Returns a summary: ``path``, ``world``, ``frames``, ``episodes`` (how many contributed frames),
    ``reasons`` (end reasons of those episodes, e.g. ``{"success": 9, "collision": 3}``),
    ``success_rate``, ``seconds``.
    """
    from dearllava.control.vehicle import robot_config_by_name

    config = config or OnPolicyConfig()
    robot = robot_config_by_name(config.robot)
    world_object = open_world(world) if isinstance(world, (str, Path)) else world
    env = EvalWorld(static_world(world_object), spec=str(world) if isinstance(world, (str, Path)) else world.name)
    observations = ObservationSource(env, config.episode)
    writer = EnvFolderWriter(out_dir, map_name_for_world(env.world.name), observations.camera,
                             observations.renderer.T_base_camera)
    reasons: Counter = Counter()
    t0 = time.perf_counter()
    for rnd in range(config.max_rounds):
        seed = config.seed * 1000 + rnd
        episodes = sample_episodes(env, config.batch_episodes, seed, config.min_distance_m, config.max_distance_m)
        jobs = [(k, _stepper(env, ep, planner, robot, config.episode, observations, seed * 100 + k))
                for k, ep in enumerate(episodes)]
        for _key, result, _wall in run_batched(jobs, planner, config.batch_episodes):
            kept = result.frames[::config.frame_every]
            if not kept or writer.num_frames >= config.frames:
                continue
            writer.start_segment()
            for frame, pose, _index in kept[: config.frames - writer.num_frames]:
                writer.add_frame(frame.depth, matrix_to_pose7(pose.matrix()))
            reasons[result.reason] += 1
        if writer.num_frames >= config.frames:
            break
    else:
        raise ConfigError(f"{env.spec}: {config.max_rounds} rounds of episodes gave {writer.num_frames} of "
                          f"{config.frames} frames")
    path = writer.finish(env.world.costmap(config.costmap))
    episodes = sum(reasons.values())
    summary = {"path": str(path), "world": env.spec, "frames": writer.num_frames, "episodes": episodes,
               "reasons": dict(reasons), "success_rate": reasons["success"] / episodes,
               "seconds": time.perf_counter() - t0}
    log.info("%s: %d frames of %d episodes (%s) in %.0f s", env.spec, summary["frames"], episodes,
             dict(reasons), summary["seconds"])
    return summary


def _stepper(env, ep, planner, robot, episode: EpisodeConfig, observations, seed: int):
    """A factory of one episode's stepper that records a frame at every re-planning point."""

    def make() -> EpisodeStepper:
        return EpisodeStepper(env, ep.start_state, ep.goal, planner, robot, episode,
                              observations=observations, seed=seed, record_frames=True)

    return make
