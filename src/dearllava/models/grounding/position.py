"""Grounding-owned image-wide position code added to LLaVA-NeXT's image features.

Why: LLaVA-NeXT's Any-Res input is a squashed global view plus grid tiles, and every tile goes
through the same CLIP tower with the same per-tile position embedding, so a tile token does not
say *which tile* it comes from. Only the coarse global view (8x8 on the tiny backbone) knows
image-wide positions. The first grounding run learned the box's vertical centre (correlation 0.77)
but not its horizontal centre (0.01). This module gives every image token the code of its
image-wide position.

What: for each token, its centre ``(x, y)`` in normalised image coordinates of the *original*
image (0..1, x right, y down), a fixed 2D sin/cos code (frequencies ``2 pi 2^k``, ``k <
n_freqs``, plus the raw ``x, y`` and a global-view flag), goes through one learned ``Linear``
(code -> LM hidden size) and is added to the multimodal projector's output. The global view is
resized without padding (its 8x8 grid spans the image); the grid canvas is the image resized
keeping its aspect and centred with padding, so canvas coordinates are mapped back with the same
padding rule as transformers' ``unpad_image`` (padding tokens get coordinates outside 0..1 and
are dropped by the model's unpadding anyway). ``image_newline`` tokens get nothing.

How: :func:`attach_position_code` registers the module on the inner LLaVA-NeXT model as
``grounding_position[<adapter>]`` (so its parameters are named ``...grounding_position.
grounding.proj...`` and ``train.trainable_parameters`` picks them up) and wraps the instance's
``pack_image_features`` (which receives the per-image ``[num_patches, tokens, d]`` projector
outputs and the image sizes). The code is added ONLY while the owning adapter is the peft
model's active adapter: with ``planning`` active the wrapper returns the original call's result
unchanged, so planning stays bit-identical (tested). The weights are saved next to the peft
files (``position_code.safetensors``, see :mod:`.checkpoint`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
from torch import nn

from dearllava.errors import ConfigError

POSITION_FILE = "position_code.safetensors"
ATTR = "grounding_position"


@dataclass
class PositionCodeConfig:
    """Attributes: n_freqs: sin/cos octaves per axis (6: periods 1 .. 1/32 of the image)."""

    n_freqs: int = 6

    @property
    def in_features(self) -> int:
        return 4 * self.n_freqs + 3  # sin/cos of x and y per octave, raw x, y, global flag

    def to_dict(self) -> dict:
        return asdict(self)


def sincos_code(x: torch.Tensor, y: torch.Tensor, is_global: float, n_freqs: int) -> torch.Tensor:
    """Fixed code of normalised image positions ``x, y`` (same shape ``[...]``) -> ``[..., 4 n + 3]``."""
    freqs = 2.0 * math.pi * (2.0 ** torch.arange(n_freqs, dtype=x.dtype, device=x.device))
    ax, ay = x[..., None] * freqs, y[..., None] * freqs
    flag = torch.full_like(x, is_global)[..., None]
    return torch.cat([ax.sin(), ax.cos(), ay.sin(), ay.cos(), x[..., None], y[..., None], flag], dim=-1)


def token_positions(image_size_hw, n_rows: int, n_cols: int, side: int, tile_px: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Normalised image ``(x, y)`` (each ``[n_rows * n_cols, side * side]``) of the grid tokens' centres.

    Tile order and token order are those of the projector output (tiles row-major, tokens
    row-major inside a tile). ``image_size_hw``: original image (H, W) in pixels; ``tile_px``: tile
    side in pixels (the vision tower's ``image_size``). The geometry is the LLaVA-NeXT processor's:
    the image is resized with its aspect ratio to fit the ``n_rows * tile_px`` x ``n_cols * tile_px``
    canvas (the short side rounded up) and pasted centred (offset floored). Values outside ``[0, 1)``
    are canvas padding.
    """
    h, w = (int(v) for v in image_size_hw)
    ch, cw = n_rows * tile_px, n_cols * tile_px
    if cw / w < ch / h:  # wider than the canvas: padded top and bottom
        new_w, new_h = cw, min(math.ceil(h * cw / w), ch)
    else:
        new_w, new_h = min(math.ceil(w * ch / h), cw), ch
    off_x, off_y = (cw - new_w) // 2, (ch - new_h) // 2
    px = tile_px / side  # pixels per token
    xs = ((torch.arange(n_cols * side) + 0.5) * px - off_x) / new_w
    ys = ((torch.arange(n_rows * side) + 0.5) * px - off_y) / new_h
    yy, xx = torch.meshgrid(ys, xs, indexing="ij")  # [canvas rows, canvas cols]
    # canvas [tile_r, r, tile_c, c] -> [tile_r, tile_c, r, c] -> [tiles, side * side]
    def tiles(t):
        return t.view(n_rows, side, n_cols, side).permute(0, 2, 1, 3).reshape(n_rows * n_cols, side * side)

    return tiles(xx), tiles(yy)


def crop_token_positions(image_size_hw, model_config) -> tuple[torch.Tensor, torch.Tensor]:
    """Normalised image ``(x, y)`` of every vision token, each ``[1 + tiles, side * side]``, in the
    processor's crop order: crop 0 is the global view (the whole image squashed to one tile), crops
    1.. the Any-Resolution grid tiles (:func:`token_positions`). Values outside ``[0, 1)`` are
    canvas padding."""
    from transformers.models.llava_next.modeling_llava_next import get_anyres_image_grid_shape

    vc = model_config.vision_config
    side = vc.image_size // vc.patch_size
    size = [int(v) for v in image_size_hw]
    g = (torch.arange(side, dtype=torch.float32) + 0.5) / side
    gy, gx = torch.meshgrid(g, g, indexing="ij")
    rows, cols = get_anyres_image_grid_shape(size, model_config.image_grid_pinpoints, vc.image_size)
    tx, ty = token_positions(size, rows, cols, side, vc.image_size)
    return torch.cat([gx.reshape(1, -1), tx], 0), torch.cat([gy.reshape(1, -1), ty], 0)


class GroundingPositionCode(nn.Module):
    """Learned projection of the fixed image-wide position code, added to image tokens."""

    def __init__(self, hidden_size: int, config: PositionCodeConfig | None = None):
        config = PositionCodeConfig() if config is None else config
        super().__init__()
        if config.n_freqs < 1:
            raise ConfigError(f"PositionCodeConfig.n_freqs must be >= 1, got {config.n_freqs}")
        self.config = config
        self.proj = nn.Linear(config.in_features, hidden_size)

    def add_to(self, image_features, image_sizes, model_config) -> list[torch.Tensor]:
        """``image_features``: per image ``[num_patches, side*side, d]`` projector outputs (global
        view first, then the grid tiles); ``image_sizes`` ``[n, 2]`` (H, W) pixels. Returns new tensors."""
        out = []
        for feat, size in zip(image_features, image_sizes):
            dev, dt = feat.device, feat.dtype
            xs, ys = crop_token_positions(size.tolist() if torch.is_tensor(size) else size, model_config)
            if feat.shape[0] == 1:  # no grid tiles: the global view only
                xs, ys = xs[:1], ys[:1]
            if feat.shape[:2] != xs.shape:
                raise ConfigError(f"grounding position code: features {tuple(feat.shape[:2])} (patches, tokens), "
                                  f"the layout expects {tuple(xs.shape)}")
            code = torch.cat([sincos_code(xs[:1], ys[:1], 1.0, self.config.n_freqs),
                              sincos_code(xs[1:], ys[1:], 0.0, self.config.n_freqs)], 0)
            out.append(feat + self.proj(code.to(device=dev, dtype=self.proj.weight.dtype)).to(dt))
        return out


def _inner(model):
    inner = getattr(model, "model", model)
    if not hasattr(inner, "pack_image_features"):
        raise ConfigError(f"{type(model).__name__} has no LLaVA-NeXT pack_image_features: no position code")
    return inner


def attach_position_code(backbone, adapter: str, config: PositionCodeConfig | None = None) -> GroundingPositionCode:
    """Add a fresh position code owned by ``adapter`` to the VLMBackbone's model (active only while
    ``adapter`` is peft's active adapter). Returns the module."""
    config = PositionCodeConfig() if config is None else config
    inner = _inner(backbone.model)
    holder = getattr(inner, ATTR, None)
    if holder is None:
        holder = nn.ModuleDict()
        setattr(inner, ATTR, holder)
        original = inner.pack_image_features

        def pack_image_features(image_features, image_sizes, *args, **kwargs):
            active = getattr(backbone.peft, "active_adapter", None) if backbone.peft is not None else None
            if active in holder:
                image_features = holder[active].add_to(image_features, image_sizes, inner.config)
            return original(image_features, image_sizes, *args, **kwargs)

        inner.pack_image_features = pack_image_features  # instance attribute: only this model
    if adapter in holder:
        raise ConfigError(f"adapter {adapter!r} already has a position code")
    ref = next(backbone.model.parameters())
    module = GroundingPositionCode(inner.config.text_config.hidden_size, config).to(ref.device)
    holder[adapter] = module
    holder.train(backbone.model.training)  # a new module is in train mode; keep the model's mode
    return module


def position_code(backbone, adapter: str) -> GroundingPositionCode | None:
    """The position code owned by ``adapter``, or None."""
    holder = getattr(getattr(backbone.model, "model", backbone.model), ATTR, None)
    return holder[adapter] if holder is not None and adapter in holder else None


def packed_token_positions(image_size_hw, model_config) -> tuple[torch.Tensor, torch.Tensor]:
    """Normalised image ``(x, y)`` of every image token *in the language model's sequence*.

    LLaVA-NeXT packs an image as the global view's ``side * side`` tokens, then the grid canvas
    with its padding rows (or columns) cut off (transformers' ``unpad_image``) and one newline token
    after each canvas row. Newline tokens get NaN. The global view is the whole image squashed.
    Returns 1-D tensors whose length is the image's token count in ``input_ids``.
    """
    from transformers.models.llava_next.modeling_llava_next import get_anyres_image_grid_shape, unpad_image

    vc = model_config.vision_config
    side = vc.image_size // vc.patch_size
    size = [int(v) for v in image_size_hw]
    rows, cols = get_anyres_image_grid_shape(size, model_config.image_grid_pinpoints, vc.image_size)
    xs, ys = crop_token_positions(size, model_config)
    # tiles [rows * cols, side * side] -> canvas [rows * side, cols * side], as pack_image_features does
    canvas = torch.stack([xs[1:], ys[1:]]).view(2, rows, cols, side, side).permute(0, 1, 3, 2, 4)
    canvas = unpad_image(canvas.reshape(2, rows * side, cols * side), size)
    canvas = torch.cat([canvas, torch.full((2, canvas.shape[1], 1), float("nan"))], dim=2)  # newline column
    return torch.cat([xs[0], canvas[0].reshape(-1)]), torch.cat([ys[0], canvas[1].reshape(-1)])
