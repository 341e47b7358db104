"""Plan refinement benchmark: what ``refine:`` adds to a planner's latency, per plan, on rendered views.

Renders ``--views`` depth images (320 x 180, the shipped adapters' camera) of a built-in world from free
poses, each with a goal 2-8 m away in a random direction, and times per plan: the wrapped planner
alone, the local cost maps (``costmap_from_depth``), and the whole refined plan
(:class:`dearllava.refine.DepthRefinedPlanner`, its defaults), at batch 1 and at ``--batch``. Also
reports the share of plans the trigger re-optimised.

Usage: ``OMP_NUM_THREADS=1 python benchmarks/bench_refine.py [--world indoor:970] [--views 32] [--batch 8]
[--planner vlm:src/dearllava/assets/checkpoints/planning] [--out results.json]``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def views(world_spec: str, n: int, seed: int = 0):
    """``(depth [n, 180, 320] m, goal [n, 3] base frame m, camera)`` from free poses of the world."""
    from dearllava.geometry.camera import IPLANNER_SIM_CAMERA
    from dearllava.geometry.frames import camera_mount, se2_to_matrix
    from dearllava.sim.camera import Renderer
    from dearllava.sim.freespace import sample_free_points
    from dearllava.sim.generators import build_world

    rng = np.random.default_rng(seed)
    world = build_world(world_spec)
    camera = IPLANNER_SIM_CAMERA.resized(320, 180)
    renderer = Renderer(world, camera, camera_mount(0.5, 0.0))
    pts = sample_free_points(world, n, rng, clearance=0.6)
    depth, goal = [], []
    for p in pts[:n]:
        yaw = float(rng.uniform(-np.pi, np.pi))
        depth.append(renderer.render(se2_to_matrix(float(p[0]), float(p[1]), yaw), 0.0, labels=False).depth)
        r, a = rng.uniform(2.0, 8.0), rng.uniform(-np.pi, np.pi)
        goal.append([r * np.cos(a), r * np.sin(a), 0.0])
    return np.stack(depth).astype(np.float32), np.array(goal, np.float32), camera


def per_plan_ms(fn, depth, goal, batch: int) -> float:
    tic = time.perf_counter()
    for i in range(0, len(depth), batch):
        fn(depth[i:i + batch] if batch > 1 else depth[i], goal[i:i + batch] if batch > 1 else goal[i])
    return 1000.0 * (time.perf_counter() - tic) / len(depth)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--world", default="indoor:970")
    ap.add_argument("--views", type=int, default=32)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--planner", default="vlm:src/dearllava/assets/checkpoints/planning")
    ap.add_argument("--out")
    args = ap.parse_args()

    from dearllava.costmap.depth import costmap_from_depth
    from dearllava.eval.planners import make_planner
    from dearllava.geometry.frames import camera_mount

    depth, goal, camera = views(args.world, args.views)
    inner = make_planner(args.planner)
    refined = make_planner("refine:" + args.planner)
    T_bc = camera_mount(0.5, 0.0)
    inner.plan(depth[0], goal[0])  # warm up
    out = {"world": args.world, "views": len(depth), "planner": args.planner}
    for b in (1, args.batch):
        out[f"planner_ms_b{b}"] = per_plan_ms(lambda d, g: inner.plan(d, g), depth, goal, b)
        out[f"refined_ms_b{b}"] = per_plan_ms(lambda d, g: refined.plan(d, g, camera=camera), depth, goal, b)
    tic = time.perf_counter()
    for d in depth:
        costmap_from_depth(d, camera, T_bc)
    out["local_map_ms"] = 1000.0 * (time.perf_counter() - tic) / len(depth)
    base, ref = inner.plan(depth, goal), refined.plan(depth, goal, camera=camera)
    out["refined_share"] = float(np.mean(np.any(np.abs(base.trajectory - ref.trajectory) > 1e-6, axis=(1, 2))))
    for k, v in out.items():
        print(f"{k}: {v:.2f}" if isinstance(v, float) else f"{k}: {v}")
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
