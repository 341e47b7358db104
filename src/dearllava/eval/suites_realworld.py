"""Suite ``realworld``: the paper's real-world trials (Table "Summary of Real-World Experiments") in simulation.

* Scenario A, last-mile delivery: ``office`` worlds (obstacle density ~0.45, static clutter), a
  person sitting at a desk, query ``"person sitting at the desk"`` (level 1), 20 trials.
* Scenario B, first-aid response: ``campus`` worlds, the injured person lying next to a bench among
  standing and walking bystanders, query ``"injured person"`` (level 2), 15 trials.

World seeds are >= 1000 (reserved for evaluation, see :mod:`dearllava.eval.suites`). Suite
``realworld-check`` (:data:`AGENT_SUITES`) is the same protocol with twice the trials (40 + 30) in other
worlds (seeds from 1100 on): it decides between candidate adapters, so that a one-trial difference on
the 35 reported trials does not decide alone, and ``realworld`` stays a report. Every start
is a free pose (footprint clear of obstacles and people) from which the target is clearly visible
in the robot camera (:func:`start_facing`), 2.5-8 m away.

:func:`realworld_trials` lists the trials; :func:`realworld_suite` (registered as ``realworld`` in
:mod:`dearllava.eval.suites`) turns them into plain :class:`~dearllava.eval.scenario.Scenario` objects
whose goal is the target's true position (for planner-only runs with ``dearllava eval``);
:func:`summary_table` / :func:`table_markdown` make the I/R/S/SR table. The agent's run of the trials
is :func:`dearllava.agent.realworld.run_realworld` (``dearllava navigate --suite realworld``): ``I`` is
judged against every entity the trial's query describes (:mod:`dearllava.agent.indicators`). This
module never imports the agent (imports run agent -> eval).
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass

import numpy as np

from dearllava.errors import WorldError
from dearllava.eval.scenario import EpisodeSpec, Scenario
from dearllava.eval.seeds import EVAL_SEED_MIN

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class UseCase:
    """One row of the table: ``trials`` trials in ``family`` worlds, target chosen by ``select``."""

    name: str
    family: str
    query: str
    trials: int
    level: int


DELIVERY = UseCase("Last-Mile Delivery", "office", "person sitting at the desk", 20, 1)
FIRST_AID = UseCase("First-Aid Response", "campus", "injured person", 15, 2)
USE_CASES = (DELIVERY, FIRST_AID)


@dataclass
class RealWorldTrial:
    """One trial: world spec, query, true target id, start pose ``(x, y, yaw)`` (world, m, rad)."""

    use_case: str
    world: str
    query: str
    target_id: int
    start: tuple[float, float, float]
    level: int

    def to_json(self) -> dict:
        return asdict(self)


def start_facing(env, target, seed: int, min_distance: float = 2.5, max_distance: float = 8.0):
    """A start ``(x, y, yaw)`` from which ``target`` is clearly visible in the episode camera and the
    Hunter SE footprint is collision-free. Raises :class:`WorldError` when none is found."""
    from dearllava.geometry.camera import IPLANNER_SIM_CAMERA
    from dearllava.geometry.frames import matrix_to_se2
    from dearllava.sim.grounding_samples import ViewSampler, ViewSampling
    from dearllava.sim.robot import HunterSEConfig, RobotState

    sampler = ViewSampler(env.world, IPLANNER_SIM_CAMERA,
                          ViewSampling(min_distance=min_distance, max_distance=max_distance, yaw_jitter_frac=0.3,
                                       clearance=0.5, tries=60))
    rng = np.random.default_rng(seed)
    robot = HunterSEConfig()
    # clearance 0.5 m pre-filters positions (the office's narrow aisles leave few at 0.65 m); the exact
    # footprint check below rejects the views whose rotated rectangle would touch something.
    for _ in range(10):
        got = sampler.sample(target, rng, 0.0)
        if got is None:
            continue
        x, y, yaw = matrix_to_se2(got[0])
        s = RobotState(float(x), float(y), float(yaw))
        if not env.start_collides(s, robot):
            return (float(x), float(y), float(yaw))
    raise WorldError(f"no start that sees {target.description or target.cls!r} in {env.spec}")


def _targets(world, case: UseCase) -> list:
    from dearllava.sim.grounding_queries import resolve_target

    return resolve_target(world, case.query)


@dataclass(frozen=True)
class AgentSuite:
    """A list of agent trials: the use cases' trial counts times ``scale``, in worlds ``family:SEED`` with
    ``SEED = EVAL_SEED_MIN + seed_offset + k``, ``k < max_worlds``."""

    seed_offset: int = 0
    scale: int = 1
    max_worlds: int = 60


#: The agent suites (``dearllava navigate --suite NAME``): ``realworld`` (35 trials, seeds 1000-1059, the
#: reported table) and ``realworld-check`` (70 trials, seeds 1100-1199, for choosing between adapters).
AGENT_SUITES = {"realworld": AgentSuite(), "realworld-check": AgentSuite(seed_offset=100, scale=2, max_worlds=100)}


def realworld_trials(cases=USE_CASES, max_worlds: int | None = None, suite: str = "realworld") -> list[RealWorldTrial]:
    """Deterministic trial list of the agent suite ``suite`` (:data:`AGENT_SUITES`): worlds
    ``family:1000, 1001, ...`` for ``realworld``; each world contributes up to two entities the query
    describes (one per world for first aid, up to two for delivery), each the target a trial's start
    faces. ``max_worlds`` overrides the suite's."""
    from dearllava.eval.evalworld import EvalWorld, open_world

    if suite not in AGENT_SUITES:
        raise WorldError(f"unknown agent suite {suite!r} (have {', '.join(AGENT_SUITES)})")
    spec_of = AGENT_SUITES[suite]
    max_worlds = spec_of.max_worlds if max_worlds is None else max_worlds
    trials: list[RealWorldTrial] = []
    for case in cases:
        got, wanted = 0, case.trials * spec_of.scale
        for k in range(max_worlds):
            if got >= wanted:
                break
            spec = f"{case.family}:{EVAL_SEED_MIN + spec_of.seed_offset + k}"
            world = open_world(spec)
            targets = _targets(world, case)
            if not targets:
                continue
            env = EvalWorld(world, spec=spec)
            # with two sitting people each is a trial's start target in turn; I counts either of them,
            # as the query describes both (run_realworld)
            for t in targets[:2]:
                if got >= wanted:
                    break
                try:
                    start = start_facing(env, t, seed=EVAL_SEED_MIN + spec_of.seed_offset + k * 7 + t.id)
                except WorldError as exc:
                    log.info("skipping %s target %d: %s", spec, t.id, exc)
                    continue
                trials.append(RealWorldTrial(case.name, spec, case.query, int(t.id), start, case.level))
                got += 1
        if got < wanted:
            raise WorldError(f"{suite} suite: only {got} of {wanted} '{case.name}' trials found")
    return trials


def realworld_suite() -> list[Scenario]:
    """The trials as scenarios (one per use case and world; goal = true target position)."""
    from dearllava.eval.evalworld import open_world

    by_key: dict[tuple[str, str], Scenario] = {}
    for tr in realworld_trials():
        key = (tr.use_case, tr.world)
        if key not in by_key:
            sc = Scenario(name=f"{tr.use_case.split()[0].lower()}-{tr.world.replace(':', '-')}", world=tr.world,
                          episodes=[], meta={"use_case": tr.use_case, "trials": []})
            sc.world_object = open_world(tr.world)
            by_key[key] = sc
        sc = by_key[key]
        goal = sc.world_object.entity(tr.target_id).position_at(0.0)
        sc.episodes.append(EpisodeSpec(tr.start, tuple(float(v) for v in goal)))
        sc.meta["trials"].append(tr.to_json())
    return list(by_key.values())


def summary_table(rows: list[dict]) -> dict:
    """Per use case raw counts of I, R, S, SR plus the total row (SR also as a rate)."""
    table = {}
    for case in dict.fromkeys(r["use_case"] for r in rows):
        rs = [r for r in rows if r["use_case"] == case]
        table[case] = {"trials": len(rs), **{k: sum(bool(r[k]) for r in rs) for k in ("I", "R", "S", "SR")}}
    tot = {"trials": sum(v["trials"] for v in table.values())}
    for k in ("I", "R", "S", "SR"):
        tot[k] = sum(v[k] for v in table.values())
    tot["SR_rate"] = tot["SR"] / tot["trials"] if tot["trials"] else 0.0
    return {"use_cases": table, "total": tot}


def suite_title(suite: str) -> str:
    """The table title of an agent suite's results."""
    base = "Real-world-style trials in simulation"
    return base if suite == "realworld" else f"{base} (`{suite}`)"


def table_markdown(summary: dict, title: str = "Real-world-style trials in simulation") -> str:
    lines = [f"### {title}", "", "| Use Case | Trials | I | R | S | SR |", "|---|---:|---:|---:|---:|---:|"]
    for case, v in summary["use_cases"].items():
        lines.append(f"| {case} | {v['trials']} | {v['I']} | {v['R']} | {v['S']} | {v['SR']} |")
    t = summary["total"]
    lines.append(f"| **Total / Avg.** | **{t['trials']}** | **{t['I']}** | **{t['R']}** | **{t['S']}** | "
                 f"**{100 * t['SR_rate']:.1f}%** |")
    lines += ["", ("I: target grounded (IoU >= 0.5 with an entity the query describes and projected within 1.0 m "
                   "of it), R: stopped within 0.8 m of the goal, S: no footprint contact with obstacles or people, "
                   "SR = I and R and S.")]
    return "\n".join(lines) + "\n"
