"""Trainer (single process): checkpoints, resume, metrics, LR schedule and early stopping.

These use ``GoalScaler``, a small but real planner that satisfies the trainer's model contract
(forward(batch) -> PlannerOutput, save_checkpoint, load_weights), so the runs take seconds; the
2-process PlannerNet run is in test_distributed.py.
"""

from __future__ import annotations

import csv
import json

import pytest
import torch
from torch import nn

from dearllava.data.dataset import DatasetConfig, PlannerDataset
from dearllava.errors import ConfigError
from dearllava.geometry.spline import spline_trajectory
from dearllava.models.outputs import PlannerOutput
from dearllava.train.checkpoint import atomic_write_dir, find_checkpoint
from dearllava.train.config import TrainConfig
from dearllava.train.trainer import Trainer


class GoalScaler(nn.Module):
    """Keypoints k/5 * diag(scale) @ goal + offset; fear from the mean depth (a real, tiny planner)."""

    def __init__(self):
        super().__init__()
        self.scale = nn.Parameter(torch.full((3,), 0.5))
        self.offset = nn.Parameter(torch.zeros(5, 3))
        self.fear_w = nn.Parameter(torch.zeros(2))

    def forward(self, batch):
        goal = batch["goal"]
        frac = torch.arange(1, 6, dtype=goal.dtype, device=goal.device)[None, :, None] / 5
        kp = frac * (goal * self.scale)[:, None, :] + self.offset
        fear = torch.sigmoid(self.fear_w[0] * batch["depth"].mean(dim=(1, 2, 3)) + self.fear_w[1])
        return PlannerOutput(kp, spline_trajectory(kp), fear)

    def save_checkpoint(self, d):
        d.mkdir(parents=True, exist_ok=True)
        (d / "config.json").write_text(json.dumps({"planner": "goal_scaler"}))
        torch.save(self.state_dict(), d / "weights.pt")

    def load_weights(self, d):
        self.load_state_dict(torch.load(d / "weights.pt"))


def small_sets(env, **kw):
    cfg = DatasetConfig(**kw)
    return PlannerDataset(env, "train", cfg), PlannerDataset(env, "val", cfg)


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def cfg(**kw):
    base = {"epochs": 1, "batch_size": 8, "num_workers": 0, "progress": False, "cpu": True, "lr": 1e-2}
    return TrainConfig(**(base | kw))


def test_train_checkpoint_resume_and_metrics(iplanner_env_dir, tmp_path):
    train, val = small_sets(iplanner_env_dir)
    out = tmp_path / "run"
    torch.manual_seed(0)
    res = Trainer(GoalScaler(), train, val, out, cfg(epochs=2)).fit()
    assert res.epochs_done == 2 and not res.stopped_early and res.samples_per_s > 0
    for name in ("config.json", "weights.pt", "trainer_state.pt", "train_config.json"):
        assert (out / "last" / name).is_file()
    assert (out / "best" / "weights.pt").is_file() and not (out / "best" / "trainer_state.pt").exists()
    assert any((out / "tb").iterdir())
    r = rows(out / "metrics.csv")
    assert [int(x["epoch"]) for x in r] == [1, 2]
    for term in ("total", "obstacle", "goal", "motion", "fear", "height"):
        assert f"train_{term}" in r[0] and f"val_{term}" in r[0]
    assert float(r[0]["train_samples"]) == len(train) == 35
    assert float(r[0]["samples_per_s"]) > 0 and float(r[0]["lr"]) == pytest.approx(1e-2)
    state = torch.load(out / "last" / "trainer_state.pt", weights_only=True)
    assert state["epoch"] == 2 and state["best_val"] == pytest.approx(min(float(x["val_total"]) for x in r))
    weights_after_2 = torch.load(out / "last" / "weights.pt")

    # Resume: a fresh model picks up the saved weights and optimizer; the epoch counter continues.
    model = GoalScaler()
    trainer = Trainer(model, train, val, out, cfg(epochs=3, resume=True))
    torch.testing.assert_close(trainer._unwrapped().state_dict()["scale"], weights_after_2["scale"])
    assert trainer.optimizer.state_dict()["state"], "optimizer moments restored"
    res = trainer.fit()
    assert res.epochs_done == 3
    assert [int(x["epoch"]) for x in rows(out / "metrics.csv")] == [1, 2, 3]
    # Training moved the weights (the goal term pulls scale towards 1).
    assert not torch.allclose(torch.load(out / "last" / "weights.pt")["scale"], weights_after_2["scale"])


def test_keep_epochs_saves_every_epoch_and_only_then(iplanner_env_dir, tmp_path):
    train, val = small_sets(iplanner_env_dir)
    torch.manual_seed(0)
    Trainer(GoalScaler(), train, val, tmp_path / "kept", cfg(epochs=3, keep_epochs=True)).fit()
    kept = tmp_path / "kept" / "epochs"
    assert sorted(p.name for p in kept.iterdir()) == ["epoch_001", "epoch_002", "epoch_003"]
    assert all((p / "config.json").is_file() and not (p / "trainer_state.pt").exists() for p in kept.iterdir())
    w = [torch.load(kept / f"epoch_00{i}" / "weights.pt")["scale"] for i in (1, 2, 3)]
    torch.testing.assert_close(w[2], torch.load(tmp_path / "kept" / "last" / "weights.pt")["scale"])
    assert not torch.allclose(w[0], w[2])  # each folder holds its own epoch's weights
    torch.manual_seed(0)
    Trainer(GoalScaler(), train, val, tmp_path / "plain", cfg(epochs=1)).fit()
    assert not (tmp_path / "plain" / "epochs").exists()


def test_loss_decreases_over_epochs(iplanner_env_dir, tmp_path):
    train, val = small_sets(iplanner_env_dir)
    torch.manual_seed(0)
    Trainer(GoalScaler(), train, val, tmp_path / "run", cfg(epochs=6, lr=5e-2)).fit()
    r = rows(tmp_path / "run" / "metrics.csv")
    assert float(r[-1]["train_goal"]) < float(r[0]["train_goal"])


def test_lr_reduction_then_early_stop(iplanner_env_dir, tmp_path):
    """With a learning rate too small to change the loss, every epoch after the first is a plateau:
    patience 0 drops the LR by 10x after each of them down to min_lr, and the next plateau stops
    training (iPlanner's rule). The CSV's lr is the rate each epoch trained with."""
    train, val = small_sets(iplanner_env_dir)
    res = Trainer(GoalScaler(), train, val, tmp_path / "run",
                  cfg(epochs=20, lr=1e-6, min_lr=1e-8, patience=0)).fit()
    assert res.stopped_early and res.epochs_done == 4
    lrs = [float(x["lr"]) for x in rows(tmp_path / "run" / "metrics.csv")]
    assert lrs == pytest.approx([1e-6, 1e-6, 1e-7, 1e-8])


def test_hard_early_stop_patience(iplanner_env_dir, tmp_path):
    train, val = small_sets(iplanner_env_dir)
    res = Trainer(GoalScaler(), train, val, tmp_path / "run",
                  cfg(epochs=20, lr=1e-12, min_lr=1e-13, patience=10, early_stop_patience=2)).fit()
    assert res.stopped_early and res.epochs_done == 3


def test_max_steps_and_mixed_maps(iplanner_env_factory, tmp_path):
    a = iplanner_env_factory("a", num_frames=6)
    b = iplanner_env_factory("b", num_frames=6, wall_x=5.0)
    train, val = small_sets([a, b])
    assert {int(train[k]["map_index"]) for k in range(len(train))} == {0, 1}
    Trainer(GoalScaler(), train, val, tmp_path / "run", cfg(epochs=1, batch_size=4, max_steps_per_epoch=2)).fit()
    assert float(rows(tmp_path / "run" / "metrics.csv")[0]["train_samples"]) == 8


def test_model_contract_is_checked(iplanner_env_dir, tmp_path):
    train, val = small_sets(iplanner_env_dir)
    with pytest.raises(ConfigError, match="lacks save_checkpoint"):
        Trainer(nn.Linear(3, 3), train, val, tmp_path / "run", cfg())
    frozen = GoalScaler().requires_grad_(False)
    with pytest.raises(ConfigError, match="no trainable parameters"):
        Trainer(frozen, train, val, tmp_path / "run", cfg())


def test_atomic_write_dir_keeps_old_on_failure(tmp_path):
    target = tmp_path / "last"
    atomic_write_dir(target, lambda d: (d / "config.json").write_text("1"))
    assert (target / "config.json").read_text() == "1"

    def boom(d):
        (d / "config.json").write_text("2")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic_write_dir(target, boom)
    assert (target / "config.json").read_text() == "1"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["last"]  # no temp folder left behind
    atomic_write_dir(target, lambda d: (d / "config.json").write_text("3"))
    assert (target / "config.json").read_text() == "3"
    # An interrupted swap (only last.old left) is still found.
    target.rename(tmp_path / "last.old")
    assert find_checkpoint(target) == tmp_path / "last.old"


def test_fixed_val_subset_spans_the_whole_split():
    """With max_val_steps the validation subset is drawn over the whole split, the same every call."""
    from dearllava.train.trainer import _fixed_val_subset

    data = list(range(1000))  # e.g. 10 environments of 100 samples, in order
    sub = _fixed_val_subset(data, 64, seed=0)
    idx = list(sub.indices)
    assert len(idx) == 64 and idx == sorted(set(idx))
    assert len({i // 100 for i in idx}) == 10  # every "environment" is represented
    assert idx == list(_fixed_val_subset(data, 64, seed=0).indices)
    assert _fixed_val_subset(data, 5000, seed=0) is data


def test_capped_validation_runs_on_the_seeded_subset(iplanner_env_dir, tmp_path):
    train, val = small_sets(iplanner_env_dir)
    torch.manual_seed(0)
    res = Trainer(GoalScaler(), train, val, tmp_path / "run", cfg(max_val_steps=1, batch_size=2)).fit()
    assert res.epochs_done == 1
    assert len(Trainer(GoalScaler(), train, val, tmp_path / "r2", cfg(max_val_steps=1, batch_size=2)).val_loader) == 1


def _cosine(step, span, lr=1e-2, min_lr=1e-4):
    import math

    floor = min_lr / lr
    return lr * (floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * step / span)))


def test_cosine_schedule_decays_per_step_and_survives_a_resume(iplanner_env_dir, tmp_path):
    train, val = small_sets(iplanner_env_dir)  # 35 samples, batch 8: 5 optimizer steps per epoch
    out = tmp_path / "run"
    torch.manual_seed(0)
    Trainer(GoalScaler(), train, val, out, cfg(epochs=2, lr_schedule="cosine", min_lr=1e-4)).fit()
    trainer = Trainer(GoalScaler(), train, val, out, cfg(epochs=3, lr_schedule="cosine", min_lr=1e-4, resume=True))
    trainer.fit()
    lrs = [float(x["lr"]) for x in rows(out / "metrics.csv")]
    # The resumed run keeps its step count; the longer run stretches what is left of the curve.
    assert lrs[:2] == pytest.approx([1e-2, _cosine(5, 10)])
    assert lrs[2] < lrs[1] and trainer.lr == pytest.approx(1e-4)  # ends at min_lr


def test_resume_can_switch_a_plateau_run_to_cosine(iplanner_env_dir, tmp_path, caplog):
    train, val = small_sets(iplanner_env_dir)
    out = tmp_path / "run"
    torch.manual_seed(0)
    Trainer(GoalScaler(), train, val, out, cfg(epochs=1, lr=1e-6, min_lr=1e-8, patience=0)).fit()
    with caplog.at_level("WARNING"):
        trainer = Trainer(GoalScaler(), train, val, out, cfg(epochs=3, lr_schedule="cosine", min_lr=1e-4, resume=True))
    assert "plateau learning-rate schedule; cosine starts now, after epoch 1" in caplog.text
    trainer.fit()
    lrs = [float(x["lr"]) for x in rows(out / "metrics.csv")]
    assert lrs == pytest.approx([1e-6, 1e-2, _cosine(5, 10)])  # the cosine runs over the 2 epochs left
    assert trainer.lr == pytest.approx(1e-4)


def test_unknown_lr_schedule_is_refused():
    with pytest.raises(ConfigError, match="lr_schedule"):
        TrainConfig(lr_schedule="linear")
