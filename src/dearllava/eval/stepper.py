"""One closed-loop episode as a state machine that asks for plans, and the re-plan step that answers.

:class:`EpisodeStepper` holds the rules of :mod:`dearllava.eval.episode` (re-planning schedule,
plan checks, fear stop, collision and success tests, time and plan budgets, the goal it follows) and
nothing about how a plan is obtained; :func:`replan` is the one re-plan step (re-grounding for a
``moves_goal`` planner, then ``planner.plan``). Both loops drive them:

* :func:`dearllava.eval.episode.run_episode` (sequential): ``request()`` -> ``replan(planner, request)``
  -> ``settle(answer)`` until ``request()`` returns None;
* :func:`dearllava.eval.batched.run_batched` (lock step): the requests of N episodes are planned in
  one batched call and each episode settles its own row (planners that batch never move the goal;
  the others go through :func:`replan` one request at a time).

So an episode's course depends only on the answers it is given, never on which loop ran it::

    ep = EpisodeStepper(env, start, goal, planner, robot, config)
    while (req := ep.request()) is not None:
        ep.settle(replan(planner, req))
    result = ep.result()

World frame, metres, seconds; the request's ``goal`` is in the robot base frame at planning time,
its ``goal_world`` in the world frame.
"""

from __future__ import annotations

import math
import time
import traceback
from dataclasses import dataclass, replace

import numpy as np

from dearllava.control.follower import PurePursuit
from dearllava.control.loop import replan_due
from dearllava.errors import ConfigError
from dearllava.eval.episode_types import EpisodeConfig, EpisodeResult, ObservationSource, PlannerState
from dearllava.eval.metrics import episode_spl
from dearllava.planning import check_plan
from dearllava.sim.robot import RobotConfig, RobotState, make_robot


@dataclass
class PlanRequest:
    """What one planning call of an episode gets: ``planner.plan(depth, goal, **kwargs)``.

    Attributes:
        depth: float32 metres ``[H, W]`` (None when the planner needs no observations and no frames
            are recorded).
        goal: float32 ``[3]``, ``goal_world`` in the robot base frame at planning time (m).
        kwargs: ``state`` (:class:`PlannerState`: the pose, ``goal_world``, ...), and with observations
            ``rgb`` (uint8 ``[H, W, 3]``), ``camera``, ``T_base_camera`` (its 4x4 mounting on the base) and
            ``footprint`` (the robot's).
        goal_world: float64 ``[3]``, the goal the plan is asked for (world frame, m).
    """

    depth: np.ndarray | None
    goal: np.ndarray
    kwargs: dict
    goal_world: np.ndarray

    @property
    def pose(self) -> RobotState:
        """The robot pose the request was made from (world frame)."""
        return self.kwargs["state"].pose

    def toward(self, goal_world) -> PlanRequest:
        """This request for another world goal (same pose, images and time): ``goal`` re-expressed in
        the base frame, ``state.goal_world`` and ``goal_world`` replaced."""
        goal_world = np.asarray(goal_world, dtype=np.float64).reshape(-1)[:3].copy()
        kwargs = dict(self.kwargs, state=replace(self.kwargs["state"], goal_world=goal_world.copy()))
        return PlanRequest(self.depth, base_goal(self.pose, goal_world), kwargs, goal_world)


@dataclass
class PlanAnswer:
    """What the re-plan step gives back for one :class:`PlanRequest`.

    Attributes:
        plan: the :class:`~dearllava.planning.Plan` (None when the planner raised).
        error: the exception the planner raised (None when it returned a plan).
        latency_s: the planner's wall time for it (s; re-grounding included).
        goal_world: float64 ``[3]``, the world goal the plan was made for: the request's own, or the
            one a ``moves_goal`` planner's re-grounding moved it to. The episode follows it from now on.
    """

    plan: object
    error: BaseException | None
    latency_s: float
    goal_world: np.ndarray


def base_goal(pose: RobotState, goal_world: np.ndarray) -> np.ndarray:
    """``goal_world [3]`` in ``pose``'s base frame, float32 (what planners get as ``goal``)."""
    return pose.to_base(goal_world[None])[0].astype(np.float32)


def moves_goal(planner) -> bool:
    """True for a planner that may move the episode's goal (re-grounding): its ``moves_goal``
    attribute; such a planner has ``update_goal(goal_world, depth, rgb=, camera=, state=)``."""
    return bool(getattr(planner, "moves_goal", False))


def replan(planner, request: PlanRequest) -> PlanAnswer:
    """The re-plan step for one request: the goal (a ``moves_goal`` planner may move it, e.g. by
    grounding its target again in ``request``'s images), then ``planner.plan`` toward that goal.

    Never raises: a planner that raises gives an answer with ``error`` set (the episode then ends as
    ``planner_error``). ``latency_s`` covers both calls.
    """
    tic = time.perf_counter()
    goal_world = request.goal_world
    try:
        if moves_goal(planner):
            goal_world = np.asarray(planner.update_goal(request.goal_world, request.depth, **request.kwargs),
                                    dtype=np.float64).reshape(-1)[:3].copy()
            request = request.toward(goal_world)
        plan = planner.plan(request.depth, request.goal, **request.kwargs)
    except Exception as exc:  # noqa: BLE001 - any planner failure ends this episode only
        return PlanAnswer(None, exc, time.perf_counter() - tic, goal_world)
    return PlanAnswer(plan, None, time.perf_counter() - tic, goal_world)


class EpisodeStepper:
    """The episode loop of :func:`~dearllava.eval.episode.run_episode`, split at its planning calls.

    Arguments as :func:`~dearllava.eval.episode.run_episode` (``planner`` is only used for its
    ``needs_observations`` flag and its ``reset()``, called once here at the episode start).

    * :meth:`request` drives the robot until a plan is due and returns the :class:`PlanRequest`
      (the same one again until it is answered), or None once the episode has ended;
    * :meth:`settle` takes the :class:`PlanAnswer` of the re-plan step (:func:`replan`): the goal
      it was planned to becomes :attr:`goal`, then its plan is followed (:meth:`answer`) or its
      error ends the episode as ``planner_error`` (:meth:`fail`);
    * :meth:`result` is the :class:`EpisodeResult` once :attr:`done`.

    :attr:`goal` (float64 ``[3]``, world frame) is the goal the episode follows and stops at.
    """

    def __init__(
        self,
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
    ) -> None:
        self.config = config = config or EpisodeConfig()
        start = start if isinstance(start, RobotState) else RobotState(*map(float, start))
        goal = np.asarray(goal, dtype=np.float64).reshape(-1)
        if goal.shape[0] == 2:
            goal = np.append(goal, 0.0)
        if shortest_m is None:
            shortest_m = env.shortest_path(start.as_array()[:2], goal[:2], robot.geodesic_radius)
        self.env, self.robot, self.seed, self.goal = env, robot, seed, goal
        self.shortest_m = float(shortest_m)
        self.time_limit = config.time_limit_s
        if self.time_limit is None:
            self.time_limit = config.time_base_s + config.time_per_metre_s * self.shortest_m
        self.record_frames = record_frames
        self.render = bool(getattr(planner, "needs_observations", True)) or record_frames
        if self.render and observations is None:
            observations = ObservationSource(env, config)
        self.observations = observations
        if hasattr(planner, "reset"):
            planner.reset()

        self.bot = make_robot(robot, RobotState(start.x, start.y, start.yaw))
        self.follower = PurePursuit(robot, config.follower)
        self.footprint = robot.footprint
        self.t = 0.0
        self.driven = 0.0
        self.since_plan_m = math.inf
        self.since_plan_s = math.inf
        self.path = [np.array([start.x, start.y])]
        self.plans: list[np.ndarray] = []
        self.frames: list = []
        self.latencies: list[float] = []
        self.fear_max = 0.0
        self.reason: str | None = None
        self.message = ""
        self._pending: PlanRequest | None = None
        self._bar = None
        if progress:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=round(self.shortest_m, 1), unit="m", desc="driving",
                             bar_format="{l_bar}{bar}| {n:.1f}/{total} m")
        if self._near_goal(self.bot.state):
            self._end("success")

    # ------------------------------------------------------------------ state
    @property
    def done(self) -> bool:
        """True once the episode has ended (:attr:`reason` is set)."""
        return self.reason is not None

    def _near_goal(self, s: RobotState) -> bool:
        return math.hypot(s.x - self.goal[0], s.y - self.goal[1]) <= self.config.success_radius

    def _end(self, reason: str, message: str = "") -> None:
        self.reason, self.message = reason, message
        self._pending = None
        if self._bar is not None:
            self._bar.set_postfix_str(reason)
            self._bar.close()
            self._bar = None

    # ------------------------------------------------------------------ loop
    def request(self) -> PlanRequest | None:
        """Drive until a plan is due (its request) or the episode ends (None)."""
        if self._pending is not None:
            return self._pending
        config = self.config
        while not self.done:
            if self.t > self.time_limit:
                self._end("timeout", f"time budget {self.time_limit:.1f} s used up")
                break
            if replan_due(self.since_plan_m, self.since_plan_s, self.follower.finished, config.replan_distance,
                          config.replan_interval_s):
                if len(self.latencies) >= config.max_plans:
                    self._end("timeout", f"plan budget {config.max_plans} used up")
                    break
                self._pending = self._make_request(self.bot.state)
                return self._pending
            self._drive()
        return None

    def _make_request(self, s: RobotState) -> PlanRequest:
        kwargs = {"state": PlannerState(s, self.goal.copy(), self.t, self.env, self.robot, self.seed)}
        depth = None
        if self.render:
            frame = self.observations.render(s, self.t)
            depth = frame.depth
            kwargs.update(rgb=frame.rgb, camera=self.observations.camera,
                          T_base_camera=self.observations.renderer.T_base_camera, footprint=self.robot.footprint)
            if self.record_frames:
                self.frames.append((frame, RobotState(s.x, s.y, s.yaw), len(self.path) - 1))
        return PlanRequest(depth, base_goal(s, self.goal), kwargs, self.goal.copy())

    def _take_pending(self) -> PlanRequest:
        if self._pending is None:
            raise ConfigError("EpisodeStepper: no plan was requested (call request() first)")
        req, self._pending = self._pending, None
        return req

    def settle(self, answer: PlanAnswer) -> None:
        """The re-plan step's answer to the pending request: from now on the episode follows
        ``answer.goal_world`` (moved by re-grounding, or the request's own); then the plan is
        followed (:meth:`answer`) or the planner's error ends the episode (:meth:`fail`)."""
        if self._pending is None:
            raise ConfigError("EpisodeStepper: no plan was requested (call request() first)")
        self.goal = np.asarray(answer.goal_world, dtype=np.float64).reshape(-1)[:3].copy()
        if answer.error is not None:
            self.fail(answer.error, answer.latency_s)
        else:
            self.answer(answer.plan, answer.latency_s)

    def answer(self, plan, latency_s: float) -> None:
        """The plan for the pending request (took ``latency_s`` seconds of planner wall time): it is
        checked (invalid plan, fear stop), handed to the follower, and the robot drives one step."""
        req = self._take_pending()
        self.latencies.append(float(latency_s))
        problem = check_plan(plan)
        if problem:
            self._end("invalid_plan", problem)
            return
        fear = float(plan.fear[0])
        self.fear_max = max(self.fear_max, fear)
        if fear > self.config.fear_threshold:
            self._end("fear_stop", f"collision probability {fear:.2f} > {self.config.fear_threshold}")
            return
        self.follower.set_trajectory(plan.trajectory[0], req.kwargs["state"].pose)
        if (len(self.latencies) - 1) % max(self.config.record_plans_every, 1) == 0:
            self.plans.append(self.follower.path.copy())
        self.since_plan_m, self.since_plan_s = 0.0, 0.0
        self._drive()

    def fail(self, exc: BaseException, latency_s: float) -> None:
        """The planner raised ``exc`` on the pending request: the episode ends as ``planner_error``
        (message: type, text and the innermost frame)."""
        self._take_pending()
        self.latencies.append(float(latency_s))
        message = f"{type(exc).__name__}: {exc}"
        last = traceback.extract_tb(exc.__traceback__)[-1:]
        if last:
            message += f" (at {last[0].filename}:{last[0].lineno})"
        self._end("planner_error", message)

    def _drive(self) -> None:
        """One integration step ``dt`` under the follower's command; collision and success tests."""
        config = self.config
        cmd = self.follower.command(self.bot.state, self.goal[:2])
        prev = self.bot.state
        new = self.bot.step(cmd, config.dt)
        self.t += config.dt
        self.since_plan_s += config.dt
        ds = math.hypot(new.x - prev.x, new.y - prev.y)
        self.driven += ds
        self.since_plan_m += ds
        self.path.append(np.array([new.x, new.y]))
        if self._bar is not None:
            self._bar.update(ds)
        if self.env.checker.collides(new, self.footprint, self.t):
            self._end("collision", f"footprint hit an obstacle at ({new.x:.2f}, {new.y:.2f})")
        elif self._near_goal(new):
            self._end("success")

    # ------------------------------------------------------------------ outcome
    def result(self) -> EpisodeResult:
        """The :class:`EpisodeResult` of the ended episode."""
        if not self.done:
            raise ConfigError("EpisodeStepper.result(): the episode has not ended (call request() until None)")
        success = self.reason == "success"
        final = self.bot.state
        return EpisodeResult(
            success=success,
            reason=self.reason,
            message=self.message,
            shortest_m=self.shortest_m,
            driven_m=float(self.driven),
            spl=episode_spl(success, self.shortest_m, float(self.driven)) if self.shortest_m > 0 else float(success),
            time_s=float(self.t),
            num_plans=len(self.latencies),
            latencies_s=self.latencies,
            fear_max=self.fear_max,
            driven_path=np.asarray(self.path),
            plans=self.plans,
            final_pose=(final.x, final.y, final.yaw),
            frames=self.frames,
            goal_world=self.goal.copy(),
        )
