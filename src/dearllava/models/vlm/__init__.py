"""The VLM planner (the paper's core): LLaVA-NeXT + ``planning`` LoRA + attention-pooling head.

* :mod:`.backbone`: ``build_backbone(name)`` -> (model, processor); :class:`VLMBackbone` with named
  LoRA adapters (``add_lora``, ``load_lora``, ``use``).
* :mod:`.tiny`: the built-in random-init tiny LLaVA-NeXT (shipped in ``dearllava/assets``).
* :mod:`.inputs`, :mod:`.prompt`, :mod:`.goal`: depth -> Any-Resolution tiles; prompt with ``<goal>``.
* :mod:`.head`: attention / mean pooling + MLP -> keypoints and fear.
* :mod:`.config`: :class:`VLMPlannerConfig` and its constants (light: no torch).
* :mod:`.planner`: :class:`VLMPlanner` (``forward(batch) -> PlannerOutput``).
* :mod:`.checkpoint`: save / load (adapter + head + goal embedding, safetensors).
* :mod:`.params`: parameter counts of the 7B architecture on the meta device.

Importing this package does not import transformers; the submodules do.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

#: CLI option name -> VLMPlannerConfig field (``dearllava train --planner vlm``, :mod:`dearllava.cli.vlm_options`).
_OPTION_FIELDS = {
    "backbone": "backbone",
    "modality": "modality",
    "goal_encoding": "goal_encoding",
    "pooling": "pooling",
    "max_depth": "max_depth",
    "lora_r": "lora_r",
    "lora_alpha": "lora_alpha",
    "lora_dropout": "lora_dropout",
    "lora_targets": "lora_targets",
    "vision_lora_targets": "vision_lora_targets",
    "num_keypoints": "num_keypoints",
    "spline_step": "spline_step",
    "dtype": "dtype",
    "quantization": "quantization",
    "gradient_checkpointing": "gradient_checkpointing",
    "grid": "grid",
    "head_keypoints": "head_keypoints",
    "head_goal_skip": "head_goal_skip",
    "pool_queries": "pool_queries",
    "head_hypotheses": "head_hypotheses",
}


def vlm_config_from_options(options: Mapping[str, Any]):
    """``VLMPlannerConfig`` from CLI-style options (unknown keys and None values are ignored)."""
    from dearllava.models.vlm.config import VLMPlannerConfig

    kw = {field: options[key] for key, field in _OPTION_FIELDS.items() if options.get(key) is not None}
    if options.get("prompt") is not None:
        from dearllava.errors import ConfigError
        from dearllava.models.vlm.prompt import PROMPT_TEMPLATES

        if options["prompt"] not in PROMPT_TEMPLATES:
            raise ConfigError(f"prompt must be one of {sorted(PROMPT_TEMPLATES)}, got {options['prompt']!r}")
        kw["template"] = PROMPT_TEMPLATES[options["prompt"]]
    # The data option --modality: "both" loads RGB too, but the planner then still plans from depth.
    if kw.get("modality") == "both":
        kw["modality"] = "depth"
    return VLMPlannerConfig(**kw)


def build_vlm_planner(options: Mapping[str, Any], dataset=None):
    """Trainer-factory entry (``dearllava train --planner vlm``): a fresh :class:`VLMPlanner`.

    The input size is the dataset's (recorded in the config, so inference resizes to it);
    ``options`` are the CLI's (``vars(args)``).
    """
    import torch

    from dearllava.models.vlm.planner import VLMPlanner

    config = vlm_config_from_options(options)
    size = options.get("image_size") or (
        getattr(dataset, "image_size", None) if dataset is not None else None
    )
    if size is not None:
        config.image_size = (int(size[0]), int(size[1]))  # the planner resizes any input to this at inference
    seed = options.get("seed")
    if seed is not None:
        torch.manual_seed(int(seed))
    device_map = None
    if torch.cuda.is_available() and not options.get("cpu"):
        import os

        device_map = {"": int(os.environ.get("LOCAL_RANK", "0"))}
    return VLMPlanner(config, device_map=device_map)
