"""The tiny backbone: local tokenizer, save/reload, reproducible shipped weights."""

from __future__ import annotations

import torch
from safetensors.torch import load_file

from dearllava.models.vlm.backbone import build_backbone
from dearllava.models.vlm.prompt import GOAL_TOKEN, ensure_goal_token
from dearllava.models.vlm.tiny import IMAGE_TOKEN, build_tiny_backbone, build_tiny_tokenizer, tiny_asset_dir


def test_tokenizer_numbers_digits_and_specials():
    tok = build_tiny_tokenizer()
    pieces = tok.convert_ids_to_tokens(
        tok("[0.12, 0.99] x=3.20 y=-10.05", add_special_tokens=False)["input_ids"]
    )
    # box numbers are one token each; other numbers are split into digits like Llama's tokenizer
    assert pieces == [
        "[",
        "0.12",
        ",",
        "0.99",
        "]",
        "x",
        "=",
        "3",
        ".",
        "2",
        "0",
        "y",
        "=",
        "-",
        "1",
        "0",
        ".",
        "0",
        "5",
    ]
    ids = tok(f"look {IMAGE_TOKEN}{IMAGE_TOKEN} now", add_special_tokens=False)["input_ids"]
    assert ids.count(tok.convert_tokens_to_ids(IMAGE_TOKEN)) == 2
    assert tok.unk_token_id not in tok("an unusual zebra crossing", add_special_tokens=False)["input_ids"]
    assert tok("a")["input_ids"][0] == tok.bos_token_id


def test_shipped_backbone_loads_and_goal_is_one_token():
    model, processor = build_backbone("tiny")
    assert type(model).__name__ == "LlavaNextForConditionalGeneration"
    assert model.config.vision_config.num_hidden_layers == 2 and model.config.vision_config.hidden_size == 64
    assert model.config.text_config.num_hidden_layers == 2 and model.config.text_config.hidden_size == 128
    assert model.config.image_grid_pinpoints == [[224, 224]]
    rows = model.get_input_embeddings().num_embeddings
    goal_id = ensure_goal_token(processor.tokenizer, model)
    assert goal_id == rows  # new id, embeddings resized by one row
    assert model.get_input_embeddings().num_embeddings == rows + 1
    ids = processor.tokenizer(f"the goal {GOAL_TOKEN} x=1.00", add_special_tokens=False)["input_ids"]
    assert ids.count(goal_id) == 1
    assert ensure_goal_token(processor.tokenizer, model) == goal_id  # idempotent


def test_build_tiny_reproduces_shipped_weights(tmp_path):
    out = build_tiny_backbone(tmp_path / "tiny")
    new = load_file(str(out / "model.safetensors"))
    shipped = load_file(str(tiny_asset_dir() / "model.safetensors"))
    assert set(new) == set(shipped)
    assert all(torch.equal(new[k], shipped[k]) for k in new)
    size = sum(p.stat().st_size for p in tiny_asset_dir().iterdir())
    assert size < 5e6  # package data stays a few MB


def test_a_wider_language_model_takes_a_pretrained_vision_tower(tmp_path, capsys):
    """``model build-tiny --text-hidden 64 --vision-from DIR``: the tower is the source's, tensor for
    tensor; the language model has the asked width; a tower of other sizes is refused."""
    import json

    import pytest

    from dearllava.cli.main import main
    from dearllava.errors import ConfigError
    from dearllava.models.vlm.tiny import TinyBackboneConfig, transplant_vision_tower

    src = build_tiny_backbone(tmp_path / "src", TinyBackboneConfig(seed=3))
    (src / "vision_pretrain.json").write_text(json.dumps({"base": "tiny", "result": {"final": {}}}))
    assert main(["model", "build-tiny", "--out", str(tmp_path / "wide"), "--text-hidden", "64", "--text-heads", "2",
                 "--text-intermediate", "128", "--vision-from", str(src)]) == 0
    assert "vision tower (" in capsys.readouterr().out
    a, b = load_file(str(src / "model.safetensors")), load_file(str(tmp_path / "wide" / "model.safetensors"))
    tower = [k for k in b if "vision_tower" in k]
    assert tower and all(torch.equal(a[k], b[k]) for k in tower)
    assert b["language_model.model.embed_tokens.weight"].shape[1] == 64
    assert json.loads((tmp_path / "wide" / "tiny_build.json").read_text())["text_hidden"] == 64
    assert json.loads((tmp_path / "wide" / "vision_pretrain.json").read_text())["transplanted_from"] == str(src)
    other = build_tiny_backbone(tmp_path / "other", TinyBackboneConfig(vision_hidden=32, vision_intermediate=64))
    with pytest.raises(ConfigError, match="vision towers differ"):
        transplant_vision_tower(src, other)


def test_build_tiny_takes_the_vision_tower_sizes(tmp_path, capsys):
    """``model build-tiny --vision-hidden 32 --vision-layers 3 ...``: a real model with that tower, which the
    projector reads at the second to last layer."""
    import json

    from transformers import AutoConfig

    from dearllava.cli.main import main

    out = tmp_path / "tower"
    assert main(["model", "build-tiny", "--out", str(out), "--vision-hidden", "32", "--vision-layers", "3",
                 "--vision-heads", "2", "--vision-intermediate", "96"]) == 0
    assert "vision tower 3 x 32" in capsys.readouterr().out
    cfg = AutoConfig.from_pretrained(out).vision_config
    assert (cfg.hidden_size, cfg.num_hidden_layers, cfg.num_attention_heads, cfg.intermediate_size) == (32, 3, 2, 96)
    weights = load_file(str(out / "model.safetensors"))
    assert weights["vision_tower.encoder.layers.2.mlp.fc1.weight"].shape == (96, 32)
    assert json.loads((out / "tiny_build.json").read_text())["vision_layers"] == 3
