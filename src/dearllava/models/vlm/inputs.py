"""Planner batch -> backbone inputs: Any-Resolution tiles of the depth (or RGB) image and the prompt.

Image path (``[B, 1, H, W]`` clean depth metres, or ``[B, 3, H, W]`` RGB 0..1):

1. :func:`dearllava.data.processor.backbone_image`: depth (already cleaned where it entered, by the
   dataset or ``ModulePlanner``: 0 = no return, nothing beyond ``max_depth``) divided by
   ``max_depth`` (so 1 = ``max_depth`` metres, 0 = no return / touching), replicated to 3 channels;
   unclean depth raises ``ConfigError`` rather than being cleaned again. RGB is used as is. Both then
   take the same path.
2. Any-Resolution split with the backbone image processor's own settings (tile size, grid
   pinpoints, mean/std): the image is resized (aspect kept) and zero-padded to the best pinpoint,
   cut into tiles row-major, and preceded by the whole image resized to one tile (the global view):
   ``[B, 1 + rows * cols, 3, tile, tile]`` -- ``5 x 3 x 336 x 336`` for LLaVA-v1.6 with a 2 x 2 grid.

:class:`AnyResSplitter` does step 2 in torch on whole batches (on the GPU when there is one)
instead of calling the processor per image, because the processor's PIL backend (the one installed
without torchvision) round-trips every tile through 8-bit PIL images: ~37 ms per image here, more
than the tiny model's forward pass, and a 4 cm depth quantisation. It follows
``LlavaNextImageProcessor`` step by step (``select_best_resolution``, ``get_patch_output_size``,
centred zero padding, row-major tiles, bicubic) and a test checks it against the processor.

Text path: :class:`PromptEncoder` writes :data:`~dearllava.models.vlm.prompt.DEFAULT_TEMPLATE`
per goal, expands ``<image>`` to the number of image tokens the processor computes for the image
size, tokenises the batch (right padding) and marks the ``<goal>`` positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from dearllava.data.processor import (
    ProcessorConfig,
    backbone_image,
    depth_to_image,  # noqa: F401 - re-exported (vision pretraining, tests)
)
from dearllava.errors import ConfigError
from dearllava.models.vlm.config import MODALITIES
from dearllava.models.vlm.prompt import GOAL_TOKEN, build_prompt, format_goal


def batch_images(batch: dict, modality: str, max_depth: float) -> torch.Tensor:
    """The ``[B, 3, H, W]`` 0..1 image of a clean planner batch for ``modality`` (``depth`` or ``rgb``,
    ``max_depth`` metres): :func:`dearllava.data.processor.backbone_image` at the batch's own size."""
    if modality not in MODALITIES:
        raise ConfigError(f"modality must be one of {MODALITIES}, got {modality!r}")
    return backbone_image(batch, ProcessorConfig(max_depth_m=max_depth, modality=modality))


@dataclass(frozen=True)
class AnyResGeometry:
    """Where an ``H x W`` image goes in the Any-Resolution layout (pixels)."""

    image_size: tuple[int, int]  # (H, W) of the input
    canvas: tuple[int, int]  # best pinpoint (H, W)
    resized: tuple[int, int]  # image size inside the canvas (aspect kept)
    pad_top: int
    pad_left: int
    tile: int

    @property
    def grid(self) -> tuple[int, int]:
        return self.canvas[0] // self.tile, self.canvas[1] // self.tile

    @property
    def num_tiles(self) -> int:
        r, c = self.grid
        return 1 + r * c


class AnyResSplitter:
    """Batched torch version of the LLaVA-NeXT image processor's Any-Resolution split.

    Settings are read from the backbone's image processor: ``crop_size``/``size`` (tile),
    ``image_grid_pinpoints``, ``image_mean``, ``image_std``.
    """

    def __init__(self, image_processor):
        ip = image_processor
        crop = getattr(ip, "crop_size", None)
        size = getattr(ip, "size", None)
        tile = _get(crop, "height") or _get(size, "height") or _get(size, "shortest_edge")
        if not tile:
            raise ConfigError(f"cannot read the tile size from {type(ip).__name__}")
        self.tile = int(tile)
        self.pinpoints = [list(p) for p in ip.image_grid_pinpoints]
        self.mean = torch.tensor(ip.image_mean, dtype=torch.float32).view(1, 3, 1, 1)
        self.std = torch.tensor(ip.image_std, dtype=torch.float32).view(1, 3, 1, 1)

    def geometry(self, height: int, width: int) -> AnyResGeometry:
        from transformers.image_processing_utils import get_patch_output_size, select_best_resolution
        from transformers.image_utils import ChannelDimension

        canvas = tuple(select_best_resolution((height, width), self.pinpoints))
        shape_only = np.broadcast_to(np.zeros((), np.float32), (1, height, width))
        new_h, new_w = get_patch_output_size(shape_only, canvas, ChannelDimension.FIRST)
        # Same split of the padding as the processor: the extra pixel goes after.
        return AnyResGeometry(
            image_size=(height, width),
            canvas=canvas,
            resized=(new_h, new_w),
            pad_top=(canvas[0] - new_h) // 2,
            pad_left=(canvas[1] - new_w) // 2,
            tile=self.tile,
        )

    def __call__(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``[B, 3, H, W]`` 0..1 -> (``pixel_values [B, N, 3, tile, tile]`` normalised, ``image_sizes [B, 2]``)."""
        b, _, h, w = images.shape
        g = self.geometry(h, w)
        x = images.float()
        if x.shape[1] == 3 and x.stride(1) == 0:
            # One channel seen three times (depth_to_image's expanded view): the resize is per channel, so
            # resizing it once gives the same pixels (tested) in 6.7 instead of 17.9 ms for 16 images at 320 x 180
            # (benchmarks/profile_vlm_step.py).
            x = x[:, :1]
        resized = _resize(x, g.resized)
        ch, cw = g.canvas
        canvas = x.new_zeros(b, 3, ch, cw)
        canvas[:, :, g.pad_top : g.pad_top + g.resized[0], g.pad_left : g.pad_left + g.resized[1]] = resized
        t = self.tile
        rows, cols = g.grid
        # [B, 3, rows, t, cols, t] -> [B, rows, cols, 3, t, t] -> row-major tiles
        tiles = canvas.view(b, 3, rows, t, cols, t).permute(0, 2, 4, 1, 3, 5).reshape(b, rows * cols, 3, t, t)
        whole = _resize(x, (t, t)).expand(-1, 3, -1, -1).unsqueeze(1)
        pixels = torch.cat([whole, tiles], dim=1)
        mean, std = self.mean.to(pixels.device), self.std.to(pixels.device)
        pixels = (pixels - mean.unsqueeze(1)) / std.unsqueeze(1)
        sizes = torch.tensor([[h, w]] * b, dtype=torch.long, device=images.device)
        return pixels, sizes


def _get(obj, key):
    if obj is None:
        return None
    if isinstance(obj, dict):
        return obj.get(key)
    return getattr(obj, key, None)


def _resize(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Bicubic resize with anti-aliasing (as PIL), clamped to the 0..1 range of the input images."""
    if tuple(x.shape[-2:]) == tuple(size):
        return x
    return F.interpolate(x, size=size, mode="bicubic", align_corners=False, antialias=True).clamp(0.0, 1.0)


@dataclass
class TokenizedPrompts:
    """``input_ids``/``attention_mask`` ``[B, T]`` (right padded) and ``goal_mask`` ``[B, T]`` bool."""

    input_ids: torch.Tensor
    attention_mask: torch.Tensor
    goal_mask: torch.Tensor


class PromptEncoder:
    """Builds and tokenises the planning prompts of a batch.

    Args:
        processor: the backbone's processor (tokenizer + image processor; gives the image token count).
        goal_encoding: ``"text"`` or ``"embedding"`` (see :mod:`.prompt`).
        template: prompt template with ``{image}`` and ``{goal}``.
    """

    def __init__(self, processor, goal_encoding: str, template: str):
        self.processor = processor
        self.tokenizer = processor.tokenizer
        self.goal_encoding = goal_encoding
        self.template = template
        self.image_token = getattr(processor, "image_token", "<image>")
        self.goal_id = self.tokenizer.convert_tokens_to_ids(GOAL_TOKEN)
        if self.goal_id is None or self.goal_id == self.tokenizer.unk_token_id:
            raise ConfigError(f"{GOAL_TOKEN} is not in the tokenizer; call ensure_goal_token first")
        self._cache: dict[tuple, TokenizedPrompts] = {}

    def num_image_tokens(self, height: int, width: int) -> int:
        """Image placeholder tokens the model fills for an ``H x W`` image (processor's own count)."""
        data = self.processor._get_num_multimodal_tokens(image_sizes=[(height, width)])
        return int(data.num_image_tokens[0])

    def prompts(self, goals: np.ndarray, height: int, width: int) -> list[str]:
        image_text = self.image_token * self.num_image_tokens(height, width)
        return [build_prompt(format_goal(g, self.goal_encoding), image_text, self.template) for g in goals]

    def __call__(self, goals: torch.Tensor, height: int, width: int) -> TokenizedPrompts:
        """Tokenise the prompts of ``goals [B, 3]`` (base frame, metres) for ``H x W`` images."""
        g = goals.detach().float().cpu().numpy()
        if self.goal_encoding == "embedding":
            # The prompt does not depend on the goal: tokenise once per (B, H, W).
            key = (len(g), height, width)
            if key not in self._cache:
                self._cache[key] = self._tokenize(self.prompts(g[:1], height, width) * len(g))
            return self._cache[key]
        return self._tokenize(self.prompts(g, height, width))

    def _tokenize(self, texts: list[str]) -> TokenizedPrompts:
        enc = self.tokenizer(texts, padding=True, return_tensors="pt", add_special_tokens=True)
        ids = enc["input_ids"]
        goal_mask = ids == self.goal_id
        counts = goal_mask.sum(dim=1)
        if not bool((counts == 1).all()):
            raise ConfigError(
                f"every prompt needs exactly one {GOAL_TOKEN} token, got counts {counts.tolist()}"
            )
        return TokenizedPrompts(ids, enc["attention_mask"], goal_mask)
