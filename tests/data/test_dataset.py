"""PlannerDataset: iPlanner pair counting, goal transforms (with rotation), split persistence, items."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from dearllava.costmap.build import costmap_from_occupancy
from dearllava.data.dataset import DatasetConfig, PlannerDataset, split_file
from dearllava.data.iplanner_format import IPLANNER_MAP_NAME, EnvFolderWriter
from dearllava.errors import DataFormatError
from dearllava.geometry.camera import PinholeCamera
from dearllava.geometry.frames import matrix_to_pose7, se2_to_matrix

CAM = PinholeCamera(8, 6, 5.0, 5.0, 3.5, 2.5)


def pose(x, y, z, yaw):
    p = matrix_to_pose7(se2_to_matrix(x, y, yaw))
    p[2] = z
    return p


# Frame 0 at the origin facing +x; frame 1 at (1, 0) facing +y (yaw 90 deg); frame 2 at (1, 2)
# facing +y; frame 3 at (1, 2, z=0.5) facing -x (yaw 180 deg).
POSES = [pose(0, 0, 0, 0), pose(1, 0, 0, math.pi / 2), pose(1, 2, 0, math.pi / 2), pose(1, 2, 0.5, math.pi)]


def write_env(path, poses=POSES, depth_values=None):
    w = EnvFolderWriter(path, IPLANNER_MAP_NAME, CAM, np.eye(4))
    for k, p in enumerate(poses):
        d = np.full((6, 8), 2.0, np.float32) if depth_values is None else depth_values[k]
        w.add_frame(d, p)
    occ = np.zeros((30, 30), dtype=bool)
    occ[25:, :] = True
    w.finish(costmap_from_occupancy(occ, (-1.5, -1.0), 0.1))
    return path


def test_default_pair_count_on_fixture(iplanner_env_dir):
    cfg = DatasetConfig()
    assert cfg.aheads == [1, 6, 11, 16, 21]
    ds_all = PlannerDataset(iplanner_env_dir, "all")
    tr, va = PlannerDataset(iplanner_env_dir, "train"), PlannerDataset(iplanner_env_dir, "val")
    assert len(ds_all) == 8 * 5
    assert (tr.num_images, va.num_images) == (7, 1)  # round(0.1 * 8) = 1 image, at least 1
    assert (len(tr), len(va)) == (35, 5)


def test_goals_hand_computed_with_rotation(tmp_path):
    env = write_env(tmp_path / "e")
    ds = PlannerDataset(env, "all", DatasetConfig(max_episode=3, goal_step=1))
    assert len(ds) == 4 * 3
    got = {(int(ds[k]["frame_index"]), j): ds[k]["goal"].numpy() for j, k in zip([1, 2, 3] * 4, range(len(ds)))}
    expected = {
        (0, 1): [1, 0, 0],  # frame 1 seen from frame 0
        (0, 2): [1, 2, 0],
        (0, 3): [1, 2, 0.5],
        (1, 1): [2, 0, 0],  # frame 1 faces +y: world +y is its +x
        (1, 2): [2, 0, 0.5],
        (1, 3): [2, 0, 0.5],  # min(1 + 3, N - 1) = 3
        (2, 1): [0, 0, 0.5],
        (2, 2): [0, 0, 0.5],
        (2, 3): [0, 0, 0.5],
        (3, 1): [0, 0, 0],  # last frame: goal is itself
        (3, 2): [0, 0, 0],
        (3, 3): [0, 0, 0],
    }
    for key, want in expected.items():
        np.testing.assert_allclose(got[key], want, atol=1e-6, err_msg=str(key))
    # Reversed path, frame 0 (old frame 3 at (1, 2, 0.5) facing -x), 3 ahead = old frame 0.
    ds3 = PlannerDataset(write_env(tmp_path / "r", poses=POSES[::-1]), "all", DatasetConfig(max_episode=3, goal_step=1))
    item = ds3[2]  # items are frame-major: (frame 0, ahead 1), (0, 2), (0, 3), (1, 1), ...
    np.testing.assert_allclose(item["goal"].numpy(), [1.0, 2.0, -0.5], atol=1e-6)
    np.testing.assert_allclose(item["odom"].numpy(), POSES[3], atol=1e-6)
    # A 45 degree heading: (1, 0, 0.2) seen from the origin facing north-east.
    ds45 = PlannerDataset(
        write_env(tmp_path / "d", poses=[pose(0, 0, 0, math.pi / 4), pose(1, 0, 0.2, 0)]),
        "all",
        DatasetConfig(max_episode=1, goal_step=1),
    )
    np.testing.assert_allclose(ds45[0]["goal"].numpy(), [math.sqrt(0.5), -math.sqrt(0.5), 0.2], atol=1e-6)


def test_split_persisted_and_reused(tmp_path):
    env = write_env(tmp_path / "e", poses=[pose(0.3 * k, 0, 0, 0) for k in range(20)])
    cfg = DatasetConfig(seed=3)
    tr = PlannerDataset(env, "train", cfg)
    f = split_file(env, 3)
    assert f.name == "split_seed3.json" and f.is_file()
    data = json.loads(f.read_text())
    assert data["num_images"] == 20 and len(data["val"]) == 2 and len(data["train"]) == 18
    assert sorted(data["train"] + data["val"]) == list(range(20))
    assert {int(tr[k]["frame_index"]) for k in range(len(tr))} == set(data["train"])
    # Edit the persisted split (still consistent): a new dataset must follow the file.
    new_val = [i for i in range(20) if i not in data["val"]][:2]
    f.write_text(json.dumps(dict(data, val=new_val, train=[i for i in range(20) if i not in new_val])))
    va = PlannerDataset(env, "val", cfg)
    assert {int(va[k]["frame_index"]) for k in range(len(va))} == set(new_val)
    # Another seed draws (and writes) another split.
    PlannerDataset(env, "val", DatasetConfig(seed=4))
    assert split_file(env, 4).is_file()
    assert json.loads(split_file(env, 4).read_text())["seed"] == 4
    # A split file that no longer matches the folder (image count) is replaced.
    f.write_text(json.dumps(dict(data, num_images=19)))
    PlannerDataset(env, "train", cfg)
    assert json.loads(f.read_text())["num_images"] == 20


def test_a_run_asking_another_fraction_says_so_and_keeps_the_file(tmp_path, caplog):
    """The loss gap reads every image (val_fraction 0, not persisted): the saved 0.1 split stays, and the log
    says why it was not used instead of blaming the folder."""
    import logging

    env = write_env(tmp_path / "e", poses=[pose(0.3 * k, 0, 0, 0) for k in range(20)])
    PlannerDataset(env, "train", DatasetConfig(seed=0))
    saved = split_file(env, 0).read_text()
    with caplog.at_level(logging.INFO, logger="dearllava.data.dataset"):
        every = PlannerDataset(env, "all", DatasetConfig(seed=0, val_fraction=0.0, persist_split=False))
    assert len(every) > 0 and split_file(env, 0).read_text() == saved
    (rec,) = [r for r in caplog.records if "split_seed0.json" in r.getMessage()]
    assert rec.levelno == logging.INFO and "val_fraction 0.1" in rec.getMessage() and "asks for val_fraction 0.0" in rec.getMessage()
    assert "the file is kept" in rec.getMessage()
    # persisted: a warning, and the new split is saved
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="dearllava.data.dataset"):
        PlannerDataset(env, "train", DatasetConfig(seed=0, val_fraction=0.25))
    (rec,) = [r for r in caplog.records if "split_seed0.json" in r.getMessage()]
    assert rec.levelno == logging.WARNING and "saved there" in rec.getMessage()
    assert json.loads(split_file(env, 0).read_text())["val_fraction"] == 0.25


def test_split_files_are_deterministic(tmp_path):
    a = write_env(tmp_path / "a", poses=[pose(0.3 * k, 0, 0, 0) for k in range(30)])
    b = write_env(tmp_path / "b", poses=[pose(0.3 * k, 0, 0, 0) for k in range(30)])
    PlannerDataset(a, "train")
    PlannerDataset(b, "train")
    assert json.loads(split_file(a, 0).read_text())["val"] == json.loads(split_file(b, 0).read_text())["val"]


def test_depth_cleaning_no_nan(tmp_path):
    d = np.full((6, 8), 3.0, np.float32)
    d[0, 0], d[0, 1], d[0, 2], d[0, 3] = np.nan, np.inf, 12.0, 9.5
    env = write_env(tmp_path / "e", poses=POSES[:2], depth_values=[d, d])
    item = PlannerDataset(env, "all", DatasetConfig(max_depth=10.0))[0]
    depth = item["depth"]
    assert depth.shape == (1, 6, 8) and depth.dtype == torch.float32
    assert torch.isfinite(depth).all()
    assert depth[0, 0, :4].tolist() == [0.0, 0.0, 0.0, 9.5]  # NaN/inf written as 0; 12 m > max_depth -> 0
    assert depth[0, 3, 3].item() == pytest.approx(3.0)


def test_resize_and_rgb(iplanner_env_factory):
    env = iplanner_env_factory("rgb", num_frames=3, with_rgb=True)
    ds = PlannerDataset(env, "all", DatasetConfig(image_size=(72, 128), modality="both"))
    item = ds[0]
    assert item["depth"].shape == (1, 72, 128) and item["rgb"].shape == (3, 72, 128)
    assert 0.0 <= item["rgb"].min() and item["rgb"].max() <= 1.0
    assert ds.image_size == (72, 128)
    assert "depth" not in PlannerDataset(env, "all", DatasetConfig(modality="rgb"))[0]


def test_rgb_modality_needs_rgb(iplanner_env_dir):
    with pytest.raises(DataFormatError, match="needs RGB images"):
        PlannerDataset(iplanner_env_dir, "train", DatasetConfig(modality="rgb"))


def test_multiple_env_folders(tmp_path, iplanner_env_factory):
    a = iplanner_env_factory("a", num_frames=4)
    b = write_env(tmp_path / "b")
    ds = PlannerDataset([a, b], "all", DatasetConfig(image_size=(6, 8)))
    assert len(ds) == 4 * 5 + 4 * 5
    idx = [int(ds[k]["map_index"]) for k in range(len(ds))]
    assert idx == [0] * 20 + [1] * 20
    assert len(ds.costmaps) == 2 and ds.costmaps[1].shape == (30, 30)
    bank = ds.bank("cpu")
    assert len(bank) == 2
    batch = torch.utils.data.default_collate([ds[0], ds[25]])
    assert batch["depth"].shape == (2, 1, 6, 8) and batch["map_index"].tolist() == [0, 1]


def test_missing_map_is_an_error_for_training(tmp_path):
    w = EnvFolderWriter(tmp_path / "e", IPLANNER_MAP_NAME, CAM, np.eye(4))
    w.add_frame(np.ones((6, 8)), POSES[0])
    w.finish(None)
    with pytest.raises(DataFormatError, match="no cost map"):
        PlannerDataset(tmp_path / "e", "train")
    assert len(PlannerDataset(tmp_path / "e", "all", require_maps=False)) == 5
