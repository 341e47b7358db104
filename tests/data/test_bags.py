"""``dearllava data from-bag``: bags written from a simulator drive, in all three formats, give what
``collect`` writes for the same drive; bad bags end with one line naming the topic or stamp.

The drive is ``collect``'s own (``route_poses`` with the same seed, rendered with the same
``Renderer``), so the reference folder and the bags hold the same frames. Each bag has the depth
at collect's frame times (1 m/s, 0.4 m apart), odometry at 4x that rate along the piecewise-linear
drive (a sample at every frame stamp), the depth CameraInfo, and ``/tf_static`` with a two-link
chain ``base_link -> zed_camera_link -> zed_left_camera_frame_optical`` equal to collect's mount.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass

import numpy as np
import pytest

pytest.importorskip("rosbags")

from dearllava.cli.main import main
from dearllava.costmap import CostMapConfig
from dearllava.costmap.build import split_terrain
from dearllava.costmap.io import read_iplanner_maps
from dearllava.data.bag import BagRecorder, BagTopics, FromBagConfig, from_bag
from dearllava.data.bag import messages as M
from dearllava.data.bag.ingest import interpolate_pose, select_spaced, synchronise
from dearllava.data.iplanner_format import read_env_folder
from dearllava.errors import DataFormatError
from dearllava.geometry.camera import IPLANNER_SIM_CAMERA, PinholeCamera
from dearllava.geometry.frames import (
    R_BASEALIGNED_FROM_OPTICAL,
    camera_mount,
    matrix_to_extrinsic7,
    se2_to_matrix,
)

START = 1_700_000_000_000_000_000  # ns
DEPTH = "/zed/zed_node/depth/depth_registered"
COMPRESSED = DEPTH + "/compressedDepth"
INFO = "/zed/zed_node/depth/camera_info"
ODOM = "/odom"
ZED_ODOM = "/zed/zed_node/odom"
RGB = "/zed/zed_node/rgb/color/rect/image"
OPTICAL = "zed_left_camera_frame_optical"


@dataclass
class Drive:
    ref: object  # the collect folder (Path)
    camera: PinholeCamera
    T_base_camera: np.ndarray
    poses: list  # T_world_base per frame
    depth: list  # float32 metres per frame
    rgb: list
    dt_ns: int


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """collect's folder for maze:1 (30 frames, 256 x 144) and the same drive rendered again."""
    from dearllava.sim.camera import Renderer
    from dearllava.sim.collect import CollectConfig, collect, route_poses
    from dearllava.sim.generators import build_world

    world = build_world("maze:1")  # static: no walking people, no overhangs (see test_cost_map_...)
    cfg = CollectConfig(frames=30, seed=3, image_scale=0.4, cloud_points=0, rgb=True)
    ref = tmp_path_factory.mktemp("bags") / "ref"
    collect(world, ref, cfg, progress=False)
    cam = IPLANNER_SIM_CAMERA.resized(round(640 * 0.4), round(360 * 0.4))
    T_bc = camera_mount(cfg.camera_height_m, cfg.camera_tilt_rad)
    renderer = Renderer(world, cam, T_bc)
    poses_iter = route_poses(world, cfg, np.random.default_rng(cfg.seed))  # collect's rng use
    dt = cfg.frame_spacing_m / cfg.speed_mps
    poses, depth, rgb = [], [], []
    for i in range(cfg.frames):
        T = se2_to_matrix(*next(poses_iter))
        f = renderer.render(T, time_s=i * dt, rgb=True, labels=False)
        poses.append(T)
        depth.append(f.depth.copy())
        rgb.append(f.rgb.copy())
    return Drive(ref, cam, T_bc, poses, depth, rgb, round(dt * 1e9))


def write_drive_bag(path, storage, d: Drive, depth="16UC1", frames=None, rgb=False, odom_shift_ns=0,
                    odom_frames=None, tf=True, depth_encoding_name=None, odom_child="base_link", odom_topic=ODOM):
    """Record ``d`` as a bag; ``depth`` is 16UC1, 32FC1 or compressed16 / compressed32 (compressedDepth PNG).

    ``odom_child="zed_camera_link", odom_topic=ZED_ODOM`` records the camera body's odometry instead of
    the base's (what the ZED wrapper publishes).
    """
    frames = range(len(d.poses)) if frames is None else frames
    odom_frames = frames if odom_frames is None else odom_frames
    T_base_link = np.eye(4)
    T_base_link[:3, :3] = d.T_base_camera[:3, :3] @ R_BASEALIGNED_FROM_OPTICAL.T
    T_base_link[:3, 3] = d.T_base_camera[:3, 3]
    T_link_optical = np.eye(4)
    T_link_optical[:3, :3] = R_BASEALIGNED_FROM_OPTICAL
    with BagRecorder(path, storage) as bag:
        ts = bag.typestore
        if tf:
            bag.write("/tf_static", M.TF_MESSAGE, M.make_tf_message(
                ts, [("base_link", "zed_camera_link", T_base_link), ("zed_camera_link", OPTICAL, T_link_optical)],
                START), START)
        last = len(d.poses) - 1
        for i in odom_frames:
            for k in range(4 if i < last else 1):  # 4x the frame rate, a sample at every frame stamp
                T = d.poses[i] if k == 0 else interpolate_pose(d.poses[i], d.poses[i + 1], k / 4)
                st = START + i * d.dt_ns + k * d.dt_ns // 4 + odom_shift_ns
                if odom_child != "base_link":
                    T = T @ T_base_link
                bag.write(odom_topic, M.ODOMETRY, M.make_odometry(ts, T, st, "odom", odom_child), st + 1_000_000)
        for i in frames:
            st = START + i * d.dt_ns
            bag.write(INFO, M.CAMERA_INFO, M.make_camera_info(ts, d.camera, st, OPTICAL), st + 2_000_000)
            if depth.startswith("compressed"):
                fmt, data = M.encode_compressed_depth(d.depth[i], "16UC1" if depth == "compressed16" else "32FC1",
                                                      depth_max=65.0 if depth == "compressed16" else 10.0)
                bag.write(COMPRESSED, M.COMPRESSED_IMAGE, M.make_compressed_image(ts, fmt, data, st, OPTICAL),
                          st + 5_000_000)
            else:
                msg = M.make_depth_image(ts, d.depth[i], st, OPTICAL, depth)
                if depth_encoding_name:
                    msg.encoding = depth_encoding_name
                bag.write(DEPTH, M.IMAGE, msg, st + 5_000_000)
            if rgb:
                bag.write(RGB, M.IMAGE, M.make_image(ts, d.rgb[i], "rgb8", st, OPTICAL), st + 3_000_000)
    return path


# ---------------------------------------------------------------------------- the three formats
@pytest.mark.parametrize("storage,depth,rgb", [("rosbag1", "16UC1", True), ("sqlite3", "32FC1", False),
                                               ("mcap", "compressed16", False)])
def test_bag_gives_what_collect_writes(drive, tmp_path, storage, depth, rgb):
    bag = write_drive_bag(tmp_path / ("drive.bag" if storage == "rosbag1" else "drive"), storage, drive, depth, rgb=rgb)
    topics = BagTopics(depth=COMPRESSED if depth.startswith("compressed") else DEPTH, rgb=RGB if rgb else None)
    # The bag is recorded at collect's own frame spacing, so every frame is kept (spacing 0).
    res = from_bag(bag, tmp_path / "env", FromBagConfig(topics=topics, frame_spacing_m=0))
    assert res.frames == 30 and res.matched == 30 and not res.unmatched_stamps and res.interpolated == 0
    assert (res.base_frame, res.camera_frame, res.odom_frame) == ("base_link", OPTICAL, "odom")

    ref, env = read_env_folder(drive.ref, require_map=True), read_env_folder(tmp_path / "env", require_map=True)
    np.testing.assert_allclose(env.odom, ref.odom, atol=1e-9)  # same poses
    np.testing.assert_allclose(env.T_base_camera, ref.T_base_camera, atol=1e-9)  # TF chain = collect's mount
    np.testing.assert_allclose(env.camera.K, ref.camera.K, atol=1e-9)
    worst = max(np.abs(env.load_depth(i) - ref.load_depth(i)).max() for i in range(30))
    assert worst <= 0.001 + 1e-6  # depth within 1 mm (measured: 0 for all three encodings)
    if rgb:
        assert all(np.array_equal(env.load_rgb(i), ref.load_rgb(i)) for i in range(30))
    else:
        assert env.rgb_paths is None
    report = json.loads((tmp_path / "env" / "from_bag.json").read_text())
    assert report["frames"] == 30 and report["bag"] == str(bag)


def test_cost_map_agrees_with_collects_within_a_cell(drive, tmp_path):
    """The map from the depth clouds vs collect's map of the world's meshes.

    Measured on this drive (maze:1, 30 frames): every obstacle point the camera saw lies in a cell
    collect's map calls occupied (its ESDF there is -0.025 m at most, i.e. inside), and every seen
    floor point lies within one cell (0.05 m) of collect's free space. Cells our map calls free
    reach at most ``free_fill_cells + 0.5`` cells into collect's obstacles: the hole filling (a
    2-cell closing) bridges obstacle interiors the camera never saw; without it (``free_fill_cells
    = 0``) the bound is half a cell. What differs by design: cells never seen are obstacles
    (iPlanner's rule), so our map is far more occupied (~69% vs 8% of cells) and the ESDF at the
    poses is lower where the robot never looked (behind it, around the start).
    """
    bag = write_drive_bag(tmp_path / "drive", "mcap", drive, "compressed16")
    cfg = FromBagConfig(topics=BagTopics(depth=COMPRESSED), frame_spacing_m=0, cloud_points=10**7)
    res = from_bag(bag, tmp_path / "env", cfg)
    ref_map = read_env_folder(drive.ref, require_map=True).load_costmap()
    cm, cloud = read_iplanner_maps(tmp_path / "env", "tsdf1", with_cloud=True)
    assert len(cloud) == res.cloud_points > 10000
    cell = cm.resolution
    obstacle, floor = split_terrain(cloud, CostMapConfig())
    assert ref_map.value_at(obstacle[:, :2], layer="esdf").max() <= cell
    assert ref_map.value_at(floor[:, :2], layer="esdf").min() >= -cell
    n = cm.cost.shape
    ii, jj = np.meshgrid(np.arange(n[0]), np.arange(n[1]), indexing="ij")
    centres = cm.index_to_world(np.stack([ii.ravel(), jj.ravel()], 1))
    ref_esdf = ref_map.value_at(centres, layer="esdf").reshape(n)
    free = cm.esdf > 0
    assert free.sum() > 10000
    assert ref_esdf[free].min() >= -(CostMapConfig().free_fill_cells + 0.5) * cell - 1e-6
    # The driven track is kept free (track_free_radius_m): no pose lies inside an obstacle.
    odom = read_env_folder(tmp_path / "env").odom
    assert cm.value_at(odom[:, :2], layer="esdf").min() > 0


def test_compressed_depth_32fc1_quantisation(drive, tmp_path):
    """32FC1 compressedDepth stores quantised inverse depth: error <= one step (depth^2 / A), 0 beyond depth_max."""
    bag = write_drive_bag(tmp_path / "d", "mcap", drive, "compressed32", frames=range(3))
    from_bag(bag, tmp_path / "env", FromBagConfig(topics=BagTopics(depth=COMPRESSED), frame_spacing_m=0))
    env = read_env_folder(tmp_path / "env")
    for i in range(3):
        got, want = env.load_depth(i), np.round(drive.depth[i] * 1000) / 1000
        near = (want > 0) & (want < 10.0)
        step = want[near] ** 2 / (100.0 * 101.0)
        assert (np.abs(got[near] - want[near]) <= step + 0.0011).all()
        assert (got[want >= 10.0] == 0).all()


def test_frames_spaced_like_collect_and_unmatched_reported(drive, tmp_path):
    # Default spacing 0.4 m on a recording already 0.4 m apart along the (curved) route keeps only
    # frames whose straight-line distance from the last kept one reaches 0.4 m.
    bag = write_drive_bag(tmp_path / "d.bag", "rosbag1", drive, odom_frames=range(20))
    res = from_bag(bag, tmp_path / "env", FromBagConfig(topics=BagTopics()))
    odom = read_env_folder(tmp_path / "env").odom
    steps = np.hypot(*np.diff(odom[:, :2], axis=0).T)
    assert (steps >= 0.4 - 1e-9).all() and steps.max() < 0.85
    # Odometry stops after frame 19: frames 20..29 have none within 0.05 s (19's last sample is at
    # frame 19's stamp; 20 is 0.4 s later) and are listed, not paired.
    assert res.matched == 20 and len(res.unmatched_stamps) == 10
    assert res.unmatched_stamps[0] == M.fmt_stamp(START + 20 * drive.dt_ns)
    assert res.frames + res.skipped_by_spacing == 20
    ref = read_env_folder(drive.ref).odom
    assert all(np.abs(ref[:20] - o).max(axis=1).min() < 1e-9 for o in odom)  # a subset of collect's frames


def test_synchronise_interpolates_and_spacing_unit():
    # Odometry at 30 Hz on a constant-yaw-rate arc; depth stamps in between are interpolated.
    t_odom = np.arange(0, 3_000_000_000, 33_333_333, dtype=np.int64)

    def pose(t):
        s = t / 1e9
        return se2_to_matrix(2.0 * np.sin(s / 2), 2.0 * (1 - np.cos(s / 2)), s / 2)  # 1 m/s, radius 2

    odom = np.stack([pose(t) for t in t_odom])
    depth_t = [int(t) for t in np.arange(10_000_000, 2_900_000_000, 100_000_000)] + [5_000_000_000]
    matches, unmatched = synchronise(depth_t, t_odom, odom, 0.05)
    assert unmatched == [len(depth_t) - 1]  # 5 s: 2 s after the last odometry
    assert all(m.interpolated for m in matches)
    for m in matches:
        want = pose(m.stamp)
        assert np.abs(m.T_odom_base[:3, 3] - want[:3, 3]).max() < 2e-4  # chord error at 30 Hz
        assert np.abs(m.T_odom_base[:3, :3] - want[:3, :3]).max() < 1e-9  # slerp is exact on a constant rate
    kept = select_spaced(matches, 0.4)
    steps = [np.hypot(*(b.T_odom_base[:2, 3] - a.T_odom_base[:2, 3])) for a, b in itertools.pairwise(kept)]
    assert min(steps) >= 0.4 and max(steps) < 0.5  # depth every 0.1 m


def test_odometry_of_the_camera_body_is_moved_to_the_base_frame(drive, tmp_path, capsys):
    bag = write_drive_bag(tmp_path / "d", "mcap", drive, frames=range(4), odom_child="zed_camera_link",
                          odom_topic=ZED_ODOM)
    assert main(["data", "from-bag", str(bag), "--out", str(tmp_path / "env"), "--odom-topic", ZED_ODOM,
                 "--base-frame", "base_link",
                 "--frame-spacing", "0", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["frames"] == 4 and report["base_frame"] == "base_link"
    env, ref = read_env_folder(tmp_path / "env"), read_env_folder(drive.ref)
    np.testing.assert_allclose(env.odom, ref.odom[:4], atol=1e-9)
    np.testing.assert_allclose(env.T_base_camera, ref.T_base_camera, atol=1e-9)


# -------------------------------------------------------------------------------------- bad bags
def test_missing_topic_unknown_encoding_no_overlap_truncated(drive, tmp_path, capsys):
    small = range(4)
    good = write_drive_bag(tmp_path / "good.bag", "rosbag1", drive, frames=small)

    with pytest.raises(DataFormatError, match=r"no topic /robot/odom \(odometry\).*the bag has: /odom, /tf_static"):
        from_bag(good, tmp_path / "e1", FromBagConfig(topics=BagTopics(odometry="/robot/odom")))
    assert main(["data", "from-bag", str(good), "--out", str(tmp_path / "e1"), "--depth-topic", "/cam/depth"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "no topic /cam/depth (depth)" in err

    enc = write_drive_bag(tmp_path / "enc", "sqlite3", drive, frames=small, depth_encoding_name="yuv422")
    with pytest.raises(DataFormatError, match=rf"{DEPTH} at stamp {M.fmt_stamp(START)}: unknown image encoding"):
        from_bag(enc, tmp_path / "e2", FromBagConfig(frame_spacing_m=0))

    late = write_drive_bag(tmp_path / "late", "mcap", drive, frames=small, odom_shift_ns=100 * 10**9)
    with pytest.raises(DataFormatError, match=rf"{ODOM}: no odometry within 0.05 s of any depth stamp.*"
                                              rf"odometry {M.fmt_stamp(START + 100 * 10**9)}"):
        from_bag(late, tmp_path / "e3", FromBagConfig())

    notf = write_drive_bag(tmp_path / "notf.bag", "rosbag1", drive, frames=small, tf=False)
    with pytest.raises(DataFormatError, match="no topic /tf_static .*--extrinsic"):
        from_bag(notf, tmp_path / "e4", FromBagConfig())
    ext = [float(v) for v in matrix_to_extrinsic7(drive.T_base_camera)]
    assert from_bag(notf, tmp_path / "e4", FromBagConfig(extrinsic=tuple(ext), frame_spacing_m=0)).frames == 4

    for name, storage in (("cut.bag", "rosbag1"), ("cut_mcap", "mcap"), ("cut_db3", "sqlite3")):
        bag = write_drive_bag(tmp_path / name, storage, drive, frames=small)
        data_file = bag if bag.is_file() else next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))
        raw = data_file.read_bytes()
        data_file.write_bytes(raw[: len(raw) // 2])
        with pytest.raises(DataFormatError) as err:
            from_bag(bag, tmp_path / f"e_{name}", FromBagConfig())
        msg = str(err.value)
        assert "\n" not in msg and (str(bag) in msg or DEPTH in msg or ODOM in msg), msg


# ------------------------------------------------------------------------------- CLI and trainer
def test_cli_from_bag_then_train_accepts_it(drive, tmp_path, capsys):
    bag = write_drive_bag(tmp_path / "drive", "sqlite3", drive, "32FC1")
    env = tmp_path / "env"
    assert main(["data", "from-bag", str(bag), "--out", str(env), "--frame-spacing", "0"]) == 0
    out = capsys.readouterr().out
    assert "wrote 30 frames" in out and "cost map" in out
    assert main(["data", "info", str(env)]) == 0
    capsys.readouterr()
    run = tmp_path / "run"
    assert main(["train", "--planner", "iplanner", "--data", str(env), "--out", str(run), "--max-steps", "2",
                 "--epochs", "1", "--batch-size", "2", "--num-workers", "0", "--no-progress"]) == 0
    assert (run / "last" / "config.json").is_file()
