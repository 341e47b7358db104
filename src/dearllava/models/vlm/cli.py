"""``dearllava train --planner vlm`` options (light to import: no torch/transformers here).

Paper-scale run (4 GPUs, batch 12 in total, bf16, lr in 1e-5..1e-4)::

    accelerate launch --num_processes 4 -m dearllava.cli.main train --planner vlm \\
        --backbone llava-v1.6-vicuna-7b --dtype bfloat16 --mixed-precision bf16 \\
        --batch-size 3 --lr 5e-5 --weight-decay 1e-3 --patience 4 --modality depth \\
        --data DATA/env_* --out runs/vlm7b [--gradient-checkpointing] [--quantization 4bit]
"""

from __future__ import annotations

import argparse


def add_train_arguments(group) -> None:
    """Add the VLM planner's options to ``group`` (an argparse argument group of ``train``).

    The data option ``--modality`` also selects the VLM input: ``rgb`` feeds RGB, ``depth`` (and
    ``both``) feed depth. ``--num-keypoints`` and ``--max-depth`` are shared with the other planners.
    """
    group.add_argument(
        "--backbone",
        default=None,
        help="tiny (built-in, default), llava-v1.6-vicuna-7b, a HF name or a local folder",
    )
    group.add_argument(
        "--pooling", choices=("attention", "mean"), default=None, help="head pooling (attention)"
    )
    group.add_argument(
        "--goal-encoding",
        choices=("text", "embedding"),
        default=None,
        help="goal written as text after <goal> (text, the paper) or a learned embedding",
    )
    group.add_argument(
        "--lora-targets",
        default=None,
        help="comma-separated LM projections: q,k,v (default), o, gate, up, down",
    )
    group.add_argument("--lora-r", type=int, default=None, help="LoRA rank (16)")
    group.add_argument("--lora-alpha", type=int, default=None, help="LoRA alpha (32)")
    group.add_argument("--lora-dropout", type=float, default=None, help="LoRA dropout (0.05)")
    group.add_argument(
        "--grid",
        nargs=2,
        type=int,
        metavar=("ROWS", "COLS"),
        default=None,
        help="Any-Resolution sub-patch grid (2 2: global view + 4 tiles)",
    )
    group.add_argument(
        "--prompt",
        choices=("paper", "short"),
        default=None,
        help="planning prompt: paper (Vicuna preamble + instruction, default) or short (13 tokens at tiny scale)",
    )
    group.add_argument(
        "--head-keypoints",
        choices=("absolute", "straight_residual"),
        default=None,
        help="head output: keypoints (absolute, the paper) or offsets from the straight line to the goal",
    )
    group.add_argument(
        "--head-goal-skip",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="the head also reads the goal directly, beside the pooled hidden state (off: the paper)",
    )
    group.add_argument(
        "--pool-queries",
        type=int,
        default=None,
        help="attention-pooling queries whose pooled vectors the head reads (1: the paper)",
    )
    group.add_argument(
        "--dtype",
        choices=("float32", "bfloat16", "float16"),
        default=None,
        help="backbone weight dtype (float32; bfloat16 for 7B on GPU)",
    )
    group.add_argument(
        "--quantization",
        choices=("4bit", "8bit"),
        default=None,
        help="quantise the frozen base with bitsandbytes (GPU; pip install 'dearllava[quant]')",
    )
    group.add_argument(
        "--gradient-checkpointing",
        action="store_true",
        default=None,
        help="activation checkpointing in the backbone",
    )
