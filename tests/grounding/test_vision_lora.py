"""Vision-tower LoRA of the grounding adapter: planning stays bit-identical, inference is deterministic."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dearllava.errors import ConfigError
from dearllava.models.grounding.adapter import (
    GROUNDING_ADAPTER,
    GroundingAdapterConfig,
    add_grounding_adapter,
)
from dearllava.models.grounding.inference import Grounder
from dearllava.models.vlm.backbone import vision_feature_layers, vision_lora_regex
from dearllava.train.grounding import GroundingTrainConfig, train_grounding


def _image(seed=0, box=(20, 10, 60, 40)):
    rng = np.random.default_rng(seed)
    rgb = (rng.random((60, 96, 3)) * 60 + 100).astype(np.uint8)
    x1, y1, x2, y2 = box
    rgb[y1:y2, x1:x2] = (200, 40, 40)
    return rgb


def _perturb(bb, adapter, scale=0.05, seed=1):
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for n, p in bb.model.named_parameters():
            if f".{adapter}." in n:
                p.add_(torch.randn(p.shape, generator=g) * scale)


def _vision_features(bb, rgb):
    """Selected vision-tower features (``hidden_states[vision_feature_layer]``) of the active adapter."""
    enc = bb.processor(images=[rgb], text=["USER: <image>\nx ASSISTANT:"], return_tensors="pt")
    tower = bb.model.get_submodule(bb._vision_prefix)
    with torch.no_grad():
        hs = tower(enc["pixel_values"][0], output_hidden_states=True).hidden_states
    return hs[bb.model.config.vision_feature_layer].clone()


def _vision_base_weights(bb):
    """Vision-tower base weights by their original names (peft's ``base_layer`` / ``original_module``
    wrappers removed; LoRA and per-adapter copies left out)."""
    out = {}
    for k, v in bb.vision_state().items():
        if "lora_" in k or "modules_to_save" in k:
            continue
        out[k.replace(".base_layer", "").replace(".original_module", "")] = v
    return out


def _data(n=4):
    items = []
    for k in range(n):
        x1 = 8 + 12 * k
        items.append({"rgb": _image(k, (x1, 10, x1 + 24, 40)), "query": "red box", "level": 1 + (k % 2),
                      "box": [x1 / 96, 10 / 60, (x1 + 24) / 96, 40 / 60]})
    return items


def test_vision_lora_targets_only_the_layers_that_feed_the_features(tiny_backbone):
    model = tiny_backbone.model
    assert model.config.vision_feature_layer == -2 and vision_feature_layers(model) == [0]
    add_grounding_adapter(tiny_backbone, GroundingAdapterConfig())
    vision_lora = sorted(n for n, _ in model.named_modules() if "vision_tower" in n and n.endswith("lora_A"))
    assert [n.rsplit(".", 2)[-2] for n in vision_lora] == ["fc1", "fc2", "k_proj", "out_proj", "q_proj", "v_proj"]
    assert all(".layers.0." in n for n in vision_lora)
    assert tiny_backbone.has_vision_lora(GROUNDING_ADAPTER)
    with pytest.raises(ConfigError, match="vision_targets"):
        GroundingAdapterConfig(vision_targets=("q", "gate"))
    with pytest.raises(ConfigError, match="vision LoRA targets"):
        vision_lora_regex(model, ())


@pytest.mark.slow
def test_planning_is_bit_identical_after_adding_and_training_grounding_with_vision_lora(make_planning_batch):
    from dearllava.models.vlm.planner import PLANNING_ADAPTER, VLMPlanner, VLMPlannerConfig

    torch.manual_seed(0)
    planner = VLMPlanner(VLMPlannerConfig(backbone="tiny")).eval()
    bb = planner.backbone
    _perturb(bb, PLANNING_ADAPTER)
    batch = make_planning_batch()
    rgb = _image()
    with torch.no_grad():
        before = planner(batch)
    feats_before = _vision_features(bb, rgb)
    weights_before = _vision_base_weights(bb)

    add_grounding_adapter(bb, GroundingAdapterConfig(vision_lora=True, train_vision_positions=True, position_code=True))
    from dearllava.models.grounding.position import position_code

    code = position_code(bb, GROUNDING_ADAPTER)  # the image-wide position code is on and trained
    code_before = code.proj.weight.detach().clone()
    hist = train_grounding(bb, _data(), None, GroundingTrainConfig(epochs=1, batch_size=2, lr=0.05, coord_sigma=2.0,
                                                                   vision_lr_scale=3.0))
    assert hist.steps == 2
    assert (code.proj.weight - code_before).abs().max() > 1e-3
    feats_grounding = _vision_features(bb, rgb)  # grounding active: its vision LoRA changes the features
    assert (feats_grounding - feats_before).abs().max() > 1e-3

    with torch.no_grad():
        after = planner(batch)  # switches to planning itself
    assert bb.active == PLANNING_ADAPTER
    assert torch.equal(before.keypoints, after.keypoints) and torch.equal(before.fear, after.fear)
    assert torch.equal(_vision_features(bb, rgb), feats_before)
    weights_after = _vision_base_weights(bb)
    assert weights_after.keys() == weights_before.keys()
    assert all(torch.equal(weights_before[k], weights_after[k]) for k in weights_before)
    # back to grounding: its trained features come back exactly
    bb.use(GROUNDING_ADAPTER)
    assert torch.equal(_vision_features(bb, rgb), feats_grounding)


def test_inference_is_deterministic_after_adding_and_loading_adapters(tiny_backbone, tiny_backbone_dir, tmp_path):
    from transformers import AutoProcessor, LlavaNextForConditionalGeneration

    from dearllava.models.grounding.checkpoint import load_grounding_checkpoint, save_grounding_checkpoint
    from dearllava.models.vlm.backbone import VLMBackbone

    bb = tiny_backbone
    assert not bb.model.training
    add_grounding_adapter(bb, GroundingAdapterConfig(dropout=0.5))
    # peft creates LoRA dropout in train mode; add_lora keeps the eval model in eval everywhere
    assert not any(m.training for m in bb.model.modules())
    _perturb(bb, GROUNDING_ADAPTER)
    enc = bb.processor(images=[_image()], text=["USER: <image>\nred box ASSISTANT:"], return_tensors="pt")
    with torch.no_grad():
        a, b = bb.model(**enc).logits, bb.model(**enc).logits
    assert torch.equal(a, b)
    g = Grounder(bb)
    assert g.ground(_image(), "red box").raw == g.ground(_image(), "red box").raw

    save_grounding_checkpoint(bb, tmp_path / "ck")
    fresh = VLMBackbone(LlavaNextForConditionalGeneration.from_pretrained(tiny_backbone_dir).eval(),
                        AutoProcessor.from_pretrained(tiny_backbone_dir), "tiny")
    fresh.model.train()
    load_grounding_checkpoint(fresh, tmp_path / "ck")
    assert fresh.model.training  # the caller's mode is kept (peft's load_adapter would switch to eval)
    fresh.model.eval()
    with torch.no_grad():
        assert torch.equal(fresh.model(**enc).logits, a)


def test_curriculum_and_time_box_limit_the_steps(tiny_backbone):
    add_grounding_adapter(tiny_backbone, GroundingAdapterConfig(vision_lora=False, train_vision_positions=False))
    data = _data(4)  # levels 1, 2, 1, 2
    hist = train_grounding(tiny_backbone, data, None,
                           GroundingTrainConfig(epochs=1, batch_size=2, lr=1e-3, curriculum_epochs=1))
    assert hist.steps == 1  # epoch 0 sees the two level-1 samples only
    hist = train_grounding(tiny_backbone, data, None,
                           GroundingTrainConfig(epochs=3, batch_size=1, lr=1e-3, max_seconds=0.0))
    assert hist.steps == 1 and len(hist.train_loss) == 1
