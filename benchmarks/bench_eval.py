"""Benchmark: the `oracle` (and optionally `straight`) planner on the 168-episode `paper` suite.

Prints wall time (suite generation + evaluation) and SPL. Target on 2 CPU cores: oracle < 3 min,
SPL >= 0.98. Usage: `python benchmarks/bench_eval.py [--planner oracle] [--workers 2] [--robot point]`.
"""

from __future__ import annotations

import argparse
import tempfile
import time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--planner", action="append", help="planner(s) to time (default: oracle)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--robot", default="point")
    args = parser.parse_args()

    from dearllava.eval.runner import EvalOptions, evaluate
    from dearllava.eval.suites import get_suite

    for planner in args.planner or ["oracle"]:
        tic = time.perf_counter()
        scenarios = get_suite("paper")
        t_suite = time.perf_counter() - tic
        with tempfile.TemporaryDirectory() as out:
            run = evaluate(scenarios, planner, out, EvalOptions(robot=args.robot, workers=args.workers, fresh=True))
            import json
            from pathlib import Path

            summary = json.loads((Path(out) / "results.json").read_text())["summary"]
        wall = time.perf_counter() - tic
        print(f"{planner:9s} robot={args.robot} workers={args.workers}: {summary['episodes']} episodes, "
              f"SPL {summary['spl']:.4f}, success {summary['success_rate']:.3f}, "
              f"collision {summary['collision_rate']:.3f}; wall {wall:.1f} s "
              f"(suite {t_suite:.1f} s, eval {run.wall_s:.1f} s)")


if __name__ == "__main__":
    main()
