"""Depth -> Any-Resolution tiles, and the planning prompt."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dearllava.errors import ConfigError
from dearllava.models.vlm.inputs import AnyResSplitter, batch_images, depth_to_image
from dearllava.models.vlm.prompt import format_goal


def test_depth_to_image_scales_replicates_clean_depth():
    # 10.0005 m: the few-ulp overshoot an anti-aliased resize of clean depth can give, clamped to 1
    d = torch.tensor([[[[0.0, 5.0, 10.0, 10.0005]]]])
    img = depth_to_image(d, max_depth_m=10.0)
    assert img.shape == (1, 3, 1, 4)
    assert torch.equal(img[0, :, 0], torch.tensor([0.0, 0.5, 1.0, 1.0]).expand(3, 4))


@pytest.mark.parametrize("bad", [20.0, float("nan"), float("inf"), -1.0])
def test_depth_to_image_refuses_unclean_depth(bad):
    """Depth is cleaned where it enters (dataset, ModulePlanner), not again in the model."""
    with pytest.raises(ConfigError, match="clean"):
        depth_to_image(torch.tensor([[[[0.0, 5.0, bad]]]]), 10.0)


def test_splitter_matches_the_backbone_processor():
    from transformers import AutoProcessor

    from dearllava.models.vlm.backbone import resolve_backbone

    proc = AutoProcessor.from_pretrained(resolve_backbone("tiny"))
    g = torch.Generator().manual_seed(0)
    depth = torch.nn.functional.interpolate(
        torch.rand(2, 1, 9, 16, generator=g) * 10, size=(90, 160), mode="bilinear"
    )
    img = depth_to_image(depth, 10.0)
    ours, sizes = AnyResSplitter(proc.image_processor)(img)
    ref = proc.image_processor(
        [x.numpy() for x in img], do_rescale=False, do_convert_rgb=False, return_tensors="pt"
    )
    assert ours.shape == ref["pixel_values"].shape == (2, 5, 3, 112, 112)
    assert torch.equal(sizes, ref["image_sizes"])
    diff = (ours - ref["pixel_values"]).abs()
    # the processor's PIL backend quantises to 8 bits (1/255 / CLIP std ~ 0.015)
    assert float(diff.mean()) < 0.01 and float(diff.max()) < 0.06


def test_splitter_resizes_a_replicated_depth_channel_once_to_the_same_pixels():
    """depth_to_image's three channels are one expanded view; the splitter resizes one channel for them,
    which must give exactly the pixels of three separate channels."""
    from transformers import AutoProcessor

    from dearllava.models.vlm.backbone import resolve_backbone

    splitter = AnyResSplitter(AutoProcessor.from_pretrained(resolve_backbone("tiny")).image_processor)
    depth = torch.rand(3, 1, 90, 160, generator=torch.Generator().manual_seed(1)) * 10
    img = depth_to_image(depth, 10.0)
    assert img.stride(1) == 0
    fast, _ = splitter(img)
    slow, _ = splitter(img.contiguous())
    assert torch.equal(fast, slow)
    rgb = torch.rand(1, 3, 90, 160, generator=torch.Generator().manual_seed(2))
    pixels, _ = splitter(rgb)
    assert not torch.equal(pixels[0, :, 0], pixels[0, :, 1])  # real RGB keeps its own channels


def test_7b_layout_is_5_tiles_of_336():
    from transformers.models.llava_next.image_processing_pil_llava_next import LlavaNextImageProcessorPil

    ip = LlavaNextImageProcessorPil(
        size={"shortest_edge": 336},
        crop_size={"height": 336, "width": 336},
        image_grid_pinpoints=[[672, 672]],
    )
    pixels, _ = AnyResSplitter(ip)(torch.rand(1, 3, 360, 640))
    assert pixels.shape == (1, 5, 3, 336, 336)


def test_modality_selection_and_errors():
    batch = {"depth": torch.ones(2, 1, 8, 8), "goal": torch.zeros(2, 3)}
    assert batch_images(batch, "depth", 10.0).shape == (2, 3, 8, 8)
    with pytest.raises(ConfigError, match="rgb"):
        batch_images(batch, "rgb", 10.0)
    batch["rgb"] = torch.full((2, 3, 8, 8), 0.25)
    assert torch.equal(batch_images(batch, "rgb", 10.0), batch["rgb"])
    batch["rgb"] = batch["rgb"] * 255
    with pytest.raises(ConfigError, match="0..1"):
        batch_images(batch, "rgb", 10.0)


def test_goal_text():
    assert format_goal(np.array([3.2, -1.049, -0.001]), "text") == "x=3.20 y=-1.05 z=0.00 <goal>"
    assert format_goal(np.array([3.2, -1.0, 0.0]), "embedding") == "<goal>"
    with pytest.raises(ConfigError):
        format_goal(np.zeros(3), "vector")


def test_prompt_tokens_one_goal_and_image_count(tiny_planner):
    goals = torch.tensor([[3.2, -1.05, 0.0], [12.5, -4.0, 1.3]])
    tok = tiny_planner.prompts(goals, 72, 128)
    assert bool((tok.goal_mask.sum(1) == 1).all())
    image_id = tiny_planner.backbone.model.config.image_token_id
    n_img = (tok.input_ids == image_id).sum(1)
    assert n_img.tolist() == [234, 234]  # base 8x8 + unpadded 2x2 grid with newlines, minus CLS
    # text encoding: the longer number needs more tokens -> right padding, masked
    assert tok.attention_mask[0].sum() < tok.attention_mask[1].sum()
    assert tok.attention_mask[0, -1] == 0
