"""``dearllava train --planner vlm`` options, built from :class:`~dearllava.models.vlm.config.VLMPlannerConfig`.

Each flag's default, type and choices come from the config dataclass and the constants it is
checked against (:mod:`dearllava.models.vlm.config`, :mod:`dearllava.models.vlm.prompt`); ``--help``
shows the library default. Left out, a flag parses to None and
:func:`dearllava.models.vlm.vlm_config_from_options` leaves that field at the dataclass default.
Light to import: no torch or transformers (every ``dearllava`` command builds this group).

Paper-scale run (4 GPUs, batch 12 in total, bf16, lr in 1e-5..1e-4)::

    accelerate launch --num_processes 4 -m dearllava.cli.main train --planner vlm \\
        --backbone llava-v1.6-vicuna-7b --dtype bfloat16 --mixed-precision bf16 \\
        --batch-size 3 --lr 5e-5 --weight-decay 1e-3 --patience 4 --modality depth \\
        --data DATA/env_* --out runs/vlm7b [--gradient-checkpointing] [--quantization 4bit]
"""

from __future__ import annotations

import argparse

from dearllava.cli.options import add_option
from dearllava.models.vlm.config import (
    DTYPES,
    KEYPOINT_MODES,
    LORA_TARGET_NAMES,
    POOLINGS,
    QUANTIZATIONS,
    VISION_TARGET_NAMES,
    VLMPlannerConfig,
)
from dearllava.models.vlm.prompt import DEFAULT_PROMPT, GOAL_ENCODINGS, PROMPT_TEMPLATES


def comma_list(values) -> str:
    """``("q", "k", "v")`` -> ``"q,k,v"`` (the ``--lora-targets`` form; the config splits it back)."""
    return ",".join(values)


def add_train_arguments(group) -> None:
    """Add the VLM planner's options to ``group`` (an argparse argument group of ``train``).

    The data option ``--modality`` also selects the VLM input: ``rgb`` feeds RGB, ``depth`` (and
    ``both``) feed depth. ``--num-keypoints`` and ``--max-depth`` are shared with the other planners.
    """
    c = VLMPlannerConfig
    add_option(group, c, "backbone", "--backbone",
               "tiny (built-in), llava-v1.6-vicuna-7b, a HF name or a local folder", unset=True)
    add_option(group, c, "pooling", "--pooling", "trajectory-head pooling", choices=POOLINGS, unset=True)
    add_option(group, c, "goal_encoding", "--goal-encoding",
               "text: the goal's coordinates written in the prompt, closed by <goal> (the paper); "
               "embedding: a learned embedding of <goal>", choices=GOAL_ENCODINGS, unset=True)
    add_option(group, c, "lora_targets", "--lora-targets",
               f"planning LoRA's LM projections, comma-separated, any of {', '.join(LORA_TARGET_NAMES)}",
               to_flag=comma_list, unset=True)
    add_option(group, c, "vision_lora_targets", "--vision-lora-targets",
               "beyond the paper: planning LoRA also in the vision tower's feature layers, comma-separated, any "
               f"of {', '.join(VISION_TARGET_NAMES)} (none: the frozen tower, the paper)",
               to_flag=comma_list, unset=True)
    add_option(group, c, "lora_r", "--lora-r", "planning LoRA rank", unset=True)
    add_option(group, c, "lora_alpha", "--lora-alpha", "planning LoRA alpha", unset=True)
    add_option(group, c, "lora_dropout", "--lora-dropout", "planning LoRA dropout", unset=True)
    add_option(group, c, "grid", "--grid", "Any-Resolution sub-patch grid: the global view + ROWS x COLS tiles",
               metavar=("ROWS", "COLS"), unset=True)
    # No single field: the name selects VLMPlannerConfig.template from PROMPT_TEMPLATES.
    group.add_argument("--prompt", choices=tuple(PROMPT_TEMPLATES), default=None,
                       help="planning prompt: paper (Vicuna preamble + instruction) or short (13 tokens at tiny "
                            f"scale; beyond the paper) ({DEFAULT_PROMPT})")
    add_option(group, c, "head_keypoints", "--head-keypoints",
               "head output: absolute keypoints (the paper) or straight_residual: offsets from the straight "
               "line to the goal (beyond the paper)", choices=KEYPOINT_MODES, unset=True)
    add_option(group, c, "head_goal_skip", "--head-goal-skip",
               "beyond the paper: the head also reads the goal directly, beside the pooled hidden state "
               "(off: the paper)", action=argparse.BooleanOptionalAction, unset=True)
    add_option(group, c, "pool_queries", "--pool-queries",
               "attention-pooling queries whose pooled vectors the head reads; more than 1 is beyond the paper",
               unset=True)
    add_option(group, c, "head_hypotheses", "--head-hypotheses",
               "beyond the paper: candidate plans the head proposes and scores; the best-scored one is the plan, "
               "training trains each sample's cheapest (1: one plan, the paper)", unset=True)
    add_option(group, c, "dtype", "--dtype", "backbone weight dtype; bfloat16 for 7B on GPU", choices=DTYPES,
               unset=True)
    add_option(group, c, "quantization", "--quantization",
               "quantise the frozen base with bitsandbytes (GPU; pip install 'dearllava[quant]')",
               choices=QUANTIZATIONS, unset=True)
    add_option(group, c, "gradient_checkpointing", "--gradient-checkpointing",
               "activation checkpointing in the backbone", unset=True)
