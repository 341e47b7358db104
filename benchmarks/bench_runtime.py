"""The robot runtime's overhead per re-planning cycle, apart from the model's own time.

One cycle is what ``dearllava robot run`` does for a new plan: deserialise the depth image, the RGB image
and the odometry (CDR bytes as they arrive over Zenoh, rosbags) and convert them, sanitise the depth as
the training data is (``clean_depth``), run the runtime's tick (watchdogs, pose interpolation, plan
check, pure pursuit) around the planner call, and serialise what goes out (Twist and Path to CDR, with
rmw_zenoh's attachment). The planner call itself (the VLM planning adapter + head, the shipped tiny
checkpoint here) is timed apart as "model". Images at the shipped adapters' 320x180, at iPlanner's
640x360 and at the ZED's HD720 (1280x720, depth 32FC1, RGB bgra8 as the ZED wrapper publishes).

The paper re-plans every 0.15 m: at 1.0 m/s that is one cycle per 150 ms, the budget that the
overhead and the model share; the last column is what remains of it.

    python benchmarks/bench_runtime.py [--repeats 30] [--threads 1]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def median_ms(values) -> float:
    return 1000.0 * statistics.median(values)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--speed", type=float, default=1.0, help="driving speed (m/s) for the budget")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    from dearllava.agent.agent import Agent
    from dearllava.agent.checkpoints import resolve_checkpoints
    from dearllava.control.vehicle import HunterSEConfig
    from dearllava.geometry.camera import IPLANNER_SIM_CAMERA
    from dearllava.geometry.frames import camera_mount
    from dearllava.robot import rmw_zenoh as rz
    from dearllava.robot import ros_messages as rm
    from dearllava.robot.messages import CameraIntrinsics, DepthImage, OdometryPose, RgbImage
    from dearllava.robot.runtime import AgentRuntime, RuntimeConfig

    planning, grounding = resolve_checkpoints()
    agent = Agent.from_checkpoints(planning, grounding)
    codec = rm.Codec("jazzy")
    gid = rz.gid("@ros2_lv/0/0/0/1/MP/%/%/dearllava_agent/%cmd_vel/geometry_msgs::msg::dds_::Twist_/x/::,10:,:,:,,")
    budget_ms = 1000.0 * 0.15 / args.speed
    print(f"runtime overhead per re-planning cycle, {args.threads} CPU thread(s), tiny-sim backbone; "
          f"budget at 0.15 m / {args.speed} m/s = {budget_ms:.0f} ms")
    print(f"{'image':>10} | {'deserialise':>11} | {'sanitise':>8} | {'tick w/o model':>14} | {'serialise':>9} | "
          f"{'overhead':>8} | {'model':>7} | {'left of budget':>14}")
    rng = np.random.default_rng(0)
    for w, h in ((320, 180), (640, 360), (1280, 720)):
        cam = IPLANNER_SIM_CAMERA.resized(w, h)
        depth = rng.uniform(0.5, 8.0, (h, w)).astype(np.float32)
        depth[rng.random((h, w)) < 0.05] = np.nan
        rgb = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
        Image = codec.types[rm.IMAGE]
        bgra = np.concatenate([rgb[..., ::-1], np.full((h, w, 1), 255, np.uint8)], axis=2)
        rgb_msg = Image(header=codec.header(0.0, "cam"), height=h, width=w, encoding="bgra8", is_bigendian=0,
                        step=w * 4, data=bgra.reshape(-1))
        raw_rgb = codec.encode(rgb_msg, rm.IMAGE)
        raw_depth = codec.encode(codec.image_depth(depth, 0.0, "cam", "32FC1"), rm.IMAGE)
        raw_odom = codec.encode(codec.odometry(np.eye(4), 0.0, "odom", "base_link"), rm.ODOMETRY)
        rt = AgentRuntime(agent, HunterSEConfig(), camera_mount(0.5, 0.0), RuntimeConfig(sensor_timeout_s=1e6))
        paths: list = []
        rt.subscribe(paths.append, kinds=("path",))
        rt.on_camera_info(CameraIntrinsics(0.0, cam))
        t_now = 0.0
        rt.on_odometry(OdometryPose(t_now, np.eye(4)))
        rt.on_depth(DepthImage(t_now, depth))
        rt.on_rgb(RgbImage(t_now, rgb))
        rt.on_query("injured person", stamp_s=-1.0)
        rt.tick(t_now)  # grounds (not part of a re-planning cycle)
        if rt.goal_odom is None:  # the random image may hold no target: plan to a fixed goal instead
            from dearllava.agent.agent import GroundedPlanner

            rt._goal_odom = np.array([5.0, 0.0, 0.0])
            rt._planner = GroundedPlanner(agent, "injured person", cam, rt.T_base_camera)
            rt._phase = "driving"
        des, san, tick_other, ser, model = [], [], [], [], []
        for i in range(args.repeats + 2):
            t_now += 0.2
            t = time.perf_counter()
            d_msg = codec.decode(raw_depth, rm.IMAGE)
            d = rm.depth_from_image(d_msg)
            r = rm.rgb_from_image(codec.decode(raw_rgb, rm.IMAGE))
            T = rm.pose_from_odometry(codec.decode(raw_odom, rm.ODOMETRY))
            t_des = time.perf_counter() - t
            rt.on_odometry(OdometryPose(t_now, T))
            rt.on_depth(DepthImage(t_now, d))
            rt.on_rgb(RgbImage(t_now, r))
            rt._need_fresh_plan = True  # force a plan every cycle
            cmd = rt.tick(t_now)
            if rt.phase != "driving":  # a fear stop on random depth: keep planning for the benchmark
                rt._phase, rt._need_fresh_plan = "driving", True
            t = time.perf_counter()
            codec.encode(codec.twist(cmd.v, cmd.yaw_rate), rm.TWIST)
            rz.Attachment(i + 1, time.time_ns(), gid).encode()
            if paths:
                codec.encode(codec.path(paths[-1].data.points_odom, t_now, "odom"), rm.PATH)
            t_ser = time.perf_counter() - t
            if i < 2:
                continue  # warm-up
            lat = rt.latencies_s
            des.append(t_des)
            san.append(lat.get("sanitise", 0.0))
            model.append(lat.get("plan", 0.0))
            tick_other.append(lat["tick"] - lat.get("plan", 0.0) - lat.get("sanitise", 0.0))
            ser.append(t_ser)
        overhead = median_ms(des) + median_ms(san) + median_ms(tick_other) + median_ms(ser)
        left = budget_ms - overhead - median_ms(model)
        print(f"{w:>5}x{h:<4} | {median_ms(des):>8.2f} ms | {median_ms(san):>5.2f} ms | {median_ms(tick_other):>11.2f} ms"
              f" | {median_ms(ser):>6.2f} ms | {overhead:>5.2f} ms | {median_ms(model):>4.1f} ms | {left:>11.1f} ms")
    print("deserialise: depth + RGB + odometry CDR -> arrays; tick w/o model: the runtime's own work around the "
          "planner call (the model's input resize runs inside 'model'); serialise: Twist + Path + attachment.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
