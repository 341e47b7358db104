"""``dearllava train --planner iplanner --modality rgb``: a one-line ConfigError, not ``KeyError: 'depth'``."""

from __future__ import annotations

import pytest

from dearllava.cli.main import main
from dearllava.errors import ConfigError


def test_iplanner_on_rgb_is_a_config_error(iplanner_env_dir, tmp_path, capsys):
    rc = main(["train", "--planner", "iplanner", "--modality", "rgb", "--data", str(iplanner_env_dir),
               "--out", str(tmp_path / "run"), "--epochs", "1", "--no-progress"])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err == ("dearllava train: error: --planner iplanner plans from depth (PlannerNet has no RGB input): "
                   "--modality must be depth or both, got 'rgb'")
    assert not (tmp_path / "run" / "last").exists()


def test_build_iplanner_checks_the_dataset_modality(iplanner_env_factory):
    from dearllava.data.dataset import DatasetConfig, PlannerDataset
    from dearllava.train.factory import build_planner_model

    env = iplanner_env_factory("rgb", num_frames=4, with_rgb=True)
    rgb_only = PlannerDataset(env, "train", DatasetConfig(modality="rgb", persist_split=False))
    with pytest.raises(ConfigError, match="--planner iplanner plans from depth"):
        build_planner_model("iplanner", {}, rgb_only)
    both = PlannerDataset(env, "train", DatasetConfig(modality="both", persist_split=False))
    assert build_planner_model("iplanner", {}, both) is not None
