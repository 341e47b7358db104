"""Closed-loop evaluation that steps N episodes in lock step and plans them in one batched call.

:func:`run_batched` keeps up to ``batch_size`` episodes (:class:`~dearllava.eval.stepper.EpisodeStepper`)
active. Each round, every active episode drives until its next plan is due; their requests are
stacked (``depth [B, H, W]``, ``goal [B, 3]``, ``rgb [B, H, W, 3]``) and planned by one
``planner.plan`` call, and row ``i`` of the batched :class:`~dearllava.planning.Plan` goes back to
episode ``i``. An episode that ends drops out and the next waiting one takes its slot, so the batch
stays full until the queue runs dry.

Results equal the sequential loop's (:func:`dearllava.eval.episode.run_episode`): both drive the
same stepper and settle the same answers (a request planned alone goes through the same re-plan step,
:func:`dearllava.eval.stepper.replan`), every episode has its own seed and follower, and a batched planner computes each row
from that row's inputs only (:class:`~dearllava.models.inference.ModulePlanner` in eval mode). On
the CPU the batched call also runs under :func:`dearllava.models.batch_invariant.batch_invariant`,
so each row is rounded exactly as a call with that row alone (without it, kernels that change with
the batch size differ by ~1e-7, which the closed loop amplifies into other paths within a few hundred
steps). On a GPU batched kernels round differently from single ones: there the batched results
equal the sequential ones only statistically. ``latencies_s`` of a batched episode hold its share
of each call's wall time (call time / rows), so the report's latency column is the planner's time
per plan.

Batching is used for planners that say so (``batch_planning = True``: the checkpoint planners) and
do not move the goal (``moves_goal``: the agent's re-grounding planner runs one request at a time).
Others (``oracle``, ``straight``, ``lossopt``, test planners) keep per-episode state between calls or
read the privileged ``state``, so they run one episode at a time through the same loop, with one
re-plan step per request as in the sequential run. A batched call that raises, or returns
something other than a ``Plan`` with one row per request, is redone request by request, so every
episode ends as it would alone (e.g. ``planner_error`` with its own message).
"""

from __future__ import annotations

import contextlib
import logging
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

import numpy as np

from dearllava.errors import ConfigError
from dearllava.eval.episode_types import EpisodeResult
from dearllava.eval.stepper import EpisodeStepper, PlanAnswer, PlanRequest, moves_goal, replan
from dearllava.planning import Plan

log = logging.getLogger(__name__)


def supports_batch(planner) -> bool:
    """True when ``planner.plan`` takes ``[B, H, W]`` depth and ``[B, 3]`` goals and holds no
    per-episode state (its ``batch_planning`` attribute), and never moves the goal (``moves_goal``:
    its re-plan step is more than one ``plan`` call)."""
    return bool(getattr(planner, "batch_planning", False)) and not moves_goal(planner)


def _invariant_mode(planner):
    """:func:`dearllava.models.batch_invariant.batch_invariant` for a planner that runs torch on the
    CPU (its ``device``; a planner without one counts as CPU), else a no-op context."""
    device = getattr(planner, "device", "cpu")
    if "torch" not in sys.modules or getattr(device, "type", str(device).partition(":")[0]) != "cpu":
        return contextlib.nullcontext()
    from dearllava.models.batch_invariant import batch_invariant

    return batch_invariant()


def _batch_key(req: PlanRequest):
    if req.depth is None:
        return None
    rgb = req.kwargs.get("rgb")
    return (tuple(req.depth.shape), None if rgb is None else tuple(np.shape(rgb)), id(req.kwargs.get("camera")))


def plan_requests(planner, requests: list[PlanRequest], batched: bool = True) -> list[PlanAnswer]:
    """Plan ``requests``: one :class:`~dearllava.eval.stepper.PlanAnswer` per request, in order.

    With ``batched`` (and a planner that :func:`supports_batch`), requests with images of one size
    are stacked into one call (``state`` is not passed: batched planners do not read it); otherwise,
    and as the fallback of a failed batched call, the re-plan step (:func:`~dearllava.eval.stepper.replan`)
    per request with its own keywords.
    """
    out: list[PlanAnswer | None] = [None] * len(requests)
    groups: dict[Any, list[int]] = {}
    for i, req in enumerate(requests):
        key = _batch_key(req) if batched and supports_batch(planner) else None
        if key is None:
            out[i] = replan(planner, req)
        else:
            groups.setdefault(key, []).append(i)
    for idx in groups.values():
        rows = _plan_stacked(planner, [requests[i] for i in idx]) if len(idx) > 1 else None
        if rows is None:
            for i in idx:
                out[i] = replan(planner, requests[i])
        else:
            for i, row in zip(idx, rows):
                out[i] = row
    return out  # type: ignore[return-value]


def _plan_stacked(planner, reqs: list[PlanRequest]) -> list[PlanAnswer] | None:
    """One batched call for ``reqs`` (same image size); None when it raised or returned a plan that
    is not one row per request (the caller then plans them one by one)."""
    b = len(reqs)
    kwargs: dict = {}
    if all(r.kwargs.get("rgb") is not None for r in reqs):
        kwargs["rgb"] = np.stack([np.asarray(r.kwargs["rgb"]) for r in reqs])
    for key in ("camera", "T_base_camera", "footprint"):  # one camera and robot for every episode of a run
        if reqs[0].kwargs.get(key) is not None:
            kwargs[key] = reqs[0].kwargs[key]
    depth = np.stack([np.asarray(r.depth) for r in reqs])
    goal = np.stack([np.asarray(r.goal, dtype=np.float32).reshape(3) for r in reqs])
    tic = time.perf_counter()
    try:
        with _invariant_mode(planner):
            plan = planner.plan(depth, goal, **kwargs)
    except Exception as exc:  # noqa: BLE001 - redone one by one, each episode gets its own error
        log.debug("batched plan of %d requests raised %s; planning them one by one", b, exc)
        return None
    share = (time.perf_counter() - tic) / b
    if not (isinstance(plan, Plan) and plan.trajectory.ndim == 3 and plan.trajectory.shape[0] == b
            and plan.keypoints.shape[:1] == (b,) and plan.fear.shape == (b,)):
        log.warning("planner %s returned no plan of %d rows for a batch; planning one by one",
                    getattr(planner, "name", type(planner).__name__), b)
        return None
    return [PlanAnswer(plan[i], None, share, req.goal_world) for i, req in enumerate(reqs)]


def run_batched(
    jobs: Iterable[tuple[Any, Callable[[], EpisodeStepper]]],
    planner,
    batch_size: int,
) -> Iterator[tuple[Any, EpisodeResult, float]]:
    """Run episodes in lock step, ``batch_size`` at a time; yield ``(key, result, wall_s)`` as each ends.

    Args:
        jobs: ``(key, make)`` per episode, in order; ``make()`` builds its :class:`EpisodeStepper`
            (called when the episode takes a slot, so its planner ``reset`` and start happen then).
        planner: the planner (one object for all episodes; see module doc for which ones batch).
        batch_size: episodes planned together (>= 1; 1 = the sequential loop).

    ``wall_s``: seconds from the episode taking its slot to its end (shared with the others in the batch).
    """
    if batch_size < 1:
        raise ConfigError(f"batch size must be >= 1, got {batch_size}")
    batched = supports_batch(planner)
    if not batched and batch_size > 1:
        log.info("planner %s plans one episode at a time (no batched planning); running episodes sequentially",
                 getattr(planner, "name", type(planner).__name__))
        batch_size = 1
    queue = iter(jobs)
    active: list[tuple[Any, EpisodeStepper, float, PlanRequest]] = []
    exhausted = False
    while True:
        while not exhausted and len(active) < batch_size:
            job = next(queue, None)
            if job is None:
                exhausted = True
                break
            key, make = job
            tic = time.perf_counter()
            episode = make()
            req = episode.request()
            if req is None:
                yield key, episode.result(), time.perf_counter() - tic
            else:
                active.append((key, episode, tic, req))
        if not active:
            return
        answers = plan_requests(planner, [a[3] for a in active], batched=batched)
        still = []
        for (key, episode, tic, _), answer in zip(active, answers):
            episode.settle(answer)
            req = episode.request()
            if req is None:
                yield key, episode.result(), time.perf_counter() - tic
            else:
                still.append((key, episode, tic, req))
        active = still
