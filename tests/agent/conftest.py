"""The tiny VLM backbone for grounding tests (the shipped asset, or built into a temp dir if absent)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def tiny_backbone_dir(tmp_path_factory):
    from dearllava.models.vlm.tiny import build_tiny_backbone, tiny_asset_dir

    d = tiny_asset_dir()
    if (d / "config.json").is_file():
        return d
    return build_tiny_backbone(tmp_path_factory.mktemp("tiny-llava-next"))


@pytest.fixture
def tiny_backbone(tiny_backbone_dir):
    """A fresh VLMBackbone on the tiny LLaVA-NeXT (no adapters yet)."""
    from transformers import AutoProcessor, LlavaNextForConditionalGeneration

    from dearllava.models.vlm.backbone import VLMBackbone

    model = LlavaNextForConditionalGeneration.from_pretrained(tiny_backbone_dir).eval()
    processor = AutoProcessor.from_pretrained(tiny_backbone_dir)
    return VLMBackbone(model, processor, "tiny")
