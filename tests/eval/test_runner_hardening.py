"""The evaluation runner never hangs, mixes or blocks: an unloadable planner fails at once (also with
workers), a worker failure ends the run with one line, the run is keyed on the checkpoint's content,
a run that fails validation leaves no run.json, and --out must be a folder."""

from __future__ import annotations

import json
import time

import pytest
import torch
from torch import nn

from dearllava.cli.main import main
from dearllava.errors import CheckpointError, ConfigError, DearLlavaError, UnreachableGoalError
from dearllava.eval.episode import EpisodeConfig
from dearllava.eval.runner import EPISODES_FILE, RUN_FILE, EvalOptions, evaluate
from dearllava.eval.scenario import EpisodeSpec
from dearllava.geometry.spline import spline_trajectory
from dearllava.models.outputs import PlannerOutput
from dearllava.models.registry import PLANNER_LOADERS

FAST = EpisodeConfig(image_scale=0.1)


class StraightModule(nn.Module):
    """A trainable-planner stand-in: five keypoints on the straight line to the goal, fear 0."""

    def forward(self, batch):
        goal = batch["goal"]
        frac = torch.arange(1, 6, dtype=goal.dtype)[None, :, None] / 5
        kp = frac * goal[:, None, :]
        return PlannerOutput(kp, spline_trajectory(kp), torch.zeros(goal.shape[0]))


@pytest.fixture
def test_checkpoint(tmp_path, monkeypatch):
    """A checkpoint folder of planner ``straight_module`` (a loader registered in this process only:
    spawned workers do not know it)."""
    monkeypatch.setitem(PLANNER_LOADERS, "straight_module", lambda d, device: StraightModule())
    d = tmp_path / "ckpt"
    d.mkdir()
    (d / "config.json").write_text(json.dumps({"planner": "straight_module"}))
    (d / "weights.bin").write_bytes(b"weights of model A")
    return d


@pytest.mark.parametrize("spec", ["iplanner:{tmp}/nowhere", "{tmp}/nowhere", "vlm:{tmp}", "nosuchplanner:x=1"])
def test_unloadable_planner_with_workers_fails_at_once(tmp_path, small_scenario, spec):
    spec = spec.format(tmp=tmp_path)
    out = tmp_path / "out"
    tic = time.perf_counter()
    with pytest.raises(DearLlavaError) as err:
        evaluate([small_scenario], spec, out, EvalOptions(workers=2, limit=2))
    assert time.perf_counter() - tic < 30 and "\n" not in str(err.value)
    assert not (out / RUN_FILE).exists()  # nothing blocks the corrected rerun


def test_worker_that_cannot_load_the_planner_ends_the_run(tmp_path, small_scenario, test_checkpoint):
    """The spec loads here but not in the spawned workers (its loader is registered only in this
    process): the workers' failure ends the run with one line instead of respawning forever."""
    tic = time.perf_counter()
    with pytest.raises(ConfigError) as err:
        evaluate([small_scenario], str(test_checkpoint), tmp_path / "out", EvalOptions(workers=2, limit=2, episode=FAST))
    assert "straight_module" in str(err.value) and "\n" not in str(err.value)
    assert time.perf_counter() - tic < 120


def test_replaced_weights_at_the_same_path_are_a_different_run(tmp_path, small_scenario, test_checkpoint):
    out = tmp_path / "out"
    first = evaluate([small_scenario], str(test_checkpoint), out, EvalOptions(limit=1, episode=FAST))
    assert first.ran == 1
    desc = json.loads((out / RUN_FILE).read_text())
    assert len(desc["planner_sha256"]) == 64
    again = evaluate([small_scenario], str(test_checkpoint), out, EvalOptions(limit=1, episode=FAST))
    assert again.skipped == 1 and again.ran == 0  # same weights: resumed
    (test_checkpoint / "weights.bin").write_bytes(b"weights of model B")
    with pytest.raises(ConfigError, match="same checkpoint path, but its weights or config changed"):
        evaluate([small_scenario], str(test_checkpoint), out, EvalOptions(limit=1, episode=FAST))
    fresh = evaluate([small_scenario], str(test_checkpoint), out, EvalOptions(limit=1, episode=FAST, fresh=True))
    assert fresh.ran == 1 and len((out / EPISODES_FILE).read_text().splitlines()) == 1


def test_run_json_without_a_hash_is_adopted(tmp_path, small_scenario, test_checkpoint):
    """A run.json written before checkpoints were hashed (otherwise equal) resumes, and gets the hash."""
    out = tmp_path / "out"
    evaluate([small_scenario], str(test_checkpoint), out, EvalOptions(limit=1, episode=FAST))
    desc = json.loads((out / RUN_FILE).read_text())
    digest = desc.pop("planner_sha256")
    (out / RUN_FILE).write_text(json.dumps(desc))
    run = evaluate([small_scenario], str(test_checkpoint), out, EvalOptions(limit=1, episode=FAST))
    assert run.skipped == 1 and json.loads((out / RUN_FILE).read_text())["planner_sha256"] == digest


def test_run_that_fails_validation_leaves_no_run_json(tmp_path, small_scenario):
    import dataclasses

    bad = dataclasses.replace(small_scenario, episodes=[EpisodeSpec((1.5, 4.0, 0.0), (6.0, 4.0, 0.0))])  # goal in the block
    out = tmp_path / "out"
    with pytest.raises(UnreachableGoalError):
        evaluate([bad], "straight", out, EvalOptions())
    assert not (out / RUN_FILE).exists()
    run = evaluate([small_scenario], "oracle", out, EvalOptions(limit=1))  # the corrected rerun
    assert run.ran == 1


def test_run_json_without_finished_episodes_does_not_block(tmp_path, small_scenario):
    """A run.json left by a run that failed before its first episode (as earlier versions wrote it
    before validating) protects nothing: the corrected rerun replaces it."""
    out = tmp_path / "out"
    out.mkdir()
    (out / RUN_FILE).write_text(json.dumps({"planner": "iplanner:typo", "scenarios": {}}))
    assert evaluate([small_scenario], "straight", out, EvalOptions(limit=1)).ran == 1
    assert json.loads((out / RUN_FILE).read_text())["planner"] == "straight"


def test_fresh_keeps_results_when_validation_fails(tmp_path, small_scenario):
    out = tmp_path / "out"
    evaluate([small_scenario], "straight", out, EvalOptions(limit=1))
    with pytest.raises(CheckpointError):
        evaluate([small_scenario], f"iplanner:{tmp_path}/nowhere", out, EvalOptions(limit=1, fresh=True))
    assert len((out / EPISODES_FILE).read_text().splitlines()) == 1


def test_cli_eval_out_that_is_a_file_is_one_line_error(tmp_path, capsys):
    target = tmp_path / "taken.txt"
    target.write_text("keep me")
    rc = main(["eval", "--planner", "straight", "--world", "indoor:1000", "--out", str(target)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and str(target) in err and "\n" not in err
    assert target.read_text() == "keep me"


def test_cli_eval_bad_checkpoint_with_workers_is_one_line_error(tmp_path, capsys):
    from eval_world_data import EPISODES, small_world

    from dearllava.eval.scenario import Scenario, save_scenario
    from dearllava.sim.worldio import export_world

    export_world(small_world(), tmp_path / "world")
    save_scenario(Scenario("small", str(tmp_path / "world"), list(EPISODES)), tmp_path / "sc.json")
    rc = main(["eval", "--planner", f"iplanner:{tmp_path}/nowhere", "--scenario", str(tmp_path / "sc.json"),
               "--workers", "2", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "nowhere" in err and "\n" not in err


def test_worker_that_dies_ends_the_run(tmp_path, small_scenario):
    """A worker killed mid-episode (segfault, OOM kill) ends the run with one line; before, the pool
    replaced the worker and waited for the lost episode forever."""
    from eval_test_planners import DyingPlanner

    tic = time.perf_counter()
    with pytest.raises(DearLlavaError, match="worker process died") as err:
        evaluate([small_scenario], DyingPlanner(), tmp_path / "out", EvalOptions(workers=2, limit=3))
    assert "\n" not in str(err.value) and time.perf_counter() - tic < 120
    assert (tmp_path / "out" / RUN_FILE).is_file()  # the run was valid: rerunning resumes it
