"""``dearllava train --init-from CKPT``: a trajectory planner's new run starts from a checkpoint's weights
(fresh optimizer, schedule and epochs), refuses a checkpoint of another architecture, and refuses to be
combined with ``--resume``."""

from __future__ import annotations

import numpy as np
from cli_helpers import cli
from safetensors.numpy import load_file


def _weights(ckpt) -> dict[str, np.ndarray]:
    """The learned tensors (batch-norm statistics move with every forward pass, whatever the rate)."""
    return {k: v for k, v in load_file(str(ckpt / "model.safetensors")).items()
            if "running_" not in k and "num_batches_tracked" not in k}


def _max_diff(a: dict, b: dict) -> float:
    assert a.keys() == b.keys()
    return max(float(np.abs(a[k] - b[k]).max()) for k in a)


def _train(env_dir, out, *extra):
    return cli("train", "--planner", "iplanner", "--data", env_dir, "--out", out, "--epochs", "1", "--max-steps",
               "1", "--max-val-steps", "1", "--batch-size", "4", "--no-progress", *extra)


def test_a_new_run_starts_from_the_checkpoint_weights(trained_iplanner, env_dir, tmp_path):
    trained_iplanner[0].check()
    source = _weights(trained_iplanner[1] / "last")
    # a learning rate too small to move a weight: the run's weights are the ones it started from
    init = _train(env_dir, tmp_path / "init", "--init-from", trained_iplanner[1] / "last", "--lr", "1e-12").check()
    assert "initialised iplanner from" in init.out
    assert _max_diff(_weights(tmp_path / "init" / "last"), source) < 1e-6
    # without --init-from the same run starts from a fresh initialisation, far from the trained weights
    _train(env_dir, tmp_path / "fresh", "--lr", "1e-12").check()
    assert _max_diff(_weights(tmp_path / "fresh" / "last"), source) > 1e-4


def test_another_architecture_is_a_one_line_error(trained_iplanner, env_dir, tmp_path):
    trained_iplanner[0].check()
    run = _train(env_dir, tmp_path / "k3", "--init-from", trained_iplanner[1] / "last", "--num-keypoints", "3")
    assert run.rc != 0
    lines = run.err.strip().splitlines()
    assert len(lines) == 1 and "does not match this PlannerNet" in lines[0], run.err
    assert not (tmp_path / "k3" / "last").exists()


def test_init_from_and_resume_exclude_each_other(trained_iplanner, env_dir, tmp_path):
    run = _train(env_dir, tmp_path / "r", "--init-from", trained_iplanner[1] / "last", "--resume")
    assert run.rc != 0 and "--init-from starts a new run" in run.err


def test_a_folder_without_a_checkpoint_is_refused(env_dir, tmp_path):
    run = _train(env_dir, tmp_path / "n", "--init-from", tmp_path)
    assert run.rc != 0 and "no checkpoint there" in run.err
