"""Grounding latency with the agent's test-time views: the view alone, with its mirror image, with the
mirror image and the view shifted 8 px left and right (the agent's four views), and with the mirror image
shifted too (six views, fused by consensus; session 14).

The shipped grounding adapter on the demo trial's first view (campus:1000, "injured person", 320 x 180,
the adapter finds the person, so the mirrored second generation runs) on one CPU thread: median wall time
of ``Grounder.ground`` with ``NO_MIRROR``, ``MirrorConfig()`` and ``MirrorConfig(shift_px=8)`` (the agent's
default since session 13, docs/grounding.md). The agent grounds once at the start and at most twice more on the way, so the mirror's
cost is paid three times per drive, not per plan.

Usage: ``OMP_NUM_THREADS=1 python benchmarks/bench_grounding_views.py [--repeats 10] [--out results.json]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()

    import torch

    from dearllava.agent.checkpoints import resolve_checkpoints
    from dearllava.eval.evalworld import open_world
    from dearllava.geometry.camera import IPLANNER_SIM_CAMERA
    from dearllava.models.grounding.mirror import NO_MIRROR, MirrorConfig
    from dearllava.models.grounding.pipeline import load_grounder
    from dearllava.sim.camera import Renderer
    from dearllava.sim.robot import RobotState

    torch.set_num_threads(1)
    world = open_world("campus:1000")
    start = RobotState(33.5366, 24.0710, -2.7272)  # the realworld suite's first first-aid trial (the demo's)
    rgb = Renderer(world, IPLANNER_SIM_CAMERA.resized(320, 180)).render(start.matrix(), 0.0).rgb
    g = load_grounder(resolve_checkpoints(None)[1])
    res = {"device": "cpu", "threads": 1, "view": "campus:1000 demo start, 320x180", "query": "injured person"}
    for name, mirror in (("one_view", NO_MIRROR), ("mirror", MirrorConfig()), ("four_views", MirrorConfig(shift_px=8)),
                         ("six_views", MirrorConfig(shift_px=8, shift_mirror=True, fuse="consensus"))):
        g.mirror = mirror
        answer = g.ground(rgb, "injured person")  # warm-up
        times = []
        for _ in range(args.repeats):
            t = time.perf_counter()
            g.ground(rgb, "injured person")
            times.append(time.perf_counter() - t)
        res[f"{name}_ms_median"] = 1e3 * statistics.median(times)
        res[f"{name}_found"] = answer.found
    res["mirror_over_one_view"] = res["mirror_ms_median"] / res["one_view_ms_median"]
    res["four_views_over_one_view"] = res["four_views_ms_median"] / res["one_view_ms_median"]
    res["six_views_over_one_view"] = res["six_views_ms_median"] / res["one_view_ms_median"]
    print(json.dumps(res, indent=1))
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(res, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
