"""``dearllava model``: the VLM backbone's parameter counts and token counts; rebuild the tiny backbone.

dearllava model info --backbone llava-v1.6-vicuna-7b|tiny [--json] [--height 360 --width 640]
dearllava model build-tiny --out DIR [--seed 0] [--text-hidden 128 --text-layers 2 ...] [--vision-hidden 64 --vision-layers 2 ...] [--vision-from tiny-sim-depth]
dearllava model pretrain-tiny --out DIR [--worlds office:1 ...] [--views 200] [--minutes 6]
dearllava model average CKPT CKPT [...] --out DIR
"""

from __future__ import annotations

import argparse
import json

COMMAND = "model"
HELP = "VLM backbone info (parameter/token counts), build the tiny backbone"


def register(subparsers) -> None:
    from dearllava.cli.options import add_option
    from dearllava.models.vlm.tiny_config import TinyBackboneConfig
    from dearllava.models.vlm.vision_pretrain_config import CLASS_WEIGHTINGS, VisionPretrainConfig
    from dearllava.train.vision_pretrain import pretrain_tiny_backbone  # light until called

    parser = subparsers.add_parser(COMMAND, help=HELP)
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
    add_option(build, TinyBackboneConfig, "seed", "--seed", "torch seed of the random initialisation")
    add_option(build, TinyBackboneConfig, "text_hidden", "--text-hidden", "language model width")
    add_option(build, TinyBackboneConfig, "text_layers", "--text-layers", "language model decoder layers")
    add_option(build, TinyBackboneConfig, "text_heads", "--text-heads", "language model attention heads")
    add_option(build, TinyBackboneConfig, "text_intermediate", "--text-intermediate", "language model MLP width")
    add_option(build, TinyBackboneConfig, "vision_hidden", "--vision-hidden", "vision tower (CLIP) width")
    add_option(build, TinyBackboneConfig, "vision_layers", "--vision-layers",
               "vision tower layers (the projector reads the second to last layer's output)")
    add_option(build, TinyBackboneConfig, "vision_heads", "--vision-heads", "vision tower attention heads")
    add_option(build, TinyBackboneConfig, "vision_intermediate", "--vision-intermediate", "vision tower MLP width")
    build.add_argument("--vision-from", default=None, metavar="BACKBONE",
                       help="copy the (pretrained) vision tower of this tiny backbone (name or folder, same "
                            "vision sizes), e.g. tiny-sim-depth; the projector stays random (its output width "
                            "is the language model's)")
    build.set_defaults(func=run_build_tiny)

    pre = sub.add_parser(
        "pretrain-tiny",
        help="pretrain the tiny backbone's vision tower on simulator class/colour labels (a backbone folder)",
    )
    pre.add_argument("--out", required=True, help="output backbone folder (use it as --backbone OUT)")
    # Defaults from VisionPretrainConfig and pretrain_tiny_backbone's parameters (what run_pretrain_tiny passes).
    add_option(pre, pretrain_tiny_backbone, "backbone", "--backbone", "backbone to start from")
    pre.add_argument("--worlds", nargs="+", default=list(PRETRAIN_WORLDS),
                     help="built-in worlds NAME:SEED to render (the grounding training worlds)")
    add_option(pre, pretrain_tiny_backbone, "views_per_world", "--views", "labelled views per world")
    add_option(pre, pretrain_tiny_backbone, "image_hw", "--size", "render size in pixels",
               to_flag=lambda hw: (hw[1], hw[0]), metavar=("W", "H"))
    add_option(pre, pretrain_tiny_backbone, "grid", "--grid",
               "Any-Res grid the views are split on (default: the backbone's; 4 4 with --size 640 360 puts a "
               "person on four times the tokens)", type=int, nargs=2, metavar=("ROWS", "COLS"))
    add_option(pre, VisionPretrainConfig, "max_seconds", "--minutes", "training wall-clock budget in minutes",
               to_flag=lambda seconds: seconds / 60.0)
    add_option(pre, VisionPretrainConfig, "max_steps", "--max-steps", "optional step cap")
    add_option(pre, VisionPretrainConfig, "seed", "--seed", "seeds the views, the split and the training")
    add_option(pre, VisionPretrainConfig, "class_weighting", "--class-weighting",
               "cross-entropy weights per class: none, or sqrt_inverse (rare classes such as people count more)",
               choices=CLASS_WEIGHTINGS)
    pre.add_argument("--depth-data", nargs="+", default=None, metavar="DIR",
                     help="iPlanner folders whose depth images the tower also learns (floor/obstacle and "
                          "depth-bin labels from the camera geometry; training split only)")
    add_option(pre, pretrain_tiny_backbone, "depth_every", "--depth-every", "use every N-th depth training image")
    add_option(pre, pretrain_tiny_backbone, "depth_grid", "--depth-grid",
               "the depth planner's Any-Res grid the depth images are laid out on", metavar=("ROWS", "COLS"))
    add_option(pre, pretrain_tiny_backbone, "max_depth", "--max-depth", "the depth planner's depth clip, metres")
    add_option(pre, pretrain_tiny_backbone, "mesh_colours", "--mesh-colours",
               "render people with skin-coloured heads and forearms, shirt and trousers (the meshes' own face "
               "colours) instead of one colour per entity, as the shipped towers saw")
    pre.set_defaults(func=run_pretrain_tiny)

    avg = sub.add_parser(
        "average", help="uniform weight average of checkpoints of one model (e.g. a run's last epochs)",
        description="Write the uniform mean of the weights of two or more checkpoint folders of the same model "
                    "(a run's epochs: the average stochastic weight averaging takes, after training). The first "
                    "folder's configs are copied; trainer state, selection.json and metrics.json are not; "
                    "averaged.json records the sources.")
    avg.add_argument("checkpoints", nargs="+", metavar="CKPT", help="checkpoint folders (two or more)")
    avg.add_argument("--out", required=True, help="output checkpoint folder")
    avg.set_defaults(func=run_average)

    parser.set_defaults(func=lambda args: (parser.print_help(), 1)[1])


#: Default worlds of ``pretrain-tiny``: the grounding training worlds (seeds < 900; evaluation uses >= 900).
PRETRAIN_WORLDS = ("office:1", "office:2", "office:3", "office:4", "campus:1", "campus:2", "campus:3",
                   "campus:4", "indoor:1", "indoor:2", "indoor:3", "warehouse:1", "forest:1", "maze:1")


def run_average(args: argparse.Namespace) -> int:
    from dearllava.train.averaging import average_checkpoints

    out = average_checkpoints(args.checkpoints, args.out)
    print(f"averaged {len(args.checkpoints)} checkpoints into {out}")
    return 0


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

    cfg = TinyBackboneConfig(seed=args.seed, text_hidden=args.text_hidden, text_layers=args.text_layers,
                             text_heads=args.text_heads, text_intermediate=args.text_intermediate,
                             vision_hidden=args.vision_hidden, vision_layers=args.vision_layers,
                             vision_heads=args.vision_heads, vision_intermediate=args.vision_intermediate)
    out = build_tiny_backbone(args.out, cfg)
    if args.vision_from:
        from dearllava.models.vlm.backbone import resolve_backbone
        from dearllava.models.vlm.tiny import transplant_vision_tower

        n = transplant_vision_tower(resolve_backbone(args.vision_from), out)
        print(f"vision tower ({n} tensors) copied from {args.vision_from}")
    size = sum(p.stat().st_size for p in out.iterdir() if p.is_file())
    print(f"tiny backbone (seed {args.seed}, language model {cfg.text_layers} x {cfg.text_hidden}, vision tower "
          f"{cfg.vision_layers} x {cfg.vision_hidden}) written to "
          f"{out} ({size / 1e6:.1f} MB)")
    return 0


def run_pretrain_tiny(args: argparse.Namespace) -> int:
    from dearllava.models.vlm.vision_pretrain import VisionPretrainConfig
    from dearllava.train.vision_pretrain import pretrain_tiny_backbone

    cfg = VisionPretrainConfig(max_seconds=args.minutes * 60.0, max_steps=args.max_steps, seed=args.seed,
                               class_weighting=args.class_weighting)
    rec = pretrain_tiny_backbone(args.worlds, args.out, backbone=args.backbone, views_per_world=args.views,
                                 image_hw=(args.size[1], args.size[0]), seed=args.seed, config=cfg,
                                 depth_data=args.depth_data, depth_every=args.depth_every,
                                 depth_grid=tuple(args.depth_grid), max_depth=args.max_depth,
                                 mesh_colours=args.mesh_colours, grid=args.grid)
    first, last = rec["result"]["history"][0], rec["result"]["final"]
    views = f"{len(args.worlds) * args.views} views" + (f" + {rec['depth']['images']} depth images" if "depth" in rec else "")
    accs = ", ".join(f"{k[:-len('_accuracy')]} {first[k]:.3f} -> {last[k]:.3f}" for k in last if k.endswith("_accuracy"))
    accs += "; mean recall per class " + ", ".join(f"{k[:-len('_mean_recall')]} {first[k]:.3f} -> {last[k]:.3f}"
                                                for k in last if k.endswith("_mean_recall"))
    print(f"vision tower pretrained on {views} in {rec['result']['seconds']:.0f} s "
          f"({rec['result']['steps']} steps): held-out token accuracy {accs}")
    print(f"backbone written to {args.out} (train with --backbone {args.out})")
    return 0
