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


@pytest.fixture
def make_planning_batch():
    """``make_planning_batch(b=2)`` -> a VLM planner batch: depth metres [B,1,72,128], goals [B,3] (base frame)."""

    def make(b: int = 2, seed: int = 0) -> dict:
        import torch

        g = torch.Generator().manual_seed(seed)
        depth = torch.rand(b, 1, 72, 128, generator=g) * 9.5
        goal = torch.stack([torch.linspace(2.0, 8.0, b), torch.linspace(-1.5, 1.5, b), torch.zeros(b)], dim=1)
        return {"depth": depth, "goal": goal}

    return make
