"""Data-collection speed (frames/s including PNG writing) for a world at a given image scale.

    python benchmarks/bench_collect.py [--world indoor:0] [--frames 100] [--image-scale 1.0]
"""

from __future__ import annotations

import argparse
import tempfile

from dearllava.sim.collect import CollectConfig, collect
from dearllava.sim.generators import build_world


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--world", default="indoor:0")
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--image-scale", type=float, nargs="+", default=[1.0, 0.25])
    args = ap.parse_args()
    world = build_world(args.world)
    for scale in args.image_scale:
        with tempfile.TemporaryDirectory() as d:
            s = collect(world, d, CollectConfig(frames=args.frames, image_scale=scale), progress=False)
        print(f"{args.world} scale {scale}: {s['frames']} frames in {s['seconds']:.1f} s "
              f"-> {s['fps']:.1f} frames/s (incl. cost map + cloud + PNG writing)")


if __name__ == "__main__":
    main()
