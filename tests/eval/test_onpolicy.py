"""On-policy frames: a planner's own closed-loop drives written as an env folder that trains as collected ones do."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from eval_world_data import small_world

from dearllava.cli.main import main
from dearllava.data.dataset import DatasetConfig, PlannerDataset
from dearllava.data.iplanner_format import read_env_folder
from dearllava.errors import ConfigError
from dearllava.eval.episode_types import EpisodeConfig
from dearllava.eval.onpolicy import OnPolicyConfig, collect_on_policy
from dearllava.eval.planners import make_planner
from dearllava.geometry.frames import pose7_to_matrix


def _config(**kw):
    base = {"frames": 40, "seed": 2, "batch_episodes": 4, "episode": EpisodeConfig(image_scale=0.1, fear_threshold=1.0)}
    base.update(kw)
    return OnPolicyConfig(**base)


def test_straight_drives_are_written_one_segment_per_episode(tmp_path):
    world = small_world()
    s = collect_on_policy(world, make_planner("straight"), tmp_path / "env", _config())
    env = read_env_folder(tmp_path / "env", require_map=True)
    assert s["frames"] == env.num_frames == 40
    assert env.image_size == (36, 64) and (env.load_depth(0) > 0).mean() > 0.3  # floor and boxes; open sky above
    # one drive per episode that gave frames; the straight line hits the block in some of them
    assert len(env.segment_starts) + 1 == s["episodes"] == sum(s["reasons"].values())
    assert s["reasons"].get("collision", 0) >= 1
    # within a drive frames are 3 re-plans (about 0.6 m) apart; between drives the robot jumps
    starts = {0, *env.segment_starts}
    steps = np.linalg.norm(np.diff(env.odom[:, :2], axis=0), axis=1)
    inside = np.array([i + 1 not in starts for i in range(len(steps))])
    assert np.median(steps[inside]) == pytest.approx(0.6, abs=0.1)
    # every pose is on the free floor of the world's cost map (the robot drove there)
    assert env.load_costmap().value_at(env.odom[:, :2]).max() < 1.0
    # it trains as any folder: odometry goals stay on their own drive
    ds = PlannerDataset([tmp_path / "env"], "all", DatasetConfig(persist_split=False))
    bounds = sorted(starts) + [env.num_frames]
    for lo, hi in itertools.pairwise(bounds):
        for i in range(lo, hi):
            g = ds[i * 5 + 4]["goal"].numpy()  # ahead 21: past the drive's end it is the drive's last pose
            world_xyz = pose7_to_matrix(env.odom[i]) @ np.array([*g, 1.0])  # base frame of frame i -> world
            np.testing.assert_allclose(world_xyz[:2], env.odom[min(i + 21, hi - 1), :2], atol=1e-4)


def test_same_seed_same_frames_and_a_bad_config_is_refused(tmp_path):
    world = small_world()
    a = collect_on_policy(world, make_planner("straight"), tmp_path / "a", _config(frames=10))
    b = collect_on_policy(world, make_planner("straight"), tmp_path / "b", _config(frames=10))
    assert a["reasons"] == b["reasons"]
    np.testing.assert_array_equal(read_env_folder(tmp_path / "a").odom, read_env_folder(tmp_path / "b").odom)
    with pytest.raises(ConfigError, match="frame_every"):
        OnPolicyConfig(frame_every=0)
    with pytest.raises(ConfigError, match="min_distance_m"):
        OnPolicyConfig(min_distance_m=5.0, max_distance_m=4.0)


def test_cli_collect_with_a_planner(tmp_path, capsys):
    rc = main(["collect", "--world", "maze:1", "--frames", "12", "--image-scale", "0.1", "--planner", "straight",
               "--batch-episodes", "2", "--out", str(tmp_path / "env")])
    assert rc == 0
    out = capsys.readouterr().out
    assert "wrote 12 frames of" in out and "straight drives in maze:1" in out
    assert read_env_folder(tmp_path / "env", require_map=True).num_frames == 12
