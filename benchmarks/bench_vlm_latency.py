"""Planning latency of the tiny VLM planner vs PlannerNet (iPlanner) at the same input size.

Usage: python benchmarks/bench_vlm_latency.py [--image-size 180 320] [--batch-sizes 1 8]
                                              [--repeats 20] [--threads N] [--device cpu]

Times ``planner.plan(depth, goal)`` end to end (the :class:`~dearllava.planning.Planner` door the
evaluator uses: depth cleaning, resize, Any-Resolution split, prompt tokenisation, one forward pass,
spline, numpy out) after 3 warm-up calls, and prints p50 / p95 per call and per sample, plus the
VLM's token counts (image placeholders + text). Both planners are untrained (random init: latency
does not depend on the weights). On the shared 2-core development machine the figures move with
the other load; quote them with the machine and thread count.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch


def time_planner(planner, depth: np.ndarray, goal: np.ndarray, repeats: int) -> tuple[float, float]:
    """(p50, p95) seconds of ``planner.plan(depth, goal)``."""
    for _ in range(3):
        planner.plan(depth, goal)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        planner.plan(depth, goal)
        times.append(time.perf_counter() - t0)
    return float(np.percentile(times, 50)), float(np.percentile(times, 95))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--image-size", nargs=2, type=int, default=[180, 320], metavar=("H", "W"))
    ap.add_argument("--batch-sizes", nargs="+", type=int, default=[1, 8])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--goal-encoding", choices=("text", "embedding"), default="text")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)

    from dearllava.models.inference import ModulePlanner
    from dearllava.models.plannernet import PlannerNet, PlannerNetConfig
    from dearllava.models.vlm.planner import VLMPlanner, VLMPlannerConfig

    h, w = args.image_size
    torch.manual_seed(0)
    vlm = VLMPlanner(VLMPlannerConfig(backbone="tiny", image_size=(h, w), goal_encoding=args.goal_encoding))
    tokens = vlm.token_counts(h, w)
    planners = {
        f"vlm tiny ({args.goal_encoding})": ModulePlanner(vlm, name="vlm", device=args.device),
        "plannernet": ModulePlanner(
            PlannerNet(PlannerNetConfig(image_size=(h, w))), name="iplanner", device=args.device
        ),
    }
    rng = np.random.default_rng(0)
    print(f"input {h} x {w}, device {args.device}, torch threads {torch.get_num_threads()}")
    print(
        f"vlm tiny: {vlm.splitter.geometry(h, w).num_tiles} tiles of {vlm.splitter.tile} px, tokens: "
        f"image {tokens['image']} + text {tokens['text']} = {tokens['total']}; "
        f"trainable {vlm.parameter_counts()['trainable'] / 1e6:.2f} M"
    )
    print(f"{'planner':<22} {'batch':>5} {'p50 ms':>9} {'p95 ms':>9} {'p50 ms/sample':>14}")
    for name, planner in planners.items():
        for b in args.batch_sizes:
            depth = rng.uniform(0.5, 9.0, size=(b, h, w)).astype(np.float32)
            goal = np.stack([rng.uniform(1, 8, b), rng.uniform(-3, 3, b), np.zeros(b)], axis=1).astype(
                np.float32
            )
            p50, p95 = time_planner(planner, depth, goal, args.repeats)
            print(f"{name:<22} {b:>5} {1e3 * p50:>9.1f} {1e3 * p95:>9.1f} {1e3 * p50 / b:>14.1f}")


if __name__ == "__main__":
    main()
