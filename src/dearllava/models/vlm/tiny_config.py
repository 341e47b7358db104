"""Sizes of the tiny LLaVA-NeXT backbone (light: no torch, so ``dearllava model build-tiny --help`` is fast).

:func:`dearllava.models.vlm.tiny.build_tiny_backbone` builds it.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class TinyBackboneConfig:
    """Sizes of the tiny backbone (defaults: the shipped asset).

    Attributes:
        vision_hidden: CLIP vision width (64). vision_layers: CLIP layers (2). vision_heads: 4.
        vision_intermediate: CLIP MLP width (256). tile: tile side in pixels (112). patch: ViT patch (14).
        text_hidden: Llama width (128). text_layers: 2. text_heads: 4. text_intermediate: 512.
        grid: ``(rows, cols)`` of the Any-Resolution sub-patch grid (2, 2) -> pinpoint ``[[224, 224]]``.
        seed: torch seed of the random initialisation (0).
    """

    vision_hidden: int = 64
    vision_layers: int = 2
    vision_heads: int = 4
    vision_intermediate: int = 256
    tile: int = 112
    patch: int = 14
    text_hidden: int = 128
    text_layers: int = 2
    text_heads: int = 4
    text_intermediate: int = 512
    grid: tuple[int, int] = (2, 2)
    max_positions: int = 2048
    seed: int = 0
    extra: dict = field(default_factory=dict)
