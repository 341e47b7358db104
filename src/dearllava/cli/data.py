"""``dearllava data info PATH [--json] [--check]``: what an iPlanner environment folder holds.

With ``--check`` every depth and RGB frame is read and the bad ones are listed (8-bit or multi-channel
depth, a size other than the first frame's, unreadable files); the exit code is then 1.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

COMMAND = "data"
HELP = "inspect iPlanner-format training data"


def register(subparsers) -> None:
    p = subparsers.add_parser(COMMAND, help=HELP)
    sub = p.add_subparsers(dest="data_command", metavar="SUBCOMMAND")
    info = sub.add_parser("info", help="images, pairs, image size, intrinsics and cost map of env folders")
    info.add_argument("path", type=Path, help="an env folder, or a folder of env folders")
    info.add_argument("--json", action="store_true", help="print JSON instead of text")
    info.add_argument("--check", action="store_true",
                      help="read every depth/RGB frame and list bad ones (8-bit or multi-channel depth, another "
                           "size than the first frame's, unreadable); exit code 1 if any")
    info.add_argument("--max-episode", type=int, default=25, help="furthest goal in frames (25)")
    info.add_argument("--goal-step", type=int, default=5, help="frames between goals (5)")
    info.add_argument("--val-fraction", type=float, default=0.1, help="validation share of images (0.1)")
    info.add_argument("--seed", type=int, default=0, help="split seed (0)")
    info.add_argument("--goal-source", choices=("odometry", "freespace", "mixed"), default="odometry",
                      help="goals to summarise: odometry (iPlanner), freespace or mixed (needs the cost map)")
    info.add_argument("--freespace-fraction", type=float, default=0.5, help="mixed: free-space share (0.5)")
    info.add_argument("--goal-max-distance", type=float, default=12.0, help="free-space goals: furthest, m (12)")
    info.set_defaults(func=run_info)
    register_from_bag(sub)
    p.set_defaults(func=lambda args: (p.print_help(), 1)[1])


def run_info(args: argparse.Namespace) -> int:
    from dearllava.data.info import check_frames, env_folders_under, folder_info, format_info

    cfg = {
        "max_episode": args.max_episode, "goal_step": args.goal_step, "val_fraction": args.val_fraction, "seed": args.seed,
        "goal_source": args.goal_source, "freespace_fraction": args.freespace_fraction,
        "goal_max_distance": args.goal_max_distance,
    }
    infos = []
    for d in env_folders_under(args.path):
        info = folder_info(d, **cfg)
        if args.check:
            info["check"] = check_frames(d)
        infos.append(info)
    if args.json:
        print(json.dumps(infos if len(infos) > 1 else infos[0], indent=2))
    else:
        print("\n\n".join(format_info(i) for i in infos))
    return 1 if any(i.get("check") and i["check"]["bad"] for i in infos) else 0


# ------------------------------------------------------------------------------------ data from-bag
def register_from_bag(sub) -> None:
    """``dearllava data from-bag BAG --out DIR``: a ROS 1/ROS 2 (sqlite3, MCAP) bag -> an iPlanner env folder."""
    from dearllava.data.bag.ingest import BagTopics, FromBagConfig

    t, c = BagTopics(), FromBagConfig()
    fb = sub.add_parser("from-bag", help="turn a recorded ROS bag (ROS 1 .bag, ROS 2 sqlite3 or MCAP) into "
                                         "iPlanner training data",
                        description="Depth, odometry synchronised by stamp, CameraInfo intrinsics, the TF "
                                    "extrinsic, frames spaced like `collect`, and an ESDF cost map from the depth "
                                    "accumulated in the odom frame. Camera topic defaults: the ZED ROS 2 wrapper's; "
                                    "odometry: /odom (as robot.yaml).")
    fb.add_argument("bag", type=Path, help="a .bag file or a ROS 2 bag folder (metadata.yaml + .db3/.mcap)")
    fb.add_argument("--out", type=Path, required=True, help="env folder to write")
    fb.add_argument("--depth-topic", default=t.depth,
                    help=f"Image 16UC1/32FC1 or CompressedImage compressedDepth ({t.depth})")
    fb.add_argument("--camera-info-topic", default=t.camera_info, help=f"CameraInfo of the depth ({t.camera_info})")
    fb.add_argument("--odom-topic", default=t.odometry,
                    help=f"Odometry/PoseStamped of the base ({t.odometry}; the ZED's own: /zed/zed_node/odom "
                         "with --base-frame base_link)")
    fb.add_argument("--tf-topic", action="append", default=None,
                    help="TF topic(s) for the extrinsic, repeatable (/tf_static)")
    fb.add_argument("--rgb-topic", default=None,
                    help="also write colour images, e.g. /zed/zed_node/rgb/color/rect/image (off)")
    fb.add_argument("--base-frame", default=None, help="robot base frame (default: the odometry's child frame)")
    fb.add_argument("--camera-frame", default=None, help="depth optical frame (default: the depth header's)")
    fb.add_argument("--extrinsic", type=float, nargs=7, metavar="V", default=None,
                    help="T_base_camera as qx qy qz qw tx ty tz instead of TF")
    fb.add_argument("--sync-tolerance", type=float, default=c.sync_tolerance_s,
                    help=f"largest depth-odometry stamp difference, s ({c.sync_tolerance_s:g})")
    fb.add_argument("--frame-spacing", type=float, default=c.frame_spacing_m,
                    help=f"metres moved between kept frames, as collect's --spacing; 0 keeps all ({c.frame_spacing_m:g})")
    fb.add_argument("--frame-rotation", type=float, default=c.frame_rotation_rad,
                    help="also keep a frame after turning this many radians (0 = off)")
    fb.add_argument("--map-max-depth", type=float, default=c.map_max_depth_m,
                    help=f"farthest depth used for the cost map, m ({c.map_max_depth_m:g})")
    fb.add_argument("--map-frames", choices=("kept", "all"), default=c.map_frames,
                    help="frames whose depth builds the map (kept)")
    fb.add_argument("--resolution", type=float, default=c.costmap.resolution, help="cost-map cell size, m (0.05)")
    fb.add_argument("--ground-z", type=float, default=c.costmap.ground_z,
                    help="floor height in the odom frame, m (0: odometry of a base frame on the floor)")
    fb.add_argument("--track-free-radius", type=float, default=c.track_free_radius_m,
                    help=f"floor within this radius of the driven track counts as seen, m; 0 = off "
                         f"({c.track_free_radius_m:g})")
    fb.add_argument("--json", action="store_true", help="print the report as JSON")
    fb.set_defaults(func=run_from_bag)


def run_from_bag(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from dearllava.data.bag.ingest import BagTopics, FromBagConfig, from_bag

    topics = BagTopics(depth=args.depth_topic, camera_info=args.camera_info_topic, odometry=args.odom_topic,
                       tf=tuple(args.tf_topic) if args.tf_topic else BagTopics().tf, rgb=args.rgb_topic)
    base = FromBagConfig()
    config = FromBagConfig(
        topics=topics, sync_tolerance_s=args.sync_tolerance, frame_spacing_m=args.frame_spacing,
        frame_rotation_rad=args.frame_rotation, base_frame=args.base_frame, camera_frame=args.camera_frame,
        extrinsic=tuple(args.extrinsic) if args.extrinsic else None, map_max_depth_m=args.map_max_depth,
        map_frames=args.map_frames, track_free_radius_m=args.track_free_radius,
        costmap=replace(base.costmap, resolution=args.resolution, ground_z=args.ground_z),
    )
    result = from_bag(args.bag, args.out, config)
    print(json.dumps(result.to_dict(), indent=2) if args.json else result.summary())
    return 0
