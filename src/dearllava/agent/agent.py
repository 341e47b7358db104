"""The two-phase agent: ground the named target (RGB, ``grounding`` adapter), then plan to it in
closed loop (depth, ``planning`` adapter + trajectory head), on one shared backbone.

Phases (paper, Sec. III-A):

1. **Grounding** at the start: render RGB-D, ``backbone.use("grounding")``, generate the box,
   project it with the depth image to a goal in the **world** frame
   (:func:`dearllava.models.grounding.projection.project_box`; rule ``AgentConfig.projection.rule``,
   default the nearest dominant depth mode of the box's pixels). "not found" (or an unparsable
   answer), or a box whose depth holds no target-sized depth mode
   (:class:`~dearllava.errors.TargetNotFoundError` ``"no_depth_mode"``: e.g. sky around a thin
   pole), ends the run with no motion (status ``not_found``). No valid depth at the target: re-render and re-ground up to
   ``max_ground_attempts`` times, then end with reason ``no_valid_depth`` (never a goal at the origin).
2. **Planning**: :func:`dearllava.eval.episode.run_episode` drives the robot with
   :class:`GroundedPlanner` as its planner. At every re-planning step the kept world goal is
   re-expressed in the current base frame (from odometry) and the ``planning`` adapter plans from
   depth. Optionally (``reground_every_m``) the target is grounded again on the way; a failed
   re-grounding keeps the previous goal. The episode stops at the goal (0.8 m), on fear (mu > 0.5)
   or on a collision.

Switching phase is ``backbone.use(name)`` (peft ``set_adapter``): nothing is reloaded. The time of
every switch is recorded (``AgentResult.switch_s``).

Frames: poses ``T_world_base``; the camera mount ``T_base_camera``; goals world frame (kept) and base
frame (given to the planner); metres, radians, seconds.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from dearllava.errors import ConfigError, GroundingError, TargetNotFoundError, UnreachableGoalError
from dearllava.models.grounding.adapter import GROUNDING_ADAPTER
from dearllava.models.grounding.answer import GroundingAnswer
from dearllava.models.grounding.inference import GenerationConfig, Grounder
from dearllava.models.grounding.projection import ProjectedGoal, ProjectionConfig, project_box
from dearllava.models.grounding.prompt import clean_query
from dearllava.planning import Plan

PLANNING_ADAPTER = "planning"


@dataclass
class AgentConfig:
    """Agent options (metres, seconds).

    Attributes:
        reground_every_m: ground the target again after this distance driven (None = only at the start).
        max_ground_attempts: grounding tries at the start when the depth at the target is invalid (2).
        reground_wait_s: simulated time between start attempts (the view changes: noise, people) (0.5).
        projection: box -> goal projection (:class:`ProjectionConfig`; default rule ``depth_mode``).
        generation: greedy decoding of the box.
    """

    reground_every_m: float | None = None
    max_ground_attempts: int = 2
    reground_wait_s: float = 0.5
    projection: ProjectionConfig = field(default_factory=ProjectionConfig)
    generation: GenerationConfig = field(default_factory=GenerationConfig)

    def __post_init__(self) -> None:
        if self.reground_every_m is not None and not self.reground_every_m > 0:
            raise ConfigError(f"reground_every_m must be positive or None, got {self.reground_every_m}")
        if self.max_ground_attempts < 1:
            raise ConfigError("max_ground_attempts must be >= 1")


@dataclass
class GroundingOutcome:
    """One grounding call.

    Attributes:
        status: ``found`` (goal set), ``not_found`` (explicit or unparsable answer, or a box whose depth
            holds no target: :class:`TargetNotFoundError` ``"no_depth_mode"``), ``no_valid_depth``.
        answer: the parsed generation (raw text included).
        goal: the projected goal (world frame) when found.
        message: why it failed (empty when found).
        pose: ``T_world_base`` of the image; time_s: its simulation time.
        latency_s: generation time; switch_s: time of the ``set_adapter`` switch to grounding.
        rgb / depth: the image used (kept for traces; may be None).
    """

    status: str
    answer: GroundingAnswer
    goal: ProjectedGoal | None
    message: str
    pose: np.ndarray
    time_s: float
    latency_s: float
    switch_s: float
    rgb: np.ndarray | None = None
    depth: np.ndarray | None = None
    instance: np.ndarray | None = None  # simulator ground truth of the view (evaluation / traces only)

    def to_dict(self) -> dict:
        return {
            "status": self.status,
            "raw": self.answer.raw,
            "box": self.answer.box.as_list() if self.answer.box else None,
            "goal_world": self.goal.goal_world.round(4).tolist() if self.goal else None,
            "goal_depth_m": self.goal.depth_m if self.goal else None,
            "goal_pixel": list(self.goal.pixel) if self.goal else None,
            "projection_rule": self.goal.rule if self.goal else None,
            "message": self.message,
            "time_s": self.time_s,
            "latency_s": self.latency_s,
            "switch_s": self.switch_s,
        }


@dataclass
class AgentResult:
    """A whole run: the groundings, the episode (None when the agent never moved) and timings."""

    query: str
    status: str
    groundings: list[GroundingOutcome]
    goal_world: np.ndarray | None
    episode: object | None
    switch_s: list[float]
    message: str = ""

    @property
    def moved(self) -> bool:
        return self.episode is not None and float(self.episode.driven_m) > 0.0

    def to_dict(self) -> dict:
        ep = self.episode.to_dict() if self.episode is not None else None
        return {
            "query": self.query,
            "status": self.status,
            "message": self.message,
            "goal_world": None if self.goal_world is None else np.asarray(self.goal_world).round(4).tolist(),
            "groundings": [g.to_dict() for g in self.groundings],
            "episode": ep,
            "switch_s": {"count": len(self.switch_s), "mean": float(np.mean(self.switch_s)) if self.switch_s else 0.0,
                         "max": float(np.max(self.switch_s)) if self.switch_s else 0.0},
        }


class Agent:
    """One backbone, two adapters (``grounding``, ``planning``), one trajectory head.

    Args:
        backbone: the shared :class:`dearllava.models.vlm.backbone.VLMBackbone` holding both adapters.
        planning_planner: the planning phase as a :class:`dearllava.planning.Planner` (normally
            ``ModulePlanner(VLMPlanner(..., backbone=backbone))``); any Planner works for tests.
        config: :class:`AgentConfig`.
    """

    def __init__(self, backbone, planning_planner, config: AgentConfig | None = None):
        self.backbone = backbone
        self.planner = planning_planner
        self.config = config or AgentConfig()
        if GROUNDING_ADAPTER not in backbone.adapters:
            raise ConfigError(f"the backbone has no {GROUNDING_ADAPTER!r} adapter (have {backbone.adapters})")
        self.grounder = Grounder(backbone, GROUNDING_ADAPTER, self.config.generation)
        self.switch_s: list[float] = []

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_checkpoints(cls, planning_dir, grounding_dir, device: str = "cpu", config: AgentConfig | None = None):
        """Load the VLM planner (its backbone built once) and add the grounding adapter to that backbone."""
        from dearllava.models.grounding.checkpoint import load_grounding_checkpoint
        from dearllava.models.inference import ModulePlanner
        from dearllava.models.vlm.checkpoint import load_vlm_planner

        vlm = load_vlm_planner(planning_dir, device=device)
        bb = vlm.backbone
        load_grounding_checkpoint(bb, grounding_dir)
        bb.use(PLANNING_ADAPTER)
        bb.model.eval()
        agent = cls(bb, ModulePlanner(vlm, name="vlm", device=device), config)
        agent.vlm = vlm
        return agent

    # ------------------------------------------------------------------ phases
    def use(self, adapter: str) -> float:
        """Activate ``adapter`` (no-op if active); returns and records the switch time (s)."""
        if self.backbone.active == adapter:
            return 0.0
        t = time.perf_counter()
        self.backbone.use(adapter)
        dt = time.perf_counter() - t
        self.switch_s.append(dt)
        return dt

    def ground(self, rgb, depth, camera, T_world_base, T_base_camera, query: str, time_s: float = 0.0,
               keep_images: bool = True) -> GroundingOutcome:
        """Ground ``query`` in one RGB-D view and project the box to a world goal (see module doc)."""
        q = clean_query(query)
        if rgb is None:
            raise GroundingError("grounding needs an RGB image (the renderer / camera gave none)")
        sw = self.use(GROUNDING_ADAPTER)
        t = time.perf_counter()
        answer = self.grounder.ground(rgb, q)
        lat = time.perf_counter() - t
        pose = np.asarray(T_world_base, dtype=np.float64)
        imgs = (np.asarray(rgb), np.asarray(depth)) if keep_images else (None, None)
        if not answer.found:
            msg = "target not found" + (f" (unparsable answer: {answer.reason})" if answer.status == "malformed" else "")
            return GroundingOutcome("not_found", answer, None, msg, pose, time_s, lat, sw, *imgs)
        try:
            goal = project_box(answer.box, depth, camera, pose, T_base_camera, self.config.projection)
        except TargetNotFoundError as exc:
            status = "not_found" if exc.reason == "no_depth_mode" else "no_valid_depth"
            msg = f"target not found ({exc})" if status == "not_found" else str(exc)
            return GroundingOutcome(status, answer, None, msg, pose, time_s, lat, sw, *imgs)
        except GroundingError as exc:
            return GroundingOutcome("no_valid_depth", answer, None, str(exc), pose, time_s, lat, sw, *imgs)
        return GroundingOutcome("found", answer, goal, "", pose, time_s, lat, sw, *imgs)

    def run(self, env, start, query: str, robot, episode_config=None, observations=None, seed: int = 0,
            record_frames: bool = False, progress: bool = False) -> AgentResult:
        """Ground ``query`` from ``start`` (world ``(x, y, yaw)``) in the EvalWorld ``env``, then drive.

        Raises :class:`GroundingError` for an empty query. Returns an :class:`AgentResult` whose
        ``status`` is ``not_found`` / ``no_valid_depth`` (no motion) or the episode's end reason.
        """
        from dearllava.eval.episode import EpisodeConfig, ObservationSource, run_episode
        from dearllava.sim.robot import RobotState

        q = clean_query(query)
        self.switch_s = []
        episode_config = episode_config or EpisodeConfig()
        observations = observations or ObservationSource(env, episode_config)
        s0 = start if isinstance(start, RobotState) else RobotState(*map(float, start))
        groundings: list[GroundingOutcome] = []
        t = 0.0
        for attempt in range(self.config.max_ground_attempts):
            frame = observations.render(s0, t)
            g = self.ground(frame.rgb, frame.depth, observations.camera, s0.matrix(),
                            observations.renderer.T_base_camera, q, t)
            g.instance = frame.instance
            groundings.append(g)
            if g.status != "no_valid_depth":
                break
            t += self.config.reground_wait_s
        first = groundings[-1]
        if first.status != "found":
            return AgentResult(q, first.status, groundings, None, None, list(self.switch_s), first.message)
        self.use(PLANNING_ADAPTER)
        planner = GroundedPlanner(self, q, first.goal.goal_world, observations.camera,
                                  observations.renderer.T_base_camera, self.config.reground_every_m)
        goal_world = first.goal.goal_world
        try:
            shortest_m = env.shortest_path(s0.as_array()[:2], goal_world[:2], robot.geodesic_radius)
        except UnreachableGoalError:
            # The grounded goal is the target itself (a person, an object), so it usually lies inside its
            # own inflated footprint; success is "within 0.8 m of it". The time budget then uses the
            # straight-line distance (no SPL is reported for agent runs).
            shortest_m = float(np.hypot(*(np.asarray(goal_world[:2]) - s0.as_array()[:2])))
        episode = run_episode(env, s0, goal_world, planner, robot, episode_config, shortest_m=shortest_m,
                              observations=observations, seed=seed, record_frames=record_frames,
                              progress=progress)
        groundings.extend(planner.regroundings)
        return AgentResult(q, episode.reason, groundings, planner.goal_world, episode, list(self.switch_s),
                           episode.message)


class GroundedPlanner:
    """The agent's planning phase as a :class:`dearllava.planning.Planner` for the episode loop.

    It keeps the goal in the world frame and, at each call, re-expresses it in the current base frame
    from the odometry pose (``state.pose``); the ``goal`` argument (the loop's own expression of the
    first goal) is used only when no pose is given.
    """

    needs_observations = True

    def __init__(self, agent: Agent, query: str, goal_world, camera, T_base_camera, reground_every_m=None):
        self.agent = agent
        self.name = f"agent[{getattr(agent.planner, 'name', 'planner')}]"
        self.query = query
        self.goal_world = np.asarray(goal_world, dtype=np.float64).copy()
        self.camera = camera
        self.T_base_camera = np.asarray(T_base_camera, dtype=np.float64)
        self.reground_every_m = reground_every_m
        self.regroundings: list[GroundingOutcome] = []
        self._last_xy = None
        self._since_ground_m = 0.0

    def reset(self) -> None:
        self._last_xy, self._since_ground_m = None, 0.0

    def plan(self, depth, goal, rgb=None, camera=None, state=None, **kwargs) -> Plan:
        pose = getattr(state, "pose", None)
        if pose is not None:
            xy = np.array([pose.x, pose.y])
            if self._last_xy is not None:
                self._since_ground_m += float(np.hypot(*(xy - self._last_xy)))
            self._last_xy = xy
            if (self.reground_every_m is not None and self._since_ground_m >= self.reground_every_m
                    and rgb is not None):
                g = self.agent.ground(rgb, depth, camera or self.camera, pose.matrix(), self.T_base_camera,
                                      self.query, float(getattr(state, "time_s", 0.0)), keep_images=False)
                self.regroundings.append(g)
                if g.status == "found":
                    self.goal_world = g.goal.goal_world.copy()
                self._since_ground_m = 0.0
            goal_base = pose.to_base(self.goal_world[None])[0].astype(np.float32)
        else:
            goal_base = np.asarray(goal, dtype=np.float32)
        self.agent.use(PLANNING_ADAPTER)
        return self.agent.planner.plan(depth, goal_base, rgb=rgb, camera=camera, state=state, **kwargs)
