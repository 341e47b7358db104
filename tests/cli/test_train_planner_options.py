"""``dearllava train`` with a trajectory planner: ``--max-minutes`` boxes the run (it used to be read by
``--planner grounding`` only and silently ignored here), and the grounding-only options are refused."""

from __future__ import annotations

import json

import pytest
import torch
from cli_helpers import cli


def _train(env_dir, out, *extra):
    return cli("train", "--planner", "iplanner", "--data", env_dir, "--out", out, "--max-val-steps", "1",
               "--batch-size", "4", "--no-progress", *extra)


def test_max_minutes_boxes_a_planner_run(env_dir, tmp_path):
    run = _train(env_dir, tmp_path / "box", "--epochs", "3", "--max-minutes", "0").check()
    saved = json.loads((tmp_path / "box" / "last" / "train_config.json").read_text())
    assert saved["max_seconds"] == 0.0
    state = torch.load(tmp_path / "box" / "last" / "trainer_state.pt", weights_only=False)
    assert state["epoch"] == 1 and state["global_step"] == 1, run.out  # the first step past the box ends the run


@pytest.mark.parametrize("extra", [["--coord-sigma", "2"], ["--pointer-weight", "1"], ["--no-train-projector"],
                                   ["--val-data", "x"], ["--shift-augment", "4"]])
def test_grounding_only_options_are_a_one_line_error(env_dir, tmp_path, extra):
    run = _train(env_dir, tmp_path / "g", "--epochs", "1", *extra)
    assert run.rc != 0
    lines = run.err.strip().splitlines()
    assert len(lines) == 1 and "only used by --planner grounding, not by --planner iplanner" in lines[0], run.err
    assert not (tmp_path / "g" / "last").exists()


def test_every_grounding_group_option_is_refused_or_honoured_by_the_planners():
    import argparse

    from dearllava.cli.grounding import GROUNDING_ONLY, add_train_arguments

    parser = argparse.ArgumentParser()
    add_train_arguments(parser)
    defaults = {a.dest: a.default for a in parser._actions if a.dest != "help"}
    assert set(defaults) - set(GROUNDING_ONLY) == {"max_minutes", "init_from"}  # what every planner honours
    assert set(GROUNDING_ONLY) <= set(defaults)
    assert all(defaults[k] == v for k, v in GROUNDING_ONLY.items())  # neutral = the flag left out
