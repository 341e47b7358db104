"""``dearllava model info``: parameter counts (meta device) and planning-prompt token counts."""

from __future__ import annotations

import logging

import numpy as np

from dearllava.errors import ConfigError

log = logging.getLogger(__name__)


def _prompt_text_tokens(tokenizer, goal_encoding: str, template: str) -> int:
    """Text tokens of a planning prompt (everything but the image placeholders), BOS included."""
    from dearllava.models.vlm.prompt import GOAL_TOKEN, build_prompt, format_goal

    if GOAL_TOKEN not in tokenizer.get_vocab():
        from tokenizers import AddedToken

        tokenizer.add_tokens([AddedToken(GOAL_TOKEN, special=True, normalized=False)], special_tokens=True)
    text = build_prompt(format_goal(np.array([3.2, -1.05, 0.0]), goal_encoding), "<image>", template)
    ids = tokenizer(text)["input_ids"]
    return len(ids) - 1  # minus the single <image> placeholder


def model_info(
    backbone: str,
    lora_targets=("q", "k", "v"),
    lora_r: int = 16,
    lora_alpha: int = 32,
    pooling: str = "attention",
    goal_encoding: str = "text",
    height: int = 360,
    width: int = 640,
) -> dict:
    """Parameter counts and token counts of a VLM planner on ``backbone`` for ``H x W`` images.

    ``llava-v1.6-vicuna-7b``: the architecture on the meta device (no weights), image tokens from the
    processor's formula; text tokens only when the Vicuna tokenizer is in the local HF cache.
    ``tiny``: from the shipped backbone.
    """
    from dearllava.models.vlm.params import VICUNA_7B, planner_parameter_counts, vicuna_7b_image_tokens
    from dearllava.models.vlm.prompt import DEFAULT_TEMPLATE

    if height < 1 or width < 1:
        raise ConfigError(f"image size must be positive, got {height} x {width}")
    counts = planner_parameter_counts(
        backbone,
        lora_targets=lora_targets,
        lora_r=lora_r,
        lora_alpha=lora_alpha,
        pooling=pooling,
        goal_encoding=goal_encoding,
    )
    if backbone == VICUNA_7B:
        layout = vicuna_7b_image_tokens(height, width)
        text_tokens = None
        try:
            from transformers import AutoTokenizer

            from dearllava.models.vlm.backbone import resolve_backbone

            tok = AutoTokenizer.from_pretrained(resolve_backbone(VICUNA_7B), local_files_only=True)
            text_tokens = _prompt_text_tokens(tok, goal_encoding, DEFAULT_TEMPLATE)
        except (OSError, ValueError) as exc:
            log.debug("no local Vicuna tokenizer: %s", exc)
        tokens = dict(layout, text_tokens=text_tokens)
    else:
        from transformers import AutoProcessor

        from dearllava.models.vlm.backbone import resolve_backbone
        from dearllava.models.vlm.inputs import AnyResSplitter

        proc = AutoProcessor.from_pretrained(resolve_backbone(backbone))
        geo = AnyResSplitter(proc.image_processor).geometry(height, width)
        n_img = int(proc._get_num_multimodal_tokens(image_sizes=[(height, width)]).num_image_tokens[0])
        tokens = {
            "tiles": geo.num_tiles,
            "tile": geo.tile,
            "canvas": list(geo.canvas),
            "image_tokens": n_img,
            "text_tokens": _prompt_text_tokens(proc.tokenizer, goal_encoding, DEFAULT_TEMPLATE),
        }
    if tokens["text_tokens"] is not None:
        tokens["total_tokens"] = tokens["image_tokens"] + tokens["text_tokens"]
    return {
        "backbone": backbone,
        "parameters": counts.to_dict(),
        "tokens": tokens,
        "image_size": [height, width],
    }
