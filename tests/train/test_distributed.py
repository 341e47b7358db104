"""``dearllava train --planner iplanner`` under ``accelerate launch`` with 2 CPU processes (gloo), then resume.

``accelerate launch --cpu`` alone starts a single process; ``--multi_gpu --num_processes 2`` selects
accelerate's torchrun launcher and the trainer's ``--cpu`` makes each rank a gloo CPU process (the same
works on a CPU-only machine without ``--cpu``).
"""

from __future__ import annotations

import csv
import os
import socket
import subprocess
import sys

import pytest
import torch


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def launch(env_dir, out, epochs, resume=False):
    cmd = [
        sys.executable, "-m", "accelerate.commands.launch",
        "--multi_gpu", "--num_processes", "2", "--num_machines", "1", "--mixed_precision", "no",
        "--dynamo_backend", "no", "--main_process_port", str(free_port()),
        "-m", "dearllava.cli.main", "train", "--planner", "iplanner",
        "--data", str(env_dir), "--out", str(out), "--epochs", str(epochs),
        "--batch-size", "2", "--max-steps", "2", "--max-val-steps", "1", "--num-workers", "0", "--no-progress", "--cpu",
    ] + (["--resume"] if resume else [])
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", TOKENIZERS_PARALLELISM="false")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env, check=False)
    assert proc.returncode == 0, f"accelerate launch failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}"
    return proc


@pytest.mark.slow
def test_two_process_training_checkpoints_and_resumes(iplanner_env_dir, tmp_path):
    out = tmp_path / "run"
    p1 = launch(iplanner_env_dir, out, epochs=1)
    assert "2 process(es) on cpu" in p1.stdout, p1.stdout
    assert (out / "last" / "model.safetensors").is_file() and (out / "best" / "model.safetensors").is_file()
    state = torch.load(out / "last" / "trainer_state.pt", weights_only=True)
    assert state["epoch"] == 1 and state["global_step"] == 2

    p2 = launch(iplanner_env_dir, out, epochs=2, resume=True)
    assert "done: 2 epochs" in p2.stdout
    state = torch.load(out / "last" / "trainer_state.pt", weights_only=True)
    assert state["epoch"] == 2 and state["global_step"] == 4
    with open(out / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["epoch"]) for r in rows] == [1, 2]
    # 2 processes x 2 steps x batch 2 = 8 samples per epoch: both ranks trained.
    assert [float(r["train_samples"]) for r in rows] == [8.0, 8.0]
    for r in rows:
        assert all(float(r[k]) == float(r[k]) for k in r)  # no NaN in any logged value
    # The resumed run trained from the saved weights and the checkpoint loads as a planner.
    from dearllava.models.registry import load_planner

    plan = load_planner(out / "last").plan(torch.rand(144, 256).numpy() * 5, [3.0, 0.0, 0.0])
    assert plan.is_finite and plan.keypoints.shape == (1, 5, 3)
