"""The two-phase agent: ground the named target (RGB, ``grounding`` adapter), then plan to it in
closed loop (depth, ``planning`` adapter + trajectory head), on one shared backbone.

Phases (paper, Sec. III-A):

1. **Grounding** at the start: render RGB-D, ``backbone.use("grounding")``, generate the box,
   project it with the depth image to a goal in the **world** frame
   (:func:`dearllava.models.grounding.projection.project_box`; rule ``AgentConfig.projection.rule``,
   default the nearest dominant depth mode of the box's pixels), then moved
   ``AgentConfig.goal_standoff_m`` (0.3 m) back towards the robot: the goal to drive to lies in front of
   the target, not on its surface (the point on it is kept as ``target_world``). "not found" (or an unparsable
   answer), or a box whose depth holds no target-sized depth mode
   (:class:`~dearllava.errors.TargetNotFoundError` ``"no_depth_mode"``: e.g. sky around a thin
   pole), ends the run with no motion (status ``not_found``). No valid depth at the target: re-render and re-ground up to
   ``max_ground_attempts`` times, then end with reason ``no_valid_depth`` (never a goal at the origin).
2. **Planning**: :func:`dearllava.eval.episode.run_episode` drives the robot with
   :class:`GroundedPlanner` as its planner. The loop keeps the world goal; at every re-planning step
   it passes it to :meth:`GroundedPlanner.update_goal` (re-grounding, below), keeps the goal that
   returns, re-expresses it in the current base frame (from odometry) and the ``planning`` adapter
   plans from depth to it (:meth:`GroundedPlanner.plan`). The target is grounded again on the way as :class:`RegroundConfig` says (default: when the
   remaining distance to the goal falls below 4 m and 2.5 m, so that the box is larger; optionally
   every N metres driven, the older rule). A re-grounded goal replaces the kept one only when it
   lies within the re-grounding's own uncertainty radius of it (box half-width and depth spread,
   :attr:`ProjectedGoal.uncertainty_m`); a larger jump, a "not found" or a failed projection keeps
   the previous goal. The episode follows the kept goal and stops at it (0.8 m), on fear (mu > 0.5)
   or on a collision.

Switching phase is ``backbone.use(name)`` (peft ``set_adapter``): nothing is reloaded. The time of
every switch is recorded (``AgentResult.switch_s``).

Frames: poses ``T_world_base``; the camera mount ``T_base_camera``; goals world frame (kept) and base
frame (given to the planner); metres, radians, seconds.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from dearllava.agent.reground import RegroundConfig  # re-exported: defined without torch, for the CLI
from dearllava.errors import ConfigError, GroundingError, TargetNotFoundError, UnreachableGoalError
from dearllava.models.grounding.adapter import GROUNDING_ADAPTER
from dearllava.models.grounding.answer import GroundingAnswer
from dearllava.models.grounding.inference import GenerationConfig, Grounder
from dearllava.models.grounding.mirror import (
    AGENT_FUSE,
    AGENT_NOT_FOUND_VOTES,
    AGENT_SHIFT_MIRROR,
    AGENT_VIEW_SHIFT_PX,
    MirrorConfig,
)
from dearllava.models.grounding.projection import (
    ProjectedGoal,
    ProjectionConfig,
    clear_goal,
    project_box,
    stand_off,
)
from dearllava.models.grounding.prompt import clean_query
from dearllava.models.grounding.prompt_order import DEFAULT_PROMPT_ORDER
from dearllava.models.grounding.zoom import NO_ZOOM, ZoomConfig
from dearllava.models.vlm.adapters import PLANNING_ADAPTER
from dearllava.planning import Plan
from dearllava.refine import RefineConfig
from dearllava.refine.mirror import MirrorPlanConfig


@dataclass
class AgentConfig:
    """Agent options (metres, seconds).

    Attributes:
        reground: when to ground again on the way and when to take the new goal (:class:`RegroundConfig`;
            default: the near-target rule with jump rejection).
        reground_every_m: shorthand kept for older callers: when set, ``reground.every_m`` becomes this
            (the other re-grounding options stay as given).
        max_ground_attempts: grounding tries at the start when the depth at the target is invalid (2).
        reground_wait_s: simulated time between start attempts (the view changes: noise, people) (0.5).
        projection: box -> goal projection (:class:`ProjectionConfig`; default rule ``depth_mode``).
        goal_standoff_m: the goal the robot drives to is the projected point on the target moved this far
            back towards the robot (:func:`~dearllava.models.grounding.projection.stand_off`; 0.3 m): a
            goal on the target's surface puts the footprint's front (0.41 m ahead of the Hunter's base
            origin) within reach of the target before the base is 0.8 m from the goal. The point on the
            target stays in ``ProjectedGoal.target_world`` (what the grounding indicators judge). 0: the
            paper's goal on the target.
        goal_clearance: then move the goal further back towards the robot until the robot's footprint
            (its circumscribed radius) placed there touches nothing the grounding's depth image shows between
            0.05 and 1.5 m above the floor (:func:`~dearllava.models.grounding.projection.clear_goal`; beyond
            the paper; on by default, docs/grounding.md session 13): a person lying across the approach or the
            desk in front of a sitting one no longer covers the goal. False: the stand-off alone.
        generation: greedy decoding of the box.
        mirror: ground the mirrored view (left/right swapped in the query) and the view shifted 8 px left
            and right too, and average the boxes that agree with the first
            (:class:`~dearllava.models.grounding.mirror.MirrorConfig`, beyond the paper; on by default: chosen
            on the held-out renders, checked on both agent suites, docs/grounding.md, session 13);
            ``NO_MIRROR``: the view alone, as in the paper.
        zoom: a second look at a small box in an enlarged crop around it
            (:class:`~dearllava.models.grounding.zoom.ZoomConfig`, beyond the paper; measured worse, so off);
            ``NO_ZOOM``: one look.
        refine: re-optimise the planning phase's plans that meet an obstacle of their depth image on
            that image's cost map, and fear-stop only where it also sees a collision ahead
            (:class:`~dearllava.refine.RefineConfig`, beyond the paper; default: its defaults, chosen
            on the validation suites). None: the network's plans and fear as they are, as in the paper.
        mirror_plans: also plan on the mirror image of each depth image (goal mirrored) and average the two
            plans where they agree, before any refinement (:class:`~dearllava.refine.mirror.MirrorPlanConfig`,
            beyond the paper, session 15). None (the default): one plan per image.
    """

    reground_every_m: float | None = None
    max_ground_attempts: int = 2
    reground_wait_s: float = 0.5
    goal_standoff_m: float = 0.3
    goal_clearance: bool = True
    projection: ProjectionConfig = field(default_factory=ProjectionConfig)
    generation: GenerationConfig = field(default_factory=GenerationConfig)
    mirror: MirrorConfig = field(default_factory=lambda: MirrorConfig(shift_px=AGENT_VIEW_SHIFT_PX, fuse=AGENT_FUSE,
                                                                      shift_mirror=AGENT_SHIFT_MIRROR,
                                                                      not_found_votes=AGENT_NOT_FOUND_VOTES))
    zoom: ZoomConfig = NO_ZOOM
    reground: RegroundConfig = field(default_factory=RegroundConfig)
    refine: RefineConfig | None = field(default_factory=RefineConfig)
    mirror_plans: MirrorPlanConfig | None = None

    def __post_init__(self) -> None:
        if self.reground_every_m is not None and not self.reground_every_m > 0:
            raise ConfigError(f"reground_every_m must be positive or None, got {self.reground_every_m}")
        if self.max_ground_attempts < 1:
            raise ConfigError("max_ground_attempts must be >= 1")
        if not (math.isfinite(self.goal_standoff_m) and self.goal_standoff_m >= 0):
            raise ConfigError(f"goal_standoff_m must be >= 0, got {self.goal_standoff_m!r}")
        if self.reground_every_m is not None and self.reground.every_m != self.reground_every_m:
            self.reground = replace(self.reground, every_m=float(self.reground_every_m))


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
        trigger: what asked for this grounding: ``start``, ``near<D`` (the remaining distance fell below
            D m), ``every`` (the periodic rule).
        decision: for a re-grounding: ``accepted`` (its goal is now kept), ``rejected_jump`` (its goal
            jumped farther than ``gate_radius_m``), ``kept`` (not found / no depth: the goal stays);
            empty for the first grounding.
        jump_m / gate_radius_m: ground-plane distance of its goal from the kept goal, and the largest
            jump the gate allowed (re-groundings that found a goal).
        remaining_m: ground-plane distance from the robot to the kept goal when it was asked for.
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
    trigger: str = "start"
    decision: str = ""
    jump_m: float | None = None
    gate_radius_m: float | None = None
    remaining_m: float | None = None

    def to_dict(self) -> dict:
        return {
            "status": self.status,
            "raw": self.answer.raw,
            "box": self.answer.box.as_list() if self.answer.box else None,
            "goal_world": self.goal.goal_world.round(4).tolist() if self.goal else None,
            "target_world": self.goal.target_point.round(4).tolist() if self.goal else None,
            "goal_depth_m": self.goal.depth_m if self.goal else None,
            "goal_pixel": list(self.goal.pixel) if self.goal else None,
            "projection_rule": self.goal.rule if self.goal else None,
            "message": self.message,
            "time_s": self.time_s,
            "latency_s": self.latency_s,
            "switch_s": self.switch_s,
            "goal_uncertainty_m": self.goal.uncertainty_m if self.goal else None,
            "trigger": self.trigger,
            "decision": self.decision,
            "jump_m": self.jump_m,
            "gate_radius_m": self.gate_radius_m,
            "remaining_m": self.remaining_m,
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
        grounding_grid: the grounding adapter's Any-Res grid (``GroundingAdapterConfig.grid``; None:
            the backbone's); :meth:`from_checkpoints` reads it from the adapter's checkpoint.
        grounding_prompt_order: where the grounding adapter's prompt puts the query
            (``GroundingAdapterConfig.prompt_order``); :meth:`from_checkpoints` reads it from the checkpoint.
    """

    def __init__(self, backbone, planning_planner, config: AgentConfig | None = None,
                 grounding_grid: tuple[int, int] | None = None, grounding_prompt_order: str = DEFAULT_PROMPT_ORDER):
        self.backbone = backbone
        self.planner = planning_planner
        self.config = config or AgentConfig()
        if GROUNDING_ADAPTER not in backbone.adapters:
            raise ConfigError(f"the backbone has no {GROUNDING_ADAPTER!r} adapter (have {backbone.adapters})")
        self.grounder = Grounder(backbone, GROUNDING_ADAPTER, self.config.generation, grounding_grid,
                                 grounding_prompt_order, self.config.zoom, self.config.mirror)
        self.switch_s: list[float] = []

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_checkpoints(cls, planning_dir, grounding_dir, device: str = "cpu", config: AgentConfig | None = None):
        """Load the VLM planner (its backbone built once) and add the grounding adapter to that backbone."""
        from dearllava.models.grounding.adapter import GroundingAdapter
        from dearllava.models.grounding.checkpoint import check_grounding_files
        from dearllava.models.inference import ModulePlanner
        from dearllava.models.vlm.planner import VLMPlanner

        check_grounding_files(grounding_dir)  # a corrupt adapter fails before the backbone loads
        vlm = VLMPlanner.from_pretrained(planning_dir, device=device)
        bb = vlm.backbone
        grounding = GroundingAdapter.from_pretrained(grounding_dir, backbone=bb)
        bb.use(PLANNING_ADAPTER)
        bb.model.eval()
        planner = ModulePlanner(vlm, name="vlm", device=device)
        config = config or AgentConfig()
        if config.mirror_plans is not None:
            from dearllava.refine.mirror import MirroredPlanner

            planner = MirroredPlanner(planner, config.mirror_plans, name="vlm+mirror")
        if config.refine is not None:
            from dearllava.refine import DepthRefinedPlanner

            planner = DepthRefinedPlanner(planner, config.refine, name=f"{planner.name}+refine")
        agent = cls(bb, planner, config, grounding.config.grid, grounding.config.prompt_order)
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
               keep_images: bool = True, footprint=None) -> GroundingOutcome:
        """Ground ``query`` in one RGB-D view and project the box to a world goal (see module doc).

        ``footprint`` (an object with ``circumscribed_radius``, metres): with ``config.goal_clearance``
        the goal is moved back until the footprint placed there touches nothing of ``depth``
        (:func:`~dearllava.models.grounding.projection.clear_goal`); None: the stand-off alone."""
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
            goal = stand_off(goal, pose[:2, 3], self.config.goal_standoff_m)
            if self.config.goal_clearance and footprint is not None:
                goal = clear_goal(goal, depth, camera, pose, T_base_camera, float(footprint.circumscribed_radius))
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
                            observations.renderer.T_base_camera, q, t, footprint=robot.footprint)
            g.instance = frame.instance
            groundings.append(g)
            if g.status != "no_valid_depth":
                break
            t += self.config.reground_wait_s
        first = groundings[-1]
        if first.status != "found":
            return AgentResult(q, first.status, groundings, None, None, list(self.switch_s), first.message)
        self.use(PLANNING_ADAPTER)
        planner = GroundedPlanner(self, q, observations.camera, observations.renderer.T_base_camera,
                                  reground=self.config.reground, target_world=first.goal.target_point,
                                  footprint=robot.footprint)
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
        # the goal the episode followed at its end: the first grounding's, or where re-grounding moved it
        return AgentResult(q, episode.reason, groundings, episode.goal_world, episode, list(self.switch_s),
                           episode.message)


class GroundedPlanner:
    """The agent's planning phase as a :class:`dearllava.planning.Planner` for the episode loop.

    It owns no goal: the loop keeps the goal in the world frame and passes it in. At each re-plan the
    loop first asks :meth:`update_goal` which world goal to plan to (the one it keeps, or a re-grounded
    one; ``moves_goal``), keeps the answer, and calls :meth:`plan` with that goal re-expressed in the
    current base frame (odometry pose); :meth:`plan` plans to exactly the goal it is given. Both loops
    work so: :func:`dearllava.eval.episode.run_episode` (through :func:`dearllava.eval.stepper.replan`)
    and the robot runtime (:class:`dearllava.robot.runtime.AgentRuntime`).

    Re-grounding on the way follows ``reground`` (:class:`RegroundConfig`; default the agent's
    ``config.reground``); ``reground_every_m``, when given, sets its periodic rule (older callers).
    Every re-grounding is appended to :attr:`regroundings`. ``target_world`` is the point on the
    target behind the loop's first goal (``ProjectedGoal.target_point``): the gate compares points on
    the target, since each goal stands off its target towards where the robot was
    (``AgentConfig.goal_standoff_m``, ``goal_clearance``); None compares the goals themselves.
    ``footprint``: the robot's, for ``AgentConfig.goal_clearance`` at every re-grounding.
    """

    needs_observations = True
    moves_goal = True

    def __init__(self, agent: Agent, query: str, camera, T_base_camera, reground_every_m=None,
                 reground: RegroundConfig | None = None, target_world=None, footprint=None):
        self.agent = agent
        self.footprint = footprint
        self.kept_target = None if target_world is None else np.asarray(target_world, dtype=np.float64).copy()
        self.name = f"agent[{getattr(agent.planner, 'name', 'planner')}]"
        self.query = query
        self.camera = camera
        self.T_base_camera = np.asarray(T_base_camera, dtype=np.float64)
        policy = reground if reground is not None else getattr(getattr(agent, "config", None), "reground", None)
        policy = policy if policy is not None else RegroundConfig.off()
        if reground_every_m is not None:
            policy = replace(policy, every_m=float(reground_every_m))
        self.reground = policy
        self.reground_every_m = policy.every_m
        self.regroundings: list[GroundingOutcome] = []
        self.reset()

    def reset(self) -> None:
        self._last_xy, self._since_ground_m = None, 0.0
        self._ground_remaining_m: float | None = None  # remaining distance when the kept goal was last grounded

    # ------------------------------------------------------------------ re-grounding rules
    def goal_in_view(self, goal_world, pose, camera) -> bool:
        """Whether the world point ``goal_world`` projects into ``camera``'s image from ``pose``,
        ``view_margin`` of the width inside its left and right edges, in front of the camera."""
        if camera is None:
            return False
        from dearllava.geometry.frames import invert_transform, transform_points

        T_cw = invert_transform(pose.matrix() @ self.T_base_camera)
        p = transform_points(T_cw, np.asarray(goal_world, dtype=np.float64)[None])[0]
        if not p[2] > 0.1:
            return False
        uv, _ = camera.project(p[None])
        m = self.reground.view_margin * camera.width
        return bool(m <= uv[0, 0] <= camera.width - m)

    def reground_trigger(self, remaining_m: float, goal_world=None, pose=None, camera=None) -> str | None:
        """Which rule asks for a re-grounding now (``near<D`` / ``every``), or None.

        ``near<D``: ``remaining_m`` (to the kept goal) is below threshold D (the smallest one crossed),
        the last grounding was made beyond D, ``remaining_m >= min_remaining_m`` and the kept goal
        ``goal_world`` is in view from ``pose`` (checked when ``goal_world``, ``pose`` and ``camera`` are
        all given). ``every``: ``every_m`` driven since the last grounding.
        """
        r = self.reground
        if self._ground_remaining_m is None:
            self._ground_remaining_m = remaining_m  # the first grounding was made from here
        crossed = [d for d in r.near_m if remaining_m < d < self._ground_remaining_m]
        if crossed and remaining_m >= r.min_remaining_m and (
                goal_world is None or pose is None or camera is None or self.goal_in_view(goal_world, pose, camera)):
            return f"near<{min(crossed):g}"
        if r.every_m is not None and self._since_ground_m >= r.every_m:
            return "every"
        return None

    def consider(self, g: GroundingOutcome, goal_world) -> np.ndarray:
        """Apply the gate to a re-grounding ``g`` against the kept ``goal_world``: returns the goal to
        keep (``g``'s when taken, else ``goal_world``) and records the decision on ``g``. The jump is
        measured between points on the target (``g``'s and :attr:`kept_target`, when known)."""
        goal_world = np.asarray(goal_world, dtype=np.float64)
        if g.status != "found":
            g.decision = "kept"
            return goal_world
        ref = goal_world if self.kept_target is None else self.kept_target
        jump = float(np.hypot(*(g.goal.target_point[:2] - ref[:2])))
        g.jump_m = jump
        if self.reground.gate:
            g.gate_radius_m = self.reground.gate_radius(g.goal)
            if jump > g.gate_radius_m:
                g.decision = "rejected_jump"
                return goal_world
        g.decision = "accepted"
        self.kept_target = g.goal.target_point.copy()
        return g.goal.goal_world.copy()

    # ------------------------------------------------------------------ the loop's two calls
    def update_goal(self, goal_world, depth, rgb=None, camera=None, state=None, **kwargs) -> np.ndarray:
        """The world goal to plan to from ``state.pose``: the loop's kept ``goal_world`` or, when a
        re-grounding rule fires (RGB-D of this re-plan given), the re-grounded goal if the gate takes
        it. The loop keeps what this returns. Without a pose (no ``state``) the goal stays."""
        goal_world = np.asarray(goal_world, dtype=np.float64)
        pose = getattr(state, "pose", None)
        if pose is None:
            return goal_world
        xy = np.array([pose.x, pose.y])
        if self._last_xy is not None:
            self._since_ground_m += float(np.hypot(*(xy - self._last_xy)))
        self._last_xy = xy
        remaining = float(np.hypot(*(goal_world[:2] - xy)))
        cam = camera or self.camera
        trigger = self.reground_trigger(remaining, goal_world, pose, cam) if self.reground.enabled else None
        if trigger is not None and rgb is not None and depth is not None:
            g = self.agent.ground(rgb, depth, cam, pose.matrix(), self.T_base_camera,
                                  self.query, float(getattr(state, "time_s", 0.0)), keep_images=False,
                                  footprint=self.footprint)
            g.trigger, g.remaining_m = trigger, remaining
            goal_world = self.consider(g, goal_world)
            self.regroundings.append(g)
            self._since_ground_m = 0.0
            self._ground_remaining_m = remaining
        return goal_world

    def plan(self, depth, goal, rgb=None, camera=None, state=None, **kwargs) -> Plan:
        """Plan to ``goal`` (robot base frame, as given) with the ``planning`` adapter."""
        self.agent.use(PLANNING_ADAPTER)
        kwargs.setdefault("T_base_camera", self.T_base_camera)  # the camera's mounting (a refined plan reads it)
        return self.agent.planner.plan(depth, np.asarray(goal, dtype=np.float32), rgb=rgb, camera=camera,
                                       state=state, **kwargs)
