"""Training goal sources: odometry (unchanged), free-space and mixed goals on a collected folder; statistics; CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from scipy import ndimage

from dearllava.costmap.build import costmap_from_occupancy
from dearllava.data.dataset import DatasetConfig, PlannerDataset, goals_for_folder
from dearllava.data.goals import FreeSpaceSampling, freespace_goals, goal_statistics
from dearllava.data.iplanner_format import IPLANNER_MAP_NAME, EnvFolderWriter
from dearllava.errors import ConfigError, DataFormatError
from dearllava.geometry.camera import PinholeCamera
from dearllava.geometry.frames import matrix_to_pose7, pose7_to_matrix, se2_to_matrix

NO_WRITE = {"persist_split": False}


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    """40 frames of the simulator's indoor:1 world (real collected folder with its ESDF cost map)."""
    from dearllava.sim.collect import CollectConfig, collect
    from dearllava.sim.generators import build_world

    path = tmp_path_factory.mktemp("goals") / "indoor_1"
    collect(build_world("indoor:1"), path, CollectConfig(frames=40, seed=3, image_scale=0.1, cloud_points=0),
            progress=False)
    return path


def to_world(goals: np.ndarray, odom: np.ndarray) -> np.ndarray:
    T = np.stack([np.asarray(pose7_to_matrix(o), dtype=np.float64) for o in odom])
    return np.einsum("nij,nj->ni", T[:, :3, :3], goals.astype(np.float64)) + T[:, :3, 3]


def item_odom(ds: PlannerDataset) -> np.ndarray:
    return np.stack([ds.envs[k].odom[i] for k, i in ds._rows])


def test_odometry_default_is_unchanged(collected):
    assert DatasetConfig().goal_source == "odometry"
    a = DatasetConfig().aheads
    for split in ("train", "val", "all"):
        ds = PlannerDataset(collected, split, DatasetConfig(**NO_WRITE))
        g = goals_for_folder(ds.envs[0].odom, a)
        want = np.asarray([g[i, s] for _, i in ds._rows[:: len(a)] for s in range(len(a))], dtype=np.float32)
        np.testing.assert_array_equal(ds.goals, want)
        assert not ds.goal_from_freespace.any()
        # Free-space parameters do not touch odometry goals.
        other = PlannerDataset(collected, split, DatasetConfig(goal_source="odometry", goal_max_distance=3.0,
                                                               goal_seed=9, **NO_WRITE))
        np.testing.assert_array_equal(other.goals, ds.goals)
        np.testing.assert_array_equal(other._rows, ds._rows)


def test_freespace_goals_lie_in_reachable_free_space(collected):
    cfg = DatasetConfig(goal_source="freespace", **NO_WRITE)
    ds = PlannerDataset(collected, "all", cfg)
    odo = PlannerDataset(collected, "all", DatasetConfig(**NO_WRITE))
    assert len(ds) == len(odo) == 40 * len(cfg.aheads)
    np.testing.assert_array_equal(ds._rows, odo._rows)  # same pairs, same order
    assert ds.goal_from_freespace.all()
    cm = ds.costmaps[0]
    odom = item_odom(ds)
    world = to_world(ds.goals, odom)
    assert cm.contains(world[:, :2]).all()
    assert (cm.value_at(world[:, :2]) <= cfg.goal_max_cost).all()
    labels, _ = ndimage.label(cm.cost < cfg.goal_passable_cost)
    assert len(np.unique(labels[tuple(cm.world_to_index(world[:, :2]).T)])) == 1
    assert len(np.unique(labels[tuple(cm.world_to_index(odom[:, :2]).T)])) == 1  # ... the robot's component
    d = np.hypot(ds.goals[:, 0], ds.goals[:, 1])
    assert d.min() >= cfg.goal_min_distance - 1e-4 and d.max() <= cfg.goal_max_distance + 1e-4
    # Flat floor, level robot: goals sit on the floor like odometry goals (z = 0 in the base frame).
    np.testing.assert_allclose(ds.goals[:, 2], 0.0, atol=1e-5)
    np.testing.assert_allclose(world[:, 2], odom[:, 2], atol=1e-5)


def test_freespace_covers_far_side_and_behind(collected):
    odo = PlannerDataset(collected, "all", DatasetConfig(**NO_WRITE)).goal_statistics()
    fs = PlannerDataset(collected, "all", DatasetConfig(goal_source="freespace", **NO_WRITE)).goal_statistics()
    assert odo["share_far"] == 0.0 and fs["share_far"] > 0.15
    assert fs["share_behind"] > 0.3 > odo["share_behind"]
    assert fs["share_side"] > 0.25
    assert fs["max_distance_m"] > 10.0 and fs["median_distance_m"] > odo["median_distance_m"] + 1.0
    assert fs["share_freespace"] == 1.0 and odo["share_freespace"] == 0.0
    # Stratified: each image has near and far goals (slot k in the k-th distance band).
    ds = PlannerDataset(collected, "all", DatasetConfig(goal_source="freespace", **NO_WRITE))
    d = np.hypot(ds.goals[:, 0], ds.goals[:, 1]).reshape(-1, 5)
    edges = 0.5 + 11.5 * np.arange(6) / 5
    inside = (d >= edges[:-1] - 1e-4) & (d <= edges[1:] + 1e-4)
    assert inside.mean() > 0.9  # the rest fell back to the whole range (band without free cells)


def test_freespace_goals_are_deterministic_and_split_independent(collected):
    cfg = DatasetConfig(goal_source="freespace", **NO_WRITE)
    a = PlannerDataset(collected, "all", cfg)
    b = PlannerDataset(collected, "all", DatasetConfig(goal_source="freespace", **NO_WRITE))
    np.testing.assert_array_equal(a.goals, b.goals)
    c = PlannerDataset(collected, "all", DatasetConfig(goal_source="freespace", goal_seed=1, **NO_WRITE))
    assert not np.allclose(a.goals, c.goals)
    by_pair = {(int(i), s % 5): a.goals[s] for s, (_, i) in enumerate(a._rows)}
    for split in ("train", "val"):  # fixed per (frame, slot): validation goals do not depend on the split
        ds = PlannerDataset(collected, split, cfg)
        for s, (_, i) in enumerate(ds._rows):
            np.testing.assert_array_equal(ds.goals[s], by_pair[(int(i), s % 5)])
        assert torch.equal(ds[0]["goal"], ds[0]["goal"])


def test_mixed_takes_each_pair_from_one_source(collected):
    odo = PlannerDataset(collected, "all", DatasetConfig(**NO_WRITE))
    fs = PlannerDataset(collected, "all", DatasetConfig(goal_source="freespace", **NO_WRITE))
    mx = PlannerDataset(collected, "all", DatasetConfig(goal_source="mixed", freespace_fraction=0.3, **NO_WRITE))
    pick = mx.goal_from_freespace
    assert 0.15 < pick.mean() < 0.45
    np.testing.assert_array_equal(mx.goals[pick], fs.goals[pick])
    np.testing.assert_array_equal(mx.goals[~pick], odo.goals[~pick])
    none = PlannerDataset(collected, "all", DatasetConfig(goal_source="mixed", freespace_fraction=0.0, **NO_WRITE))
    np.testing.assert_array_equal(none.goals, odo.goals)
    every = PlannerDataset(collected, "all", DatasetConfig(goal_source="mixed", freespace_fraction=1.0, **NO_WRITE))
    np.testing.assert_array_equal(every.goals, fs.goals)


def test_freespace_items_go_through_the_loss(collected):
    from dearllava.geometry.spline import straight_reference
    from dearllava.losses import ImperativeLossConfig, imperative_loss

    ds = PlannerDataset(collected, "train", DatasetConfig(goal_source="mixed", **NO_WRITE))
    batch = torch.utils.data.default_collate([ds[k] for k in range(0, len(ds), 7)])
    traj = straight_reference(batch["goal"], 51)
    fear = torch.full((traj.shape[0],), 0.5)
    terms = imperative_loss(traj, fear, batch["goal"], batch["odom"], ds.bank(), batch["map_index"],
                            ImperativeLossConfig())
    assert torch.isfinite(terms.total) and float(terms.goal) < 1e-4  # ends on the goal


CAM = PinholeCamera(8, 6, 5.0, 5.0, 3.5, 2.5)


def walled_env(path, poses):
    """A 10 x 10 m box (0.1 m cells, origin (0, 0)) with a closed 3 x 3 m room at x, y in 6..9 m."""
    w = EnvFolderWriter(path, IPLANNER_MAP_NAME, CAM, np.eye(4))
    for p in poses:
        w.add_frame(np.full((6, 8), 2.0, np.float32), p)
    occ = np.zeros((100, 100), dtype=bool)
    occ[:2, :] = occ[-2:, :] = occ[:, :2] = occ[:, -2:] = True
    occ[55:58, 55:95] = occ[92:95, 55:95] = occ[55:95, 55:58] = occ[55:95, 92:95] = True
    w.finish(costmap_from_occupancy(occ, (0.0, 0.0), 0.1))
    return path


def poses_at(*xyyaw):
    return [np.asarray(matrix_to_pose7(se2_to_matrix(x, y, yaw)), dtype=np.float64) for x, y, yaw in xyyaw]


def test_reachable_keeps_goals_out_of_closed_rooms(tmp_path):
    env = walled_env(tmp_path / "e", poses_at((2, 2, 0.3), (3, 4, 2.0), (4, 2.5, -1.0)))

    def room(g):
        return (g[:, 0] > 5.6) & (g[:, 0] < 9.4) & (g[:, 1] > 5.6) & (g[:, 1] < 9.4)

    n_in = {}
    for reach in (True, False):
        cfg = DatasetConfig(goal_source="freespace", goal_reachable=reach, max_episode=50, goal_step=1, **NO_WRITE)
        ds = PlannerDataset(env, "all", cfg)
        world = to_world(ds.goals, item_odom(ds))
        assert (ds.costmaps[0].value_at(world[:, :2]) <= 0.25).all()
        n_in[reach] = int(room(world).sum())
    assert n_in[True] == 0 and n_in[False] > 0


def test_bearing_limit_and_distance_range(tmp_path):
    env = walled_env(tmp_path / "e", poses_at((2, 2, 0.5), (2.5, 3, 1.0)))
    cfg = DatasetConfig(goal_source="freespace", goal_max_bearing=math.pi / 2, goal_min_distance=1.0,
                        goal_max_distance=4.0, max_episode=40, goal_step=1, **NO_WRITE)
    g = PlannerDataset(env, "all", cfg).goals
    d = np.hypot(g[:, 0], g[:, 1])
    assert (g[:, 0] >= -1e-4).all() and d.min() >= 1.0 - 1e-4 and d.max() <= 4.0 + 1e-4


def test_ground_layer_sets_goal_height(tmp_path):
    from dearllava.costmap.grid import CostMap

    cost = np.zeros((60, 60), np.float32)
    ground = np.zeros((60, 60), np.float32)
    ground[30:, :] = 0.4  # a 0.4 m step up at world x = 3 m
    cm = CostMap(cost, 0.1, (0.0, 0.0), ground=ground)
    odom = np.asarray([[1.0, 3.0, 0.2, 0.0, 0.0, 0.0, 1.0]])  # base 0.2 m above the floor map
    g, valid = freespace_goals(odom, cm, 40, np.random.default_rng(0), FreeSpaceSampling(max_distance=4.0))
    assert valid.all()
    world_x = g[0, :, 0] + 1.0
    np.testing.assert_allclose(g[0, :, 2], np.where(world_x >= 3.0, 0.4, 0.0), atol=1e-6)


def test_pose_outside_the_map_keeps_odometry_goals(collected, caplog):
    from dearllava.data.iplanner_format import read_env_folder

    env = read_env_folder(collected, require_map=True)
    odom = env.odom[:3].copy()
    odom[1, 0] += 1000.0  # far outside the map
    g, valid = freespace_goals(odom, env.load_costmap(), 5, np.random.default_rng(0))
    assert valid[[0, 2]].all() and not valid[1].any() and (g[1] == 0).all()


def test_goal_options_are_validated(tmp_path):
    for bad in ({"goal_source": "random"}, {"freespace_fraction": 1.5}, {"goal_min_distance": 5.0, "goal_max_distance": 4.0},
                {"goal_max_bearing": 4.0}, {"goal_max_cost": 0.6}):
        with pytest.raises(ConfigError):
            DatasetConfig(**bad)
    w = EnvFolderWriter(tmp_path / "nomap", IPLANNER_MAP_NAME, CAM, np.eye(4))
    w.add_frame(np.ones((6, 8)), poses_at((0, 0, 0))[0])
    w.finish(None)
    with pytest.raises(DataFormatError, match="needs the folder's cost map"):
        PlannerDataset(tmp_path / "nomap", "all", DatasetConfig(goal_source="freespace"), require_maps=False)
    cfg = DatasetConfig(goal_source="mixed", image_size=(72, 128), goal_seed=3)
    assert DatasetConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    with pytest.raises(ConfigError, match="unknown"):
        DatasetConfig.from_dict({"goal_sauce": "x"})


def test_goal_statistics_by_hand():
    g = np.array([[3.0, 0.0, 0.0], [0.0, 9.0, 0.1], [-1.0, 0.0, 0.0], [-6.0, 8.0, 0.0]])
    s = goal_statistics(g)
    assert s["count"] == 4 and s["median_distance_m"] == pytest.approx(6.0)  # distances 3, 9, 1, 10
    assert s["max_distance_m"] == pytest.approx(10.0)
    assert (s["share_far"], s["share_behind"], s["share_side"]) == (0.5, 0.5, 0.5)  # side: (0, 9) and (-6, 8) at 127 deg
    assert goal_statistics(np.zeros((0, 3)))["count"] == 0


def test_data_info_reports_goal_statistics(collected, capsys):
    from dearllava.cli.main import main

    assert main(["data", "info", str(collected), "--json", "--goal-source", "freespace"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["goals"]["source"] == "freespace" and info["goals"]["count"] == 200
    assert info["goals"]["share_behind"] > 0.3
    assert main(["data", "info", str(collected)]) == 0
    assert "goals       odometry: median" in capsys.readouterr().out


def test_train_cli_persists_goal_source_for_resume(iplanner_env_dir, tmp_path, capsys):
    from dearllava.cli.main import main

    out = tmp_path / "run"
    base = ["train", "--data", str(iplanner_env_dir), "--out", str(out), "--batch-size", "4", "--max-steps", "1",
            "--max-val-steps", "1", "--num-workers", "0", "--cpu", "--no-progress"]
    assert main([*base, "--epochs", "1", "--goal-source", "mixed", "--freespace-fraction", "0.4"]) == 0
    assert "goals (mixed)" in capsys.readouterr().out
    saved = json.loads((out / "last" / "data_config.json").read_text())
    assert saved["goal_source"] == "mixed" and saved["freespace_fraction"] == 0.4
    # A resumed run without goal options trains on the same goals.
    assert main([*base, "--epochs", "2", "--resume"]) == 0
    assert "goals (mixed)" in capsys.readouterr().out
    assert json.loads((out / "best" / "data_config.json").read_text())["goal_source"] == "mixed"
    # Asking for another source on resume is refused (one line, exit 2).
    assert main([*base, "--epochs", "3", "--resume", "--goal-source", "odometry"]) == 2
    assert "trained with goal_source='mixed'" in capsys.readouterr().err
