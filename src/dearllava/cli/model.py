"""``dearllava model``: the VLM backbone's parameter counts and token counts; rebuild the tiny backbone.

dearllava model info --backbone llava-v1.6-vicuna-7b|tiny [--json] [--height 360 --width 640]
dearllava model build-tiny --out DIR [--seed 0]
"""

from __future__ import annotations

import argparse
import json


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "model", help="VLM backbone info (parameter/token counts), build the tiny backbone"
    )
    sub = parser.add_subparsers(dest="model_command", metavar="ACTION")

    info = sub.add_parser(
        "info", help="parameter counts (meta device, no weights) and planning-prompt token counts"
    )
    info.add_argument("--backbone", default="llava-v1.6-vicuna-7b", help="llava-v1.6-vicuna-7b or tiny")
    info.add_argument(
        "--lora-targets", default="q,k,v", help="comma-separated projections (q,k,v,o,gate,up,down)"
    )
    info.add_argument("--lora-r", type=int, default=16)
    info.add_argument("--lora-alpha", type=int, default=32)
    info.add_argument("--pooling", choices=("attention", "mean"), default="attention")
    info.add_argument("--goal-encoding", choices=("text", "embedding"), default="text")
    info.add_argument("--height", type=int, default=360, help="input image height in pixels (360)")
    info.add_argument("--width", type=int, default=640, help="input image width in pixels (640)")
    info.add_argument("--json", action="store_true", help="print JSON")
    info.set_defaults(func=run_info)

    build = sub.add_parser("build-tiny", help="regenerate the tiny random-init LLaVA-NeXT backbone")
    build.add_argument("--out", required=True, help="output folder")
    build.add_argument("--seed", type=int, default=0, help="torch seed of the random initialisation (0)")
    build.set_defaults(func=run_build_tiny)

    parser.set_defaults(func=lambda args: (parser.print_help(), 1)[1])


def run_info(args: argparse.Namespace) -> int:
    from dearllava.models.vlm.info import model_info

    info = model_info(
        args.backbone,
        lora_targets=tuple(t for t in args.lora_targets.split(",") if t),
        lora_r=args.lora_r,
        lora_alpha=args.lora_alpha,
        pooling=args.pooling,
        goal_encoding=args.goal_encoding,
        height=args.height,
        width=args.width,
    )
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    c = info["parameters"]
    t = info["tokens"]
    print(f"backbone        {info['backbone']}")
    print(f"base model      {c['backbone'] / 1e9:8.3f} B parameters (frozen)")
    print(
        f"planning LoRA   {c['lora'] / 1e6:8.3f} M  (r={args.lora_r}, alpha={args.lora_alpha}, {args.lora_targets})"
    )
    print(f"trajectory head {c['head'] / 1e6:8.3f} M  ({args.pooling} pooling)")
    print(f"<goal> encoder  {c['goal'] / 1e6:8.3f} M  ({args.goal_encoding})")
    print(
        f"trainable       {c['trainable'] / 1e6:8.3f} M  = {100 * c['trainable_fraction']:.3f} % of the base"
    )
    print(f"input           {args.height} x {args.width} -> {t['tiles']} tiles of {t['tile']} px")
    text = "n/a (tokenizer not available offline)" if t["text_tokens"] is None else t["text_tokens"]
    print(f"tokens          image {t['image_tokens']}, text {text}")
    return 0


def run_build_tiny(args: argparse.Namespace) -> int:
    from dearllava.models.vlm.tiny import TinyBackboneConfig, build_tiny_backbone

    out = build_tiny_backbone(args.out, TinyBackboneConfig(seed=args.seed))
    size = sum(p.stat().st_size for p in out.iterdir() if p.is_file())
    print(f"tiny backbone (seed {args.seed}) written to {out} ({size / 1e6:.1f} MB)")
    return 0
