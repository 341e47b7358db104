"""Distillation variant: optimum targets are the loss's per-sample optimum, cached; the trainer adds
their Huber term to what it minimises but logs and validates the imperative loss alone."""

from __future__ import annotations

import csv
import json

import pytest
import torch
from test_trainer import GoalScaler, small_sets

from dearllava.losses import ImperativeLossConfig
from dearllava.losses.optimum import LossOptConfig, optimise_keypoints
from dearllava.train.config import TrainConfig
from dearllava.train.optimum_targets import TARGET_KEY, WithOptimumTargets, optimum_targets
from dearllava.train.trainer import Trainer

FAST = LossOptConfig(iterations=10, lateral_offsets=(1.0,))


def test_targets_match_the_solver_and_are_cached(iplanner_env_dir, tmp_path):
    train, _ = small_sets(iplanner_env_dir)
    cache = tmp_path / "targets.npz"
    t = optimum_targets(train, solver=FAST, cache=cache, chunk=7, progress=False)
    assert t.shape == (len(train), 5, 3) and cache.is_file()
    odom, index = train.poses()
    ref = optimise_keypoints(torch.from_numpy(train.goals[:5]), torch.from_numpy(odom[:5]), train.bank(),
                             torch.from_numpy(index[:5]), solver=FAST).keypoints
    assert torch.allclose(t[:5], ref, atol=1e-5)
    again = optimum_targets(train, solver=FAST, cache=cache, progress=False)  # from the cache
    assert torch.equal(again, t)
    other = optimum_targets(train, ImperativeLossConfig(gamma=0.5), solver=FAST, cache=cache, progress=False)
    assert other.shape == t.shape  # other weights: recomputed, not the stale cache
    wrapped = WithOptimumTargets(train, t)
    assert torch.equal(wrapped[3][TARGET_KEY], t[3]) and wrapped.image_size == train.image_size


def test_trainer_minimises_the_distillation_term_but_logs_the_imperative_loss(iplanner_env_dir, tmp_path):
    train, val = small_sets(iplanner_env_dir)
    targets = optimum_targets(train, solver=FAST, progress=False)
    torch.manual_seed(0)
    cfg = TrainConfig(epochs=2, batch_size=8, max_steps_per_epoch=6, num_workers=0, progress=False, lr=1e-2,
                      optimum_weight=1.0)
    loss_cfg = ImperativeLossConfig(gamma=0.5)
    Trainer(GoalScaler(), WithOptimumTargets(train, targets), val, tmp_path / "run", cfg, loss_config=loss_cfg).fit()
    with open(tmp_path / "run" / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert float(rows[-1]["train_optimum"]) < float(rows[0]["train_optimum"])  # the term is learned
    assert float(rows[0]["val_optimum"]) == 0.0  # validation: the imperative loss only
    saved = json.loads((tmp_path / "run" / "last" / "loss_config.json").read_text())
    assert saved["gamma"] == 0.5 and saved["alpha"] == 0.5


def test_worst_plan_weighting_adds_the_worst_obstacle_costs_to_the_objective_only(iplanner_env_dir, tmp_path):
    from dearllava.errors import ConfigError

    train, val = small_sets(iplanner_env_dir)
    torch.manual_seed(0)
    cfg = TrainConfig(epochs=1, batch_size=8, max_steps_per_epoch=3, num_workers=0, progress=False, lr=1e-2,
                      hard_fraction=0.25, hard_weight=2.0)
    trainer = Trainer(GoalScaler(), train, val, tmp_path / "run", cfg)
    trainer.fit()
    with open(tmp_path / "run" / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    # the worst quarter's mean obstacle cost is at least the batch mean, and it is logged
    assert float(rows[0]["train_hard"]) >= float(rows[0]["train_obstacle"]) > 0
    assert json.loads((tmp_path / "run" / "last" / "train_config.json").read_text())["hard_fraction"] == 0.25
    with pytest.raises(ConfigError, match="hard_fraction"):
        TrainConfig(hard_fraction=1.5)


def test_train_cli_distills_with_the_given_weights_and_resume_keeps_them(iplanner_env_dir, tmp_path, capsys):
    from dearllava.cli.main import main

    out = tmp_path / "run"
    base = ["train", "--data", str(iplanner_env_dir), "--out", str(out), "--batch-size", "4", "--max-steps", "2",
            "--max-val-steps", "1", "--num-workers", "0", "--cpu", "--no-progress"]
    assert main([*base, "--epochs", "1", "--optimum-weight", "0.5", "--loss-gamma", "0.5"]) == 0
    assert json.loads((out / "last" / "train_config.json").read_text())["optimum_weight"] == 0.5
    assert json.loads((out / "last" / "loss_config.json").read_text())["gamma"] == 0.5
    assert (out / "optimum_targets.npz").is_file()
    with open(out / "metrics.csv", newline="") as f:
        assert float(next(csv.DictReader(f))["train_optimum"]) > 0
    assert main([*base, "--epochs", "2", "--resume", "--optimum-weight", "0.5"]) == 0  # same weights: fine
    assert json.loads((out / "last" / "loss_config.json").read_text())["gamma"] == 0.5  # kept without the flag
    capsys.readouterr()
    assert main([*base, "--epochs", "3", "--resume", "--optimum-weight", "0"]) == 2
    assert "optimum-weight 0.0 differs from the run's 0.5" in capsys.readouterr().err
    assert main([*base, "--epochs", "3", "--resume", "--optimum-weight", "0.5", "--loss-gamma", "2"]) == 2
    assert "loss weights differ" in capsys.readouterr().err
