"""Training the tiny VLM planner with the shared Trainer and the imperative loss."""

from __future__ import annotations

import pytest
import torch

from dearllava.cli.main import main
from dearllava.data.dataset import DatasetConfig, PlannerDataset
from dearllava.models.vlm import build_vlm_planner
from dearllava.train.config import TrainConfig
from dearllava.train.trainer import Trainer


@pytest.mark.slow
def test_validation_loss_falls_by_30_percent(iplanner_env_factory, tmp_path):
    env = iplanner_env_factory("env_vlm", num_frames=24, image_size=(72, 128))
    data = DatasetConfig(val_fraction=0.2, seed=0)
    train, val = PlannerDataset([env], "train", data), PlannerDataset([env], "val", data)
    model = build_vlm_planner({"backbone": "tiny", "goal_encoding": "embedding", "seed": 0}, train)
    cfg = TrainConfig(epochs=3, batch_size=4, lr=1e-3, num_workers=0, progress=False, cpu=True, seed=0)
    trainer = Trainer(model, train, val, tmp_path / "run", cfg)
    before = trainer.validate()["total"]
    vision = model.backbone.vision_state()
    result = trainer.fit()
    assert result.best_val_loss <= 0.7 * before, (before, result.best_val_loss)
    after = model.backbone.vision_state()
    assert all(torch.equal(vision[k], after[k]) for k in vision)
    assert (tmp_path / "run" / "best" / "adapter" / "adapter_model.safetensors").is_file()


def test_train_cli_and_load(iplanner_env_dir, tmp_path):
    from dearllava.models.registry import load_planner

    out = tmp_path / "cli_run"
    rc = main(
        [
            "train",
            "--planner",
            "vlm",
            "--backbone",
            "tiny",
            "--data",
            str(iplanner_env_dir),
            "--out",
            str(out),
            "--epochs",
            "1",
            "--max-steps",
            "2",
            "--batch-size",
            "2",
            "--num-workers",
            "0",
            "--no-progress",
            "--image-size",
            "72",
            "128",
            "--pooling",
            "mean",
            "--goal-encoding",
            "embedding",
            "--lora-targets",
            "q,v,o",
        ]
    )
    assert rc == 0
    planner = load_planner(f"vlm:{out / 'last'}")
    assert planner.module.config.pooling == "mean" and planner.module.config.lora_targets == ("q", "v", "o")
    assert planner.module.image_size == (72, 128)
    plan = planner.plan(torch.full((144, 256), 4.0).numpy(), torch.tensor([3.0, 0.5, 0.0]).numpy())
    assert plan.trajectory.shape == (1, 51, 3) and plan.is_finite
