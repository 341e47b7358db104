"""``dearllava model average``: the uniform weight mean of checkpoints of one model (shipped planner copies)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from dearllava.agent.checkpoints import DEFAULT_CHECKPOINT_ROOT
from dearllava.cli.main import main
from dearllava.errors import CheckpointError
from dearllava.train.averaging import average_checkpoints

SHIPPED = DEFAULT_CHECKPOINT_ROOT / "planning"


def _shifted_copy(dst, shift: float):
    """A copy of the shipped planner whose head weights are all moved by ``shift``."""
    shutil.copytree(SHIPPED, dst)
    head = load_file(str(dst / "head.safetensors"))
    save_file({k: v + shift for k, v in head.items()}, str(dst / "head.safetensors"))
    return dst


def test_average_is_the_mean_and_loads_as_a_planner(tmp_path, capsys):
    a = _shifted_copy(tmp_path / "a", 0.0)
    b = _shifted_copy(tmp_path / "b", 1.0)
    c = _shifted_copy(tmp_path / "c", -0.25)
    assert main(["model", "average", str(a), str(b), str(c), "--out", str(tmp_path / "avg")]) == 0
    assert "averaged 3 checkpoints" in capsys.readouterr().out
    out = tmp_path / "avg"
    head, ref = load_file(str(out / "head.safetensors")), load_file(str(SHIPPED / "head.safetensors"))
    assert set(head) == set(ref)
    for k in ref:
        assert head[k].dtype == ref[k].dtype
        torch.testing.assert_close(head[k], ref[k] + 0.25, rtol=0, atol=1e-6)
    lora = load_file(str(out / "adapter" / "adapter_model.safetensors"))
    ref_lora = load_file(str(SHIPPED / "adapter" / "adapter_model.safetensors"))
    assert all(torch.equal(lora[k], ref_lora[k]) for k in ref_lora)  # the same in all three: unchanged
    record = json.loads((out / "averaged.json").read_text())
    assert record["averaged"] == [str(a), str(b), str(c)] and record["weights"] == "uniform"
    assert not (out / "selection.json").exists()  # one epoch's score does not describe the average
    assert (out / "config.json").read_text() == (SHIPPED / "config.json").read_text()

    from dearllava.models.registry import load_planner_module

    avg_model, shipped = load_planner_module(f"vlm:{out}"), load_planner_module(f"vlm:{SHIPPED}")
    p_avg = dict(avg_model.named_parameters())
    heads = [(name, p) for name, p in shipped.named_parameters() if name.startswith("head.fc")]
    assert heads  # the trajectory head's layers, loaded from head.safetensors
    for name, p in heads:
        np.testing.assert_allclose(p_avg[name].detach().numpy(), p.detach().numpy() + 0.25, atol=1e-6)


def test_other_models_and_bad_input_are_refused(tmp_path, capsys):
    a = _shifted_copy(tmp_path / "a", 0.0)
    b = _shifted_copy(tmp_path / "b", 0.0)
    head = load_file(str(b / "head.safetensors"))
    k = min(head)
    head[k] = torch.zeros(3, 3)
    save_file(head, str(b / "head.safetensors"))
    with pytest.raises(CheckpointError, match="not the same model"):
        average_checkpoints([a, b], tmp_path / "avg")
    assert not (tmp_path / "avg").exists()

    other = _shifted_copy(tmp_path / "other", 0.0)
    cfg = json.loads((other / "config.json").read_text())
    cfg["config"]["lora_r"] = 8
    (other / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError, match="config.json differs"):
        average_checkpoints([a, other], tmp_path / "avg")

    pickled = _shifted_copy(tmp_path / "pickled", 0.0)
    torch.save({"w": torch.zeros(2)}, pickled / "extra_weights.pt")
    with pytest.raises(CheckpointError, match="extra_weights.pt would be copied unaveraged"):
        average_checkpoints([a, pickled], tmp_path / "avg")

    with pytest.raises(CheckpointError, match="two or more"):
        average_checkpoints([a], tmp_path / "avg")
    assert main(["model", "average", str(a), str(tmp_path / "missing"), "--out", str(tmp_path / "avg")]) != 0
    assert "no checkpoint there" in capsys.readouterr().err


def test_grounding_adapters_of_one_chain_average_though_their_training_records_differ(tmp_path):
    """Two grounding adapters fine-tuned one from the other record other data, starts and histories in
    config.json; those keys may differ, the model's may not. The mean loads and grounds."""
    from dearllava.models.grounding.pipeline import load_grounder

    shipped = DEFAULT_CHECKPOINT_ROOT / "grounding"
    a, b = tmp_path / "a", tmp_path / "b"
    shutil.copytree(shipped, a)
    shutil.copytree(shipped, b)
    cfg = json.loads((b / "config.json").read_text())
    cfg.update(init_from=str(a), epoch=cfg["epoch"] + 1, train_data=["elsewhere/train"],
               history={"train_loss": [9.0]})
    (b / "config.json").write_text(json.dumps(cfg))
    same = average_checkpoints([a, b], tmp_path / "same")  # the same weights: the mean grounds as the adapter
    rgb = np.full((180, 320, 3), 90, np.uint8)
    rgb[60:140, 150:180] = (200, 40, 40)
    assert load_grounder(same).ground(rgb, "red box").raw == load_grounder(a).ground(rgb, "red box").raw
    assert json.loads((same / "config.json").read_text()) == json.loads((a / "config.json").read_text())
    lora = load_file(str(b / "adapter_model.safetensors"))
    save_file({k: v + 0.01 for k, v in lora.items()}, str(b / "adapter_model.safetensors"))
    mean = load_file(str(average_checkpoints([a, b], tmp_path / "avg") / "adapter_model.safetensors"))
    first = load_file(str(a / "adapter_model.safetensors"))
    assert all(torch.allclose(mean[k], first[k] + 0.005, atol=1e-6) for k in mean)

    cfg["adapter"]["r"] = 8  # another model
    (b / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError, match="config.json differs"):
        average_checkpoints([a, b], tmp_path / "avg2")
