"""Loss-optimum solver benchmark: samples/s of ``optimise_keypoints`` on training-world cost maps.

Builds the training cost maps of built-in worlds exactly as ``dearllava collect`` does
(``world.costmap(CollectConfig().costmap)``), draws ``--samples`` training-like samples (robot at a
free point facing roughly towards a goal 0.4-8.4 m away, the range of iPlanner's image-goal pairs,
samples of all worlds mixed in one batch) and times the batched solver with the default
:class:`~dearllava.losses.optimum.LossOptConfig`. ``--reference-iterations N`` also solves once with
N iterations and reports how much lower that loss is (how converged the default is).

Usage: ``OMP_NUM_THREADS=1 python benchmarks/bench_lossopt.py [--samples 256] [--worlds indoor:1 forest:1]
[--iterations 60] [--repeats 3] [--reference-iterations 300] [--out results.json]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import torch


def training_samples(worlds, n: int, seed: int = 0):
    """``(goal [n,3] base, odom [n,7], map_index [n], bank)`` from the worlds' collector cost maps."""
    from dearllava.costmap import CostMapBank
    from dearllava.geometry.frames import matrix_to_pose7, se2_to_matrix
    from dearllava.sim.collect import CollectConfig
    from dearllava.sim.freespace import sample_free_points
    from dearllava.sim.generators import build_world

    rng = np.random.default_rng(seed)
    maps, goals, odoms, index = [], [], [], []
    per_world = [n // len(worlds) + (i < n % len(worlds)) for i in range(len(worlds))]
    for w, (spec, count) in enumerate(zip(worlds, per_world)):
        world = build_world(spec)
        maps.append(world.costmap(CollectConfig().costmap))
        pts = sample_free_points(world, 8 * count, rng, clearance=0.6)
        got, tries = 0, 0
        while got < count and tries < 10000:
            tries += 1
            start, goal_xy = pts[rng.integers(len(pts))], pts[rng.integers(len(pts))]
            d = float(np.hypot(*(goal_xy - start)))
            if not 0.4 <= d <= 8.4:
                continue
            yaw = float(np.arctan2(*(goal_xy - start)[::-1]) + rng.normal(0.0, 0.5))
            T = se2_to_matrix(float(start[0]), float(start[1]), yaw)
            goal_base = np.linalg.inv(T) @ np.array([goal_xy[0], goal_xy[1], 0.0, 1.0])
            goals.append(goal_base[:3])
            odoms.append(matrix_to_pose7(T))
            index.append(w)
            got += 1
    bank = CostMapBank(maps)
    return (torch.tensor(np.array(goals), dtype=torch.float32), torch.tensor(np.array(odoms), dtype=torch.float32),
            torch.tensor(index), bank)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--worlds", nargs="+", default=["indoor:1", "forest:1"])
    ap.add_argument("--iterations", type=int, default=None, help="override LossOptConfig.iterations")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--reference-iterations", type=int, default=0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()

    from dearllava.geometry.spline import spline_trajectory
    from dearllava.losses import ImperativeLossConfig, imperative_loss
    from dearllava.losses.optimum import LossOptConfig, initial_keypoints, optimise_keypoints

    goal, odom, index, bank = training_samples(args.worlds, args.samples)
    solver = LossOptConfig() if args.iterations is None else LossOptConfig(iterations=args.iterations)
    optimise_keypoints(goal[:8], odom[:8], bank, index[:8], solver=solver)  # warm-up
    times, result = [], None
    for _ in range(args.repeats):
        t = time.perf_counter()
        result = optimise_keypoints(goal, odom, bank, index, solver=solver)
        times.append(time.perf_counter() - t)
    sec = statistics.median(times)
    cfg = ImperativeLossConfig()
    straight = spline_trajectory(initial_keypoints(goal, solver)[:, 0])
    st = imperative_loss(straight, torch.zeros(len(goal)), goal, odom, bank, index, cfg, reduction="none")
    straight_loss = cfg.alpha * st.obstacle + cfg.beta * st.goal + cfg.gamma * st.motion
    report = {
        "samples": len(goal),
        "starts": solver.num_starts,
        "iterations": solver.iterations,
        "threads": torch.get_num_threads(),
        "seconds": sec,
        "samples_per_s": len(goal) / sec,
        "loss_mean": float(result.loss.mean()),
        "straight_loss_mean": float(straight_loss.mean()),
        "obstacle_mean": float(result.terms.obstacle.mean()),
        "fear_label_rate": float(result.fear.mean()),
        "start_won": np.bincount(result.start_index.numpy(), minlength=solver.num_starts).tolist(),
    }
    if args.reference_iterations:
        ref_solver = LossOptConfig(**{**vars(solver), "iterations": args.reference_iterations})
        t = time.perf_counter()
        ref = optimise_keypoints(goal, odom, bank, index, solver=ref_solver)
        report["reference_iterations"] = args.reference_iterations
        report["reference_seconds"] = time.perf_counter() - t
        report["reference_loss_mean"] = float(ref.loss.mean())
        report["gap_to_reference_mean"] = float((result.loss - ref.loss).mean())
    print(f"lossopt: {len(goal)} samples x {solver.num_starts} starts x {solver.iterations} iterations "
          f"in {sec:.3f} s on {torch.get_num_threads()} thread(s): {len(goal) / sec:.0f} samples/s")
    print(json.dumps(report, indent=2))
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            json.dump(report, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
