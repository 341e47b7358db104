"""Corrupt or truncated safetensors (planning head, LoRA adapters, PlannerNet weights) end
``navigate``, ``eval`` and ``train --resume`` with one line naming the file, not a SafetensorError
traceback. Also ``navigate --out FILE`` fails before anything is driven."""

from __future__ import annotations

import shutil

import pytest

from dearllava.agent.checkpoints import DEFAULT_CHECKPOINT_ROOT
from dearllava.cli.main import main


def _damage(path, how="truncate"):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2] if how == "truncate" else b"\x00garbage" * 16)


def _one_line(capsys, culprit) -> str:
    """The error line; nothing else on stderr but progress bars of model loading."""
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip() and "Loading weights" not in ln]
    assert len(lines) == 1 and lines[0].startswith("dearllava ") and str(culprit) in lines[0], err
    return lines[0]


@pytest.fixture
def agent_root(tmp_path):
    root = tmp_path / "ckpt"
    shutil.copytree(DEFAULT_CHECKPOINT_ROOT, root)
    return root


@pytest.mark.parametrize("rel", ["planning/head.safetensors", "planning/goal.safetensors",
                                 "planning/adapter/adapter_model.safetensors"])
def test_navigate_with_corrupt_planning_checkpoint(agent_root, tmp_path, capsys, rel):
    _damage(agent_root / rel)
    rc = main(["navigate", "--world", "campus:1000", "--query", "injured person", "--checkpoint", str(agent_root),
               "--out", str(tmp_path / "trace")])
    assert rc == 2
    assert "corrupt or truncated" in _one_line(capsys, agent_root / rel)


def test_navigate_with_corrupt_grounding_adapter(agent_root, tmp_path, capsys):
    culprit = agent_root / "grounding" / "adapter_model.safetensors"
    _damage(culprit, "garbage")
    rc = main(["navigate", "--world", "campus:1000", "--query", "injured person", "--checkpoint", str(agent_root),
               "--out", str(tmp_path / "trace")])
    assert rc == 2
    _one_line(capsys, culprit)


def test_eval_with_corrupt_vlm_checkpoint(agent_root, tmp_path, capsys):
    culprit = agent_root / "planning" / "head.safetensors"
    _damage(culprit)
    rc = main(["eval", "--planner", f"vlm:{agent_root / 'planning'}", "--world", "indoor:1000", "--episodes", "1",
               "--out", str(tmp_path / "ev")])
    assert rc == 2
    _one_line(capsys, culprit)
    assert not (tmp_path / "ev" / "run.json").exists()


def test_navigate_out_that_is_a_file_fails_before_driving(tmp_path, capsys):
    target = tmp_path / "trace.txt"
    target.write_text("keep")
    rc = main(["navigate", "--world", "campus:1000", "--query", "injured person", "--out", str(target)])
    assert rc == 2
    assert "not a folder" in _one_line(capsys, target)
    assert target.read_text() == "keep"


def test_plannernet_eval_and_train_resume_with_corrupt_weights(iplanner_env_dir, tmp_path, capsys):
    out = tmp_path / "run"
    base = ["train", "--planner", "iplanner", "--data", str(iplanner_env_dir), "--out", str(out), "--batch-size", "2",
            "--max-steps", "1", "--max-val-steps", "1", "--num-workers", "0", "--cpu", "--no-progress"]
    assert main([*base, "--epochs", "1"]) == 0
    culprit = out / "last" / "model.safetensors"
    _damage(culprit)
    capsys.readouterr()
    assert main([*base, "--epochs", "2", "--resume"]) == 2
    assert "corrupt or truncated" in _one_line(capsys, culprit)
    assert main(["eval", "--planner", f"iplanner:{out / 'last'}", "--world", "indoor:1000", "--episodes", "1",
                 "--out", str(tmp_path / "ev")]) == 2
    _one_line(capsys, culprit)


def test_vlm_resume_and_lora_loading_with_corrupt_files(agent_root):
    """The VLM trainer's resume (``load_vlm_weights``) and ``VLMBackbone.load_lora`` name the file."""
    from dearllava.errors import CheckpointError
    from dearllava.models.vlm.checkpoint import load_vlm_weights
    from dearllava.models.vlm.planner import load_vlm_planner

    planner = load_vlm_planner(DEFAULT_CHECKPOINT_ROOT / "planning")
    culprit = agent_root / "planning" / "adapter" / "adapter_model.safetensors"
    _damage(culprit)
    with pytest.raises(CheckpointError, match="corrupt or truncated LoRA adapter") as err:
        load_vlm_weights(planner, agent_root / "planning")
    assert str(culprit) in str(err.value)
    with pytest.raises(CheckpointError, match="corrupt or truncated") as err:
        planner.backbone.load_lora("other", agent_root / "planning" / "adapter")
    assert str(culprit) in str(err.value) and "other" not in planner.backbone.adapters
