"""``dearllava train --mirror-augment P``: the probability reaches the trainer and is saved with the run;
a value outside [0, 1] is a one-line error before any training."""

from __future__ import annotations

import json

from cli_helpers import cli


def _train(env_dir, out, *extra):
    return cli("train", "--planner", "iplanner", "--data", env_dir, "--out", out, "--epochs", "1", "--max-steps",
               "2", "--max-val-steps", "1", "--batch-size", "4", "--no-progress", *extra)


def test_mirror_augment_is_trained_with_and_saved(env_dir, tmp_path):
    _train(env_dir, tmp_path / "m", "--mirror-augment", "0.5").check()
    saved = json.loads((tmp_path / "m" / "last" / "train_config.json").read_text())
    assert saved["mirror_probability"] == 0.5
    _train(env_dir, tmp_path / "plain").check()
    assert json.loads((tmp_path / "plain" / "last" / "train_config.json").read_text())["mirror_probability"] == 0.0


def test_a_probability_above_one_is_a_one_line_error(env_dir, tmp_path):
    run = _train(env_dir, tmp_path / "bad", "--mirror-augment", "1.5")
    assert run.rc != 0
    lines = run.err.strip().splitlines()
    assert len(lines) == 1 and "mirror_probability must be in [0, 1]" in lines[0], run.err
    assert not (tmp_path / "bad" / "last").exists()
