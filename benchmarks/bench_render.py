"""Render throughput vs the raw Embree engine on the same scene (640x360, 200 boxes + floor).

Prints frames/s of: raw ``scene.run(origins, dirs, output=1)`` (what a full hit record costs), our full
render (depth + RGB + instance + class ids), depth + ids, and depth only (vs raw ``query="DISTANCE"``),
with the ratios. The raw engine also runs in the same ~16k-ray row blocks the renderer casts (``raw embree
(blocks)``), the stricter baseline: part of the renderer's speed is that block-wise casting is cheaper
than one whole-image call. Calls are interleaved and the median of ``--reps`` is taken; ratios use per-thread CPU time
(load-independent on a shared machine), wall-clock fps are printed alongside.

    python benchmarks/bench_render.py [--reps 30] [--boxes 200]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from dearllava.geometry.frames import se2_to_matrix
from dearllava.sim.camera import Renderer
from dearllava.sim.world import boxes_world


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=30)
    ap.add_argument("--boxes", type=int, default=200)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    boxes = [(rng.uniform(0, 30), rng.uniform(0, 30), rng.uniform(0.3, 2), rng.uniform(0.3, 2), rng.uniform(0.3, 3))
             for _ in range(args.boxes)]
    world = boxes_world(boxes, ((0, 0), (30, 30)))
    r = Renderer(world)
    poses = [se2_to_matrix(15.0, 15.0, 2 * np.pi * k / args.reps) for k in range(args.reps)]
    rays = [r.rays(T) for T in poses]  # the raw engine gets the same, precomputed rays
    scene = r._scene
    block = r._block_rows * r.camera.width

    def raw_blocks(k):
        o, d = rays[k]
        for s in range(0, len(o), block):
            scene.run(o[s:s + block], d[s:s + block], output=1)

    cases = {
        "raw embree (hit record)": lambda k: scene.run(*rays[k], output=1),
        "raw embree (blocks)": raw_blocks,
        "ours: depth+rgb+ids": lambda k: r.render(poses[k]),
        "ours: depth+ids": lambda k: r.render(poses[k], rgb=False),
        "raw embree (distance)": lambda k: scene.run(*rays[k], query="DISTANCE"),
        "ours: depth only": lambda k: r.render(poses[k], rgb=False, labels=False),
    }
    wall = {name: [] for name in cases}
    cpu = {name: [] for name in cases}
    for k in range(args.reps):
        for name, fn in cases.items():
            c0, t0 = time.thread_time(), time.perf_counter()
            fn(k)
            wall[name].append(time.perf_counter() - t0)
            cpu[name].append(time.thread_time() - c0)
    # CPU time of this thread excludes waiting for a core on a shared machine (embreex casts on the
    # calling thread), so its ratio is the load-independent one; wall-clock fps are printed too.
    fps = {name: 1.0 / float(np.median(t)) for name, t in cpu.items()}
    wall_fps = {name: 1.0 / float(np.median(t)) for name, t in wall.items()}
    print(f"scene: {args.boxes} boxes + floor, {len(r._instance) - 1} triangles, 640x360, reps={args.reps}")
    print(f"  {'':26s} {'cpu-time fps':>12s} {'wall fps':>9s}")
    for name in cases:
        print(f"  {name:26s} {fps[name]:12.1f} {wall_fps[name]:9.1f}")
    print(f"ratio full render / raw hit record : {fps['ours: depth+rgb+ids'] / fps['raw embree (hit record)']:.3f}")
    print(f"ratio full render / raw blocks     : {fps['ours: depth+rgb+ids'] / fps['raw embree (blocks)']:.3f}")
    print(f"ratio depth+ids / raw hit record   : {fps['ours: depth+ids'] / fps['raw embree (hit record)']:.3f}")
    print(f"ratio depth only / raw distance    : {fps['ours: depth only'] / fps['raw embree (distance)']:.3f}")


if __name__ == "__main__":
    main()
