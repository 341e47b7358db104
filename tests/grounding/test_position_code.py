"""The grounding-owned image-wide position code: geometry, only active for grounding, saved and restored."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dearllava.errors import CheckpointError
from dearllava.models.grounding.adapter import (
    GROUNDING_ADAPTER,
    GroundingAdapterConfig,
    add_grounding_adapter,
)
from dearllava.models.grounding.position import POSITION_FILE, position_code, token_positions


def test_token_positions_follow_the_anyres_canvas_and_its_padding():
    # 180x320 image on a 2x2 grid of 112 px tiles (8x8 tokens of 14 px): the processor resizes it to
    # 224x126 and pastes it 49 px (3.5 tokens) from the top of the 224x224 canvas
    x, y = token_positions((180, 320), 2, 2, 8, 112)
    assert x.shape == y.shape == (4, 64)
    assert x[0, 0] == pytest.approx(0.5 / 16) and x[1, 0] == pytest.approx(8.5 / 16)  # tile (0, 1) is the right half
    assert x[3, 7] == pytest.approx(15.5 / 16)
    assert y[0, 4 * 8] == pytest.approx((4.5 * 14 - 49) / 126)  # tile row 0, token row 4 = first image row
    assert y[0, 3 * 8] < 0.01  # token row 3 straddles the image's top edge
    assert y[2, 0] == pytest.approx((8.5 * 14 - 49) / 126)  # tile (1, 0), token row 0
    # a tall image pads left and right instead
    x, y = token_positions((320, 180), 2, 2, 8, 112)
    assert x[0, 4] == pytest.approx((4.5 * 14 - 49) / 126) and y[2, 0] == pytest.approx(8.5 / 16)


def test_token_positions_match_the_processor_pixels(tiny_backbone):
    # paint the image's left third white: tokens whose centre lies there see bright pixels
    import numpy as np

    rgb = np.zeros((180, 320, 3), np.uint8)
    rgb[:, :107] = 255
    rgb[:60] = 255  # and the top third
    pv = tiny_backbone.processor.image_processor(images=[rgb], return_tensors="pt")["pixel_values"][0, 1:]  # tiles
    x, y = token_positions((180, 320), 2, 2, 8, 112)
    centre = pv[:, 0].unfold(1, 14, 14).unfold(2, 14, 14)[..., 7, 7].reshape(4, 64)  # red channel at token centres
    inside = (y >= 0) & (y < 1)
    bright = (x < 106 / 320) | (y < 59 / 180)
    dark = (x > 108 / 320) & (y > 61 / 180) & (y < 1)
    assert (centre[inside & bright] > 1.0).all() and (centre[dark] < -1.0).all()


def _features(bb, rgb):
    enc = bb.processor(images=[rgb], text=["USER: <image>\nx ASSISTANT:"], return_tensors="pt")
    with torch.no_grad():
        out = bb.model.model.get_image_features(enc["pixel_values"], enc["image_sizes"])
    return torch.cat(list(out.pooler_output))


def test_position_code_is_active_only_for_grounding_and_saved_with_it(tiny_backbone, tiny_backbone_dir, tmp_path):
    from transformers import AutoProcessor, LlavaNextForConditionalGeneration

    from dearllava.models.grounding.checkpoint import load_grounding_checkpoint, save_grounding_checkpoint
    from dearllava.models.vlm.backbone import LoraSpec, VLMBackbone

    bb = tiny_backbone
    rgb = (np.random.default_rng(0).random((60, 96, 3)) * 255).astype(np.uint8)
    base = _features(bb, rgb)
    bb.add_lora("planning", LoraSpec())
    add_grounding_adapter(bb, GroundingAdapterConfig(vision_lora=False, train_vision_positions=False,
                                                     train_projector=False, train_output_head=False,
                                                     position_code=True))
    code = position_code(bb, GROUNDING_ADAPTER)
    assert code is not None and position_code(bb, "planning") is None
    names = [n for n, p in bb.model.named_parameters() if "grounding_position" in n]
    assert names and all(f".{GROUNDING_ADAPTER}." in n for n in names)  # trained with the adapter
    grounded = _features(bb, rgb)
    assert grounded.shape == base.shape and (grounded - base).abs().max() > 1e-2
    bb.use("planning")
    assert torch.equal(_features(bb, rgb), base)  # planning sees the base features bit for bit
    bb.use(GROUNDING_ADAPTER)
    assert torch.equal(_features(bb, rgb), grounded)

    ck = save_grounding_checkpoint(bb, tmp_path / "ck")
    assert (ck / POSITION_FILE).is_file()
    fresh = VLMBackbone(LlavaNextForConditionalGeneration.from_pretrained(tiny_backbone_dir).eval(),
                        AutoProcessor.from_pretrained(tiny_backbone_dir), "tiny")
    load_grounding_checkpoint(fresh, ck)
    assert torch.equal(position_code(fresh, GROUNDING_ADAPTER).proj.weight, code.proj.weight)
    assert torch.equal(_features(fresh, rgb), grounded)

    (ck / POSITION_FILE).unlink()
    again = VLMBackbone(LlavaNextForConditionalGeneration.from_pretrained(tiny_backbone_dir).eval(),
                        AutoProcessor.from_pretrained(tiny_backbone_dir), "tiny")
    with pytest.raises(CheckpointError, match=POSITION_FILE):
        load_grounding_checkpoint(again, ck)


def test_grounding_without_position_code_leaves_the_features_alone(tiny_backbone):
    rgb = (np.random.default_rng(1).random((60, 96, 3)) * 255).astype(np.uint8)
    base = _features(tiny_backbone, rgb)
    add_grounding_adapter(tiny_backbone, GroundingAdapterConfig(vision_lora=False, train_vision_positions=False,
                                                                train_projector=False, position_code=False))
    assert position_code(tiny_backbone, GROUNDING_ADAPTER) is None
    assert torch.equal(_features(tiny_backbone, rgb), base)
