"""The agent's first grounding of each delivery trial of an agent suite, under other phrasings of the query.

    python scripts/grounding_phrasings.py [--suite realworld] [--out FILE.json] "person sitting at the desk" "person" ...

For every trial of the suite whose use case is delivery, the start view is rendered once and grounded with each
phrasing, as the agent grounds (shipped adapters, the agent's default views and projection). A grounding identifies
the target as ``I`` does (:func:`dearllava.agent.indicators.trial_indicators`: IoU >= 0.5 with a target that the
trial's own query describes, and its point within 1 m of it). Prints one row per trial (``I`` or ``-``, then the
class of the entity nearest to the grounded point, ``*`` where it is a target) and the count per phrasing.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from dearllava.agent.agent import Agent
from dearllava.agent.indicators import nearest_entity, resolve_target, true_box
from dearllava.eval.episode import EpisodeConfig, ObservationSource
from dearllava.eval.evalworld import EvalWorld, open_world
from dearllava.eval.suites_realworld import realworld_trials
from dearllava.models.grounding.answer import iou
from dearllava.sim.robot import HunterSEConfig, RobotState

SHIPPED = Path("src/dearllava/assets/checkpoints")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("queries", nargs="+")
    ap.add_argument("--suite", default="realworld", choices=("realworld", "realworld-check"))
    ap.add_argument("--use-case", default="Delivery", help="trials whose use case contains this (Delivery)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    agent = Agent.from_checkpoints(SHIPPED / "planning", SHIPPED / "grounding")
    footprint = HunterSEConfig().footprint
    envs, rows = {}, []
    for tr in realworld_trials(suite=args.suite):
        if args.use_case not in tr.use_case:
            continue
        env = envs.setdefault(tr.world, EvalWorld(open_world(tr.world), spec=tr.world))
        targets = resolve_target(env.world, tr.query) or [env.world.entity(tr.target_id)]
        obs = ObservationSource(env, EpisodeConfig(image_scale=0.5))
        s0 = RobotState(*map(float, tr.start))
        frame = obs.render(s0, 0.0)
        row = {"world": tr.world, "query": tr.query, "answers": {}}
        for q in args.queries:
            g = agent.ground(frame.rgb, frame.depth, obs.camera, s0.matrix(), obs.renderer.T_base_camera, q, 0.0,
                             footprint=footprint)
            hit, near = False, None
            if g.status == "found":
                for t in targets:
                    box = true_box(frame.instance, t.id)
                    err = float(np.linalg.norm(g.goal.target_point - t.position_at(0.0)))
                    hit = hit or (box is not None and iou(g.answer.box, box) >= 0.5 and err <= 1.0)
                near = nearest_entity(env.world, g.goal.target_point[:2], targets=targets)
            row["answers"][q] = {"status": g.status, "I": hit, "nearest": near and near["cls"],
                                 "nearest_is_target": bool(near and near["is_target"])}
        rows.append(row)
        print(tr.world, " ".join(f"{'I' if a['I'] else '-'}:{a['nearest'] or a['status']}"
                                 f"{'*' if a['nearest_is_target'] else ''}" for a in row["answers"].values()), flush=True)
    counts = {q: sum(r["answers"][q]["I"] for r in rows) for q in args.queries}
    print(len(rows), "trials;", {q: f"{v}/{len(rows)}" for q, v in counts.items()})
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"suite": args.suite, "trials": rows, "identified": counts}, indent=1))


if __name__ == "__main__":
    main()
