"""Agent benchmark: cost of switching adapters (peft set_adapter) vs one grounding / planning call.

Builds the tiny backbone with a fresh ``planning`` VLM planner and a ``grounding`` adapter (random
LoRA weights: timings do not depend on training), then measures on one 640x360 RGB-D frame:

* ``switch``: ``backbone.use(name)`` alternating planning <-> grounding (median over N switches);
* ``ground``: one greedy grounding generation (prompt + up to 12 new tokens);
* ``plan``: one planning forward pass through ``ModulePlanner``.

Usage: ``python benchmarks/bench_agent.py [--repeats 20] [--out results.json]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import torch


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    torch.set_num_threads(max(1, torch.get_num_threads()))

    from dearllava.models.grounding.adapter import add_grounding_adapter
    from dearllava.models.grounding.inference import Grounder
    from dearllava.models.inference import ModulePlanner
    from dearllava.models.vlm.planner import VLMPlanner, VLMPlannerConfig

    vlm = VLMPlanner(VLMPlannerConfig(backbone="tiny"))
    bb = vlm.backbone
    add_grounding_adapter(bb)
    bb.model.eval()
    planner = ModulePlanner(vlm, "vlm")
    grounder = Grounder(bb)
    rng = np.random.default_rng(0)
    rgb = (rng.random((360, 640, 3)) * 255).astype(np.uint8)
    depth = rng.uniform(0.5, 8.0, (360, 640)).astype(np.float32)
    goal = np.array([4.0, 0.5, 0.0], np.float32)

    switch = []
    for k in range(2 * args.repeats):
        name = "grounding" if k % 2 == 0 else "planning"
        t = time.perf_counter()
        bb.use(name)
        switch.append(time.perf_counter() - t)
    ground, plan = [], []
    grounder.ground(rgb, "injured person")  # warm-up
    planner.plan(depth, goal)
    for _ in range(max(3, args.repeats // 4)):
        t = time.perf_counter()
        grounder.ground(rgb, "injured person")
        ground.append(time.perf_counter() - t)
        t = time.perf_counter()
        planner.plan(depth, goal)
        plan.append(time.perf_counter() - t)
    res = {
        "device": "cpu",
        "threads": torch.get_num_threads(),
        "switch_ms_median": 1e3 * statistics.median(switch),
        "switch_ms_max": 1e3 * max(switch),
        "ground_ms_median": 1e3 * statistics.median(ground),
        "plan_ms_median": 1e3 * statistics.median(plan),
        "adapters": bb.adapters,
    }
    res["switch_vs_plan"] = res["switch_ms_median"] / res["plan_ms_median"]
    print(json.dumps(res, indent=1))
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(res, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
