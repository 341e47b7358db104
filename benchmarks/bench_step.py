"""One closed-loop step of the agent, split into rendering, grounding, planning and following.

For the VLM planner (tiny backbone, planning adapter) and for iPlanner (PlannerNet at 144x256), on
the ``campus:1000`` world at the CPU-scale camera (320x180, ``--image-scale``). Weights are freshly
initialised (timings do not depend on training). A step is what the episode loop does between two
re-planning points: render, plan, then follow the trajectory for the 0.15 m re-planning distance
(pure pursuit + kinematics + footprint collision checks at dt = 0.05 s). Grounding (one greedy
generation with the grounding adapter) happens once per episode, not per step; it is timed apart.

    python benchmarks/bench_step.py [--repeats 20] [--image-scale 0.5] [--threads 1]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch


def median_ms(fn, repeats: int) -> float:
    fn()  # warm-up
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return 1000.0 * statistics.median(ts)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--image-scale", type=float, default=0.5)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from dearllava.eval.episode import EpisodeConfig, ObservationSource
    from dearllava.eval.evalworld import EvalWorld, open_world
    from dearllava.models.grounding.adapter import add_grounding_adapter
    from dearllava.models.grounding.inference import Grounder
    from dearllava.models.inference import ModulePlanner
    from dearllava.models.plannernet import PlannerNet, PlannerNetConfig
    from dearllava.models.vlm.planner import VLMPlanner, VLMPlannerConfig
    from dearllava.sim.follower import PurePursuit
    from dearllava.sim.robot import HunterSEConfig, RobotState, make_robot

    env = EvalWorld(open_world("campus:1000"), spec="campus:1000")
    config = EpisodeConfig(image_scale=args.image_scale)
    obs = ObservationSource(env, config)
    free = np.argwhere(env.free(0.6))
    ij = free[len(free) // 2]
    start = RobotState(env.origin[0] + (ij[0] + 0.5) * env.resolution, env.origin[1] + (ij[1] + 0.5) * env.resolution, 0.3)
    frame = obs.render(start, 0.0)
    goal = np.array([5.0, 1.0, 0.0], np.float32)

    vlm = VLMPlanner(VLMPlannerConfig(backbone="tiny"))
    add_grounding_adapter(vlm.backbone)
    vlm.backbone.use("planning")
    vlm.eval()
    planners = {
        "vlm (tiny)": ModulePlanner(vlm, "vlm"),
        "iplanner": ModulePlanner(PlannerNet(PlannerNetConfig(image_size=(144, 256))).eval(), "iplanner"),
    }
    grounder = Grounder(vlm.backbone)
    robot_cfg = HunterSEConfig()

    def follow(traj):
        bot = make_robot(robot_cfg, RobotState(start.x, start.y, start.yaw))
        f = PurePursuit(robot_cfg, config.follower)
        f.set_trajectory(traj, bot.state)
        driven, t = 0.0, 0.0
        while driven < config.replan_distance and t < 2.0:
            prev = bot.state
            new = bot.step(f.command(bot.state, goal[:2]), config.dt)
            env.checker.collides(new, robot_cfg.footprint, t)
            driven += float(np.hypot(new.x - prev.x, new.y - prev.y))
            t += config.dt

    render_ms = median_ms(lambda: obs.render(start, 0.0), args.repeats)
    vlm.backbone.use("grounding")
    ground_ms = median_ms(lambda: grounder.ground(frame.rgb, "injured person"), max(3, args.repeats // 4))
    vlm.backbone.use("planning")
    print(f"camera {obs.camera.width}x{obs.camera.height}, torch threads {args.threads}, median of {args.repeats}")
    print(f"grounding (once per episode, one greedy generation): {ground_ms:.1f} ms")
    print("| planner | render ms | plan ms | follow 0.15 m ms | step ms | what dominates |")
    print("|---|---:|---:|---:|---:|---|")
    for name, planner in planners.items():
        plan = planner.plan(frame.depth, goal, rgb=frame.rgb)
        plan_ms = median_ms(lambda p=planner: p.plan(frame.depth, goal, rgb=frame.rgb), args.repeats)
        follow_ms = median_ms(lambda tr=plan.trajectory[0]: follow(tr), args.repeats)
        parts = {"render": render_ms, "plan": plan_ms, "follow": follow_ms}
        total = sum(parts.values())
        top = max(parts, key=parts.get)
        print(f"| {name} | {render_ms:.1f} | {plan_ms:.1f} | {follow_ms:.1f} | {total:.1f} | {top} "
              f"({100 * parts[top] / total:.0f}%) |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
