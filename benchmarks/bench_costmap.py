"""Time the ESDF cost-map build for a 60 m x 60 m world at 5 cm (1200 x 1200 cells).

Usage: python benchmarks/bench_costmap.py [--boxes 300] [--repeats 3] [--seed 0]
Prints the median wall time (seconds) of ``costmap_from_occupancy`` over the repeats.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from dearllava.costmap import CostMapConfig, costmap_from_occupancy


def random_box_world(size_m: float, resolution: float, boxes: int, seed: int) -> np.ndarray:
    """Occupancy ``[n, n]`` with ``boxes`` random axis-aligned boxes of 0.2 - 3 m sides."""
    rng = np.random.default_rng(seed)
    n = round(size_m / resolution)
    occ = np.zeros((n, n), dtype=bool)
    for _ in range(boxes):
        w, h = (rng.uniform(0.2, 3.0, 2) / resolution).astype(int) + 1
        x, y = rng.integers(0, n - w), rng.integers(0, n - h)
        occ[x : x + w, y : y + h] = True
    return occ


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=float, default=60.0, help="world side, metres")
    ap.add_argument("--resolution", type=float, default=0.05, help="metres per cell")
    ap.add_argument("--boxes", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    occ = random_box_world(args.size, args.resolution, args.boxes, args.seed)
    config = CostMapConfig(resolution=args.resolution)
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        cm = costmap_from_occupancy(occ, (-args.size / 2, -args.size / 2), args.resolution, config)
        times.append(time.perf_counter() - t0)
    print(
        f"grid {cm.shape[0]}x{cm.shape[1]}, occupied {occ.mean():.1%}, build times {[round(t, 3) for t in times]}"
    )
    print(f"median {statistics.median(times):.3f} s")


if __name__ == "__main__":
    main()
