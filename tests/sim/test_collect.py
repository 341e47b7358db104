"""Data collection writes an iPlanner env folder that PlannerDataset reads unchanged; the CLI commands."""

import numpy as np
import pytest

from dearllava.cli.main import main
from dearllava.data.dataset import PlannerDataset
from dearllava.data.iplanner_format import read_env_folder, read_odometry
from dearllava.geometry.frames import pose7_to_matrix
from dearllava.sim.collect import CollectConfig, collect
from dearllava.sim.generators import build_world
from dearllava.sim.routes import RoutePlanner


def test_collect_folder_is_read_by_planner_dataset(tmp_path):
    world = build_world("indoor:1")
    summary = collect(world, tmp_path / "env", CollectConfig(frames=30, seed=3, image_scale=0.25,
                                                            cloud_points=2000), progress=False)
    assert summary["frames"] == 30 and summary["fps"] > 0
    env = read_env_folder(tmp_path / "env", require_map=True)
    assert env.num_frames == 30
    depth = env.load_depth(0)
    assert depth.shape == (90, 160) and (depth > 0).mean() > 0.5
    # frames lie on collision-free route points ~0.4 m apart
    odom = read_odometry(tmp_path / "env" / "odom_ground_truth.txt")
    grid = world.occupancy(0.1)
    assert not grid.is_occupied(odom[:, :2]).any()
    steps = np.linalg.norm(np.diff(odom[:, :2], axis=0), axis=1)
    assert np.median(steps) == pytest.approx(0.4, abs=0.05)
    ds = PlannerDataset([tmp_path / "env"], split="all")
    item = ds[0]
    assert tuple(item["depth"].shape) == (1, 90, 160)
    assert len(ds.costmaps) == 1
    cm = ds.costmaps[0]
    assert cm.value_at(odom[:5, :2]).max() < 0.5  # poses are in low-cost free space


def test_collect_is_deterministic_per_seed(tmp_path):
    world = build_world("maze:1")
    cfg = CollectConfig(frames=5, seed=1, image_scale=0.1, cloud_points=0)
    collect(world, tmp_path / "a", cfg, progress=False)
    collect(world, tmp_path / "b", cfg, progress=False)
    a = read_odometry(tmp_path / "a" / "odom_ground_truth.txt")
    b = read_odometry(tmp_path / "b" / "odom_ground_truth.txt")
    np.testing.assert_array_equal(a, b)
    T = pose7_to_matrix(a[0])
    assert abs(T[2, 3]) < 1e-9  # robot base on the floor


def test_route_planner_keeps_clearance():
    world = build_world("office:0")
    rp = RoutePlanner(world, clearance=0.6)
    rng = np.random.default_rng(0)
    path = rp.path(rp.sample_cell(rng), rp.sample_cell(rng))
    assert np.linalg.norm(np.diff(path, axis=0), axis=1).max() < 0.15
    from dearllava.sim.freespace import clearance_map
    d = clearance_map(rp.grid)
    ij = rp.grid.world_to_index(path)
    assert d[ij[:, 0], ij[:, 1]].min() > 0.6


def test_cli_collect_export_show(tmp_path, capsys):
    assert main(["collect", "--world", "maze", "--seed", "2", "--frames", "4", "--out", str(tmp_path / "e"),
                 "--image-scale", "0.1", "--no-progress"]) == 0
    assert (tmp_path / "e" / "depth" / "3.png").exists()
    assert main(["world", "export", "forest", "--seed", "1", "--out", str(tmp_path / "f")]) == 0
    assert (tmp_path / "f" / "world.json").exists()
    assert main(["world", "show", str(tmp_path / "f"), "--out", str(tmp_path / "top.png")]) == 0
    assert (tmp_path / "top.png").stat().st_size > 10000
    assert main(["world", "show", "nowhere:1", "--out", str(tmp_path / "x.png")]) == 2
    assert "unknown world family" in capsys.readouterr().err
