"""Tiny-scale training options: soft coordinate targets, lr groups, eval subset, run-folder layout, CLI defaults."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
import torch

from dearllava.models.grounding.adapter import GroundingAdapterConfig, add_grounding_adapter
from dearllava.models.grounding.prompt import encode_training_batch
from dearllava.models.grounding.train import (
    answer_token_loss,
    coordinate_token_ids,
    parameter_groups,
    trainable_parameters,
)


def _rgb(seed=0):
    return (np.random.default_rng(seed).random((60, 96, 3)) * 255).astype(np.uint8)


def test_coordinate_tokens_of_the_tiny_tokenizer(tiny_backbone):
    tok = tiny_backbone.processor.tokenizer
    ids = coordinate_token_ids(tok)
    assert ids.shape == (100,) and len(set(ids.tolist())) == 100
    assert tok.convert_ids_to_tokens([int(ids[0]), int(ids[37]), int(ids[99])]) == ["0.00", "0.37", "0.99"]


def test_plain_loss_equals_the_model_loss_and_soft_targets_reward_near_misses(tiny_backbone):
    bb = tiny_backbone
    enc = encode_training_batch(bb.processor, [_rgb(0), _rgb(1)], ["red box", "person"], [[0.2, 0.1, 0.6, 0.7], None])
    labels = enc.pop("labels")
    with torch.no_grad():
        out = bb.model(**enc, labels=labels)
    ids = coordinate_token_ids(bb.processor.tokenizer)
    assert torch.allclose(answer_token_loss(out.logits, labels, ids, 0.0), out.loss, atol=1e-5)

    # one answer token "0.40": a peaked prediction at 0.41 must cost less than one at 0.93 with soft
    # targets, and the same with plain cross-entropy (both are simply wrong there)
    vocab = out.logits.shape[-1]
    lab = torch.full((1, 2), -100)
    lab[0, 1] = ids[40]

    def peaked(at):
        lg = torch.zeros(1, 2, vocab)
        lg[0, 0, ids[at]] = 8.0
        return lg

    near, far = answer_token_loss(peaked(41), lab, ids, 2.0), answer_token_loss(peaked(93), lab, ids, 2.0)
    assert near < far - 1.0
    plain_near, plain_far = answer_token_loss(peaked(41), lab, ids, 0.0), answer_token_loss(peaked(93), lab, ids, 0.0)
    assert torch.allclose(plain_near, plain_far)


def test_vision_and_projector_parameters_get_the_scaled_lr(tiny_backbone):
    add_grounding_adapter(tiny_backbone, GroundingAdapterConfig())
    params = trainable_parameters(tiny_backbone.model)
    groups = parameter_groups(tiny_backbone.model, params, 1e-3, 3.0)
    assert [g["lr"] for g in groups] == [1e-3, 3e-3]
    fast = {id(p) for p in groups[1]["params"]}
    names = {n for n, p in tiny_backbone.model.named_parameters() if id(p) in fast}
    assert names and all("vision_tower" in n or "multi_modal_projector" in n for n in names)
    assert any("position_embedding.modules_to_save.grounding" in n for n in names)
    assert sum(len(g["params"]) for g in groups) == len(params)


def test_eval_subset_is_fixed_and_spread():
    from dearllava.errors import ConfigError
    from dearllava.models.grounding.pipeline import eval_indices

    assert eval_indices(5, None) == [0, 1, 2, 3, 4] and eval_indices(5, 9) == [0, 1, 2, 3, 4]
    idx = eval_indices(703, 200)
    assert len(idx) == 200 and idx[0] == 0 and idx[-1] == 702 and idx == eval_indices(703, 200)
    with pytest.raises(ConfigError):
        eval_indices(10, 0)


def test_run_folder_resolves_to_best(tmp_path):
    from dearllava.errors import CheckpointError
    from dearllava.models.grounding.checkpoint import read_grounding_config, resolve_grounding_dir

    best = tmp_path / "run" / "best"
    best.mkdir(parents=True)
    (best / "config.json").write_text(json.dumps({"planner": "grounding", "backbone": "tiny"}))
    (best / "adapter_config.json").write_text("{}")
    (best / "adapter_model.safetensors").write_bytes(b"")
    assert resolve_grounding_dir(tmp_path / "run") == best
    assert read_grounding_config(tmp_path / "run")["backbone"] == "tiny"
    with pytest.raises(CheckpointError, match="adapter 'grounding' missing"):
        read_grounding_config(tmp_path)


def test_cli_defaults_depend_on_the_backbone():
    from dearllava.cli.grounding import grounding_options
    from dearllava.train.grounding import GroundingTrainConfig, tiny_scale_defaults

    TINY_DEFAULTS, NEUTRAL_DEFAULTS = tiny_scale_defaults(True), tiny_scale_defaults(False)
    # the shipped adapters' recipe on the tiny backbones; elsewhere the library's own defaults
    assert TINY_DEFAULTS == {"vision_lora": True, "position_code": True, "coord_sigma": 2.0, "vision_lr_scale": 1.0,
                             "curriculum_epochs": 0, "lr_patience": 1, "pointer_weight": 1.0}
    lib = GroundingTrainConfig()
    assert NEUTRAL_DEFAULTS == {"vision_lora": False, "position_code": False, "coord_sigma": lib.coord_sigma,
                                "vision_lr_scale": lib.vision_lr_scale, "curriculum_epochs": lib.curriculum_epochs,
                                "lr_patience": lib.lr_patience, "pointer_weight": lib.pointer_weight}

    def ns(**kw):
        base = {"backbone": None, "vision_lora": None, "coord_sigma": None, "vision_lr_scale": None,
                "curriculum_epochs": None, "lr_patience": None, "position_code": None, "pointer_weight": None}
        return argparse.Namespace(**{**base, **kw})

    assert grounding_options(ns()) == TINY_DEFAULTS and TINY_DEFAULTS["vision_lora"] is True
    assert grounding_options(ns(backbone="llava-v1.6-vicuna-7b")) == NEUTRAL_DEFAULTS
    assert grounding_options(ns(vision_lora=False, coord_sigma=0.0))["vision_lora"] is False
    assert grounding_options(ns(vision_lora=False, coord_sigma=0.0))["coord_sigma"] == 0.0


def test_adapter_grid_round_trips_and_bad_grids_are_config_errors():
    from dearllava.errors import ConfigError

    cfg = GroundingAdapterConfig(grid=[2, 3])
    assert cfg.grid == (2, 3) and cfg.to_dict()["grid"] == [2, 3]
    assert GroundingAdapterConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    assert GroundingAdapterConfig.from_dict({}).grid is None  # checkpoints saved before the option
    for bad in ([2], [0, 2], [2, 9], [2.5, 2], [True, 2], "23"):
        with pytest.raises(ConfigError, match="grid must be"):
            GroundingAdapterConfig(grid=bad)
