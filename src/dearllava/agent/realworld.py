"""The two-phase agent on the ``realworld`` suite's trials (``dearllava navigate --suite realworld``).

The trials (worlds, queries, starts facing the target) and the I/R/S/SR table come from
:mod:`dearllava.eval.suites_realworld`; :func:`run_realworld` drives the agent through each trial and
judges ``I`` against every entity the trial's query describes (:mod:`dearllava.agent.indicators`).
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

from dearllava.agent.indicators import resolve_target, trial_indicators
from dearllava.agent.trace import write_trace
from dearllava.eval.episode import EpisodeConfig
from dearllava.eval.evalworld import EvalWorld, open_world
from dearllava.eval.suites_realworld import (
    RealWorldTrial,
    realworld_trials,
    suite_title,
    summary_table,
    table_markdown,
)
from dearllava.models.grounding.mirror import NO_MIRROR
from dearllava.sim.robot import HunterSEConfig

log = logging.getLogger(__name__)

__all__ = ["run_realworld", "summary_table", "table_markdown"]


def run_realworld(agent, out_dir, trials: list[RealWorldTrial] | None = None, traces: bool = False,
                  image_scale: float = 0.5, suite: str = "realworld", follower=None) -> dict:
    """Run the agent on every trial of the agent suite ``suite`` (``realworld`` or ``realworld-check``,
    :data:`~dearllava.eval.suites_realworld.AGENT_SUITES`; ``trials`` replaces its list); write
    ``SUITE.json`` (per trial + table, and ``refine``: the plan refinement's settings, None when the
    agent drove the network's plans; ``follower``: the path follower's settings) and ``SUITE.md``.
    ``follower``: a :class:`~dearllava.control.follower.PurePursuitConfig` (None: its defaults, no reversing)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    trials = trials if trials is not None else realworld_trials(suite=suite)
    episode = EpisodeConfig(image_scale=image_scale, **({} if follower is None else {"follower": follower}))
    rows, envs = [], {}
    for i, tr in enumerate(trials):
        if tr.world not in envs:
            envs[tr.world] = EvalWorld(open_world(tr.world), spec=tr.world)
        env = envs[tr.world]
        # I counts any entity the query describes (two people at two desks: either); the trial's own
        # target only chose the start. A query the generator cannot write falls back to that target.
        targets = resolve_target(env.world, tr.query) or [env.world.entity(tr.target_id)]
        res = agent.run(env, tr.start, tr.query, HunterSEConfig(), episode, seed=i,
                        record_frames=traces)
        ind = trial_indicators(res, targets, world=env.world)
        rows.append({**tr.to_json(), **ind, "reason": res.status, "message": res.message,
                     "regroundings": [{k: g.to_dict()[k] for k in ("trigger", "status", "decision", "remaining_m",
                                                                  "jump_m", "gate_radius_m", "goal_uncertainty_m")}
                                      for g in res.groundings[1:]]})
        log.info("trial %d %s %s: %s", i, tr.world, tr.query, {k: ind[k] for k in ("I", "R", "S", "SR")})
        if traces:
            write_trace(res, env, out / f"trial_{i:02d}", ind, targets, tr.start)
    summary = summary_table(rows)
    refine = getattr(getattr(agent, "config", None), "refine", None)
    projection = getattr(getattr(agent, "config", None), "projection", None)
    record = {"summary": summary, "refine": None if refine is None else dataclasses.asdict(refine),
              "projection": None if projection is None else dataclasses.asdict(projection),
              "mirror": dataclasses.asdict(getattr(getattr(agent, "config", None), "mirror", NO_MIRROR)),
              "goal_clearance": bool(getattr(getattr(agent, "config", None), "goal_clearance", False)),
              "mirror_plans": None if (mp := getattr(getattr(agent, "config", None), "mirror_plans", None)) is None
              else dataclasses.asdict(mp),
              "follower": dataclasses.asdict(episode.follower), "trials": rows}
    (out / f"{suite}.json").write_text(json.dumps(record, indent=1, default=float) + "\n")
    (out / f"{suite}.md").write_text(table_markdown(summary, title=suite_title(suite)))
    return summary
