"""``dearllava grounding collect|eval`` and the ``--planner grounding`` branch of ``dearllava train``.

* ``dearllava grounding collect --worlds office:0 campus:0 ... --out DIR [--val-worlds ...]``:
  render grounding samples (images + JSONL) from built-in worlds into ``DIR/train`` (and ``DIR/val``).
* ``dearllava train --planner grounding --data DIR/train --val-data DIR/val --out RUN``: train the
  ``grounding`` LoRA into ``RUN/last`` (every epoch) and ``RUN/best``; prints and writes held-out
  accuracy at IoU >= 0.5 and "not found" precision/recall (``RUN/best/metrics.json``). It runs on
  the shared trainer (:mod:`dearllava.train.grounding`), so the shared options mean what they mean
  for the planners (``--resume --grad-accum --mixed-precision --num-workers --max-val-steps
  --max-steps --lr-schedule --min-lr --seed --cpu --no-progress``), except ``--patience``: the
  early-stop patience here (``--lr-patience`` is the plateau's); plus the VLM group's ``--backbone
  --lora-r --lora-alpha --lora-dropout --lora-targets --grid`` (``--grid ROWS COLS``: the adapter's own
  Any-Res grid, saved with it; with ``--init-from`` it replaces the checkpoint's) and ``--prompt-order``
  (image_first / query_first, saved likewise). Any other ``train`` option is refused with
  a :class:`~dearllava.errors.ConfigError` (:data:`NOT_FOR_GROUNDING`). The tiny-scale
  options (vision LoRA, position code, soft coordinate targets, pointer probe) default on for the
  tiny backbones (``tiny``, ``tiny-sim``) and off otherwise; see docs/grounding.md (recommended on
  ``tiny-sim``: ``--batch-size 8 --lr 1e-3``).
* ``dearllava grounding collect ... --paraphrase-split [SEED]``: hold a seeded set of phrasings out of
  ``DIR/train``; ``DIR/val`` samples are tagged ``seen`` / ``heldout``.
* ``dearllava grounding eval --checkpoint CKPT --data DIR``: the same metrics for a saved adapter, also
  per phrasing (seen / held-out, per level) and per world family ("not found" precision / recall).
* ``dearllava grounding goal-error --data DIR [--checkpoint CKPT | --true-boxes-only]``: goal error
  (metres, to the true entity) of each box -> goal projection rule on re-rendered held-out views,
  with the true boxes and with the adapter's predicted boxes (default: the shipped adapter).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from dearllava.models.grounding.mirror import FUSE_RULES
from dearllava.models.grounding.prompt_order import PROMPT_ORDERS

COMMAND = "grounding"
HELP = "grounding samples from the simulator; evaluate a grounding adapter"


def add_train_arguments(group) -> None:
    """Options of ``dearllava train --planner grounding`` (others are shared with the planners)."""
    group.add_argument("--val-data", nargs="+", type=Path, default=None,
                       help="held-out grounding sample folders (metrics are computed on them)")
    group.add_argument("--no-train-projector", action="store_true",
                       help="grounding: LoRA only, keep the multimodal projector frozen (use with a pretrained backbone)")
    group.add_argument("--no-train-output-head", action="store_true",
                       help="grounding: keep lm_head frozen (use with a pretrained backbone)")
    group.add_argument("--vision-lora", action=argparse.BooleanOptionalAction, default=None,
                       help="grounding: LoRA also on the vision tower (q/k/v/out, fc1/fc2) and a per-adapter copy of "
                            "its position embedding; off while planning (default: on for the tiny backbone)")
    group.add_argument("--position-code", action=argparse.BooleanOptionalAction, default=None,
                       help="grounding: add a learned image-wide (x, y) position code to the image features, only "
                            "while grounding is active (default: on for the tiny backbones, else off)")
    group.add_argument("--coord-sigma", type=float, default=None,
                       help="grounding: Gaussian target width over coordinate tokens, in steps of 0.01; 0 = one-hot "
                            "(default: 2 for the tiny backbone, else 0)")
    group.add_argument("--vision-lr-scale", type=float, default=None,
                       help="grounding: lr factor of the vision LoRA / projector (default 1)")
    group.add_argument("--curriculum-epochs", type=int, default=None,
                       help="grounding: first N epochs on level-1 queries only (default 0)")
    group.add_argument("--lr-patience", type=int, default=None,
                       help="grounding: epochs without val improvement before lr x 0.3, floor --min-lr "
                            "(default: 1 for the tiny backbone, else constant lr)")
    group.add_argument("--pointer-weight", type=float, default=None,
                       help="grounding: weight of the training-only pointer probe loss (image tokens inside the "
                            "target box), 0 = answer tokens only (default: 1 for the tiny backbones, else 0)")
    group.add_argument("--shift-augment", type=int, default=None, metavar="PX",
                       help="grounding: training views are also moved a random -PX..PX pixels sideways, the box "
                            "with them (beyond the paper; default 0: off). With --mirror-augment P, a share P is "
                            "mirrored, 'left' and 'right' swapped in the query")
    group.add_argument("--max-minutes", type=float, default=None,
                       help="wall-clock limit of training (every planner); the running epoch ends at the first step "
                            "past it, is validated and saved")
    group.add_argument("--init-from", type=Path, default=None,
                       help="start a new run from this checkpoint's weights (fresh optimizer, schedule and epochs; "
                            "planners: the same model flags as the run that saved it; grounding: its adapter "
                            "options are kept)")
    group.add_argument("--eval-limit", type=int, default=None,
                       help="grounding: evaluate on N evenly spaced held-out samples (default: all)")
    group.add_argument("--prompt-order", choices=PROMPT_ORDERS, default=None,
                       help="grounding: where the prompt puts the query, image_first (LLaVA-1.6's order, the "
                            "default of a new adapter) or query_first (every image token can attend to the "
                            "query); saved with the adapter; with --init-from it replaces the checkpoint's")


def grounding_options(args: argparse.Namespace) -> dict:
    """The tiny-scale options of ``args`` with backbone-dependent defaults filled in."""
    from dearllava.models.vlm.backbone import is_tiny_backbone
    from dearllava.train.grounding import tiny_scale_defaults

    backbone = getattr(args, "backbone", None) or "tiny"
    defaults = tiny_scale_defaults(is_tiny_backbone(backbone))
    return {k: (getattr(args, k, None) if getattr(args, k, None) is not None else v) for k, v in defaults.items()}


#: ``dearllava train`` options that ``--planner grounding`` honours (argparse dests).
GROUNDING_TRAIN_OPTIONS = frozenset({
    "planner", "data", "out", "epochs", "batch_size", "lr", "weight_decay", "lr_schedule", "patience", "min_lr",
    "max_steps", "max_val_steps", "grad_accum", "num_workers", "mixed_precision", "seed", "cpu", "resume",
    "no_progress", "backbone", "lora_r", "lora_alpha", "lora_dropout", "lora_targets",
    "val_data", "no_train_projector", "no_train_output_head", "vision_lora", "position_code", "coord_sigma",
    "vision_lr_scale", "curriculum_epochs", "lr_patience", "pointer_weight", "max_minutes", "init_from", "eval_limit",
    "grid", "keep_epochs", "prompt_order", "mirror_augment", "shift_augment",
})

#: ``dearllava train`` options that ``--planner grounding`` cannot honour, with their neutral (default)
#: values: any other value is a ConfigError (the loss weights, iPlanner data and goal options, the
#: planners' heads and closed-loop selection, the VLM planner's backbone loading options).
NOT_FOR_GROUNDING: dict[str, object] = {
    "modality": None, "image_size": None, "max_episode": None, "goal_step": None, "max_depth": None,
    "val_fraction": None, "goal_source": None, "freespace_fraction": None, "goal_min_distance": None,
    "goal_max_distance": None, "loss_alpha": None, "loss_beta": None, "loss_gamma": None, "fear_weight": None,
    "optimum_weight": 0.0, "hard_fraction": 0.0, "hard_weight": 1.0, "candidate_choice": "cross_entropy",
    "candidate_spread": 0.05, "select_suite": None, "select_every": 1,
    "select_episodes": None, "select_image_scale": None, "goal_channels": None, "num_keypoints": None,
    "pooling": None, "goal_encoding": None, "prompt": None, "head_keypoints": None,
    "head_goal_skip": None, "pool_queries": None, "head_hypotheses": None, "dtype": None, "quantization": None,
    "gradient_checkpointing": None, "vision_lora_targets": None,  # grounding's own tower LoRA: --vision-lora
}


#: ``dearllava train`` options of the grounding group that only ``--planner grounding`` honours, with their neutral
#: (default) values: given with a trajectory planner they are a ConfigError (``--max-minutes`` and ``--init-from``
#: apply to every planner).
GROUNDING_ONLY: dict[str, object] = {
    "val_data": None, "no_train_projector": False, "no_train_output_head": False, "vision_lora": None,
    "position_code": None, "coord_sigma": None, "vision_lr_scale": None, "curriculum_epochs": None,
    "lr_patience": None, "pointer_weight": None, "eval_limit": None, "prompt_order": None, "shift_augment": None,
}


def check_planner_train_options(args: argparse.Namespace) -> None:
    """Raise :class:`ConfigError` (one line) for a grounding-only ``train`` option given with a trajectory planner."""
    from dearllava.errors import ConfigError

    given = [k for k, neutral in GROUNDING_ONLY.items() if getattr(args, k, neutral) != neutral]
    if given:
        flags = ", ".join("--" + k.replace("_", "-") for k in given)
        raise ConfigError(f"{flags}: only used by --planner grounding, not by --planner {args.planner}")


def check_grounding_train_options(args: argparse.Namespace) -> None:
    """Raise :class:`ConfigError` (one line) for a ``train`` option ``--planner grounding`` cannot honour."""
    from dearllava.errors import ConfigError

    given = [k for k, neutral in NOT_FOR_GROUNDING.items() if getattr(args, k, neutral) != neutral]
    if given:
        flags = ", ".join("--" + k.replace("_", "-") for k in given)
        raise ConfigError(f"{flags}: not used by --planner grounding (it trains on grounding sample folders "
                          "with the answer-token loss); leave {} out".format("it" if len(given) == 1 else "them"))


def grounding_train_config(args: argparse.Namespace):
    """The :class:`~dearllava.train.grounding.GroundingTrainConfig` and the further trainer options of
    ``dearllava train --planner grounding`` ``args``."""
    from dearllava.errors import ConfigError
    from dearllava.train.grounding import GroundingTrainConfig

    opts = grounding_options(args)
    lr_patience = opts["lr_patience"]
    if args.lr_schedule != "plateau":  # cosine / constant: no plateau patience (not even the tiny default)
        if getattr(args, "lr_patience", None) is not None:
            raise ConfigError(f"--lr-patience applies to --lr-schedule plateau, not {args.lr_schedule}")
        lr_patience = None
    train = GroundingTrainConfig(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
                                 weight_decay=args.weight_decay, patience=args.patience, seed=args.seed,
                                 coord_sigma=opts["coord_sigma"], vision_lr_scale=opts["vision_lr_scale"],
                                 curriculum_epochs=opts["curriculum_epochs"], lr_patience=lr_patience,
                                 min_lr=args.min_lr, pointer_weight=opts["pointer_weight"],
                                 mirror_probability=args.mirror_augment,
                                 max_shift_px=getattr(args, "shift_augment", None) or 0,
                                 lr_schedule=None if args.lr_schedule == "plateau" else args.lr_schedule,
                                 max_seconds=None if args.max_minutes is None else 60.0 * args.max_minutes)
    trainer = {"max_steps_per_epoch": args.max_steps, "max_val_steps": args.max_val_steps,
               "grad_accum_steps": args.grad_accum, "num_workers": args.num_workers,
               "mixed_precision": args.mixed_precision, "cpu": bool(args.cpu), "resume": bool(args.resume),
               "progress": not args.no_progress, "keep_epochs": bool(args.keep_epochs)}
    return train, trainer


def run_train(args: argparse.Namespace) -> int:
    from dearllava.models.grounding.adapter import GroundingAdapterConfig
    from dearllava.train.grounding import train_from_folders

    check_grounding_train_options(args)
    opts = grounding_options(args)
    a = {}
    for key, field in (("lora_r", "r"), ("lora_alpha", "alpha"), ("lora_dropout", "dropout")):
        if getattr(args, key, None) is not None:
            a[field] = getattr(args, key)
    if getattr(args, "lora_targets", None):
        a["targets"] = tuple(t.strip() for t in str(args.lora_targets).split(",") if t.strip())
    if getattr(args, "grid", None):  # the VLM group's --grid ROWS COLS: the adapter's own Any-Res grid
        a["grid"] = tuple(args.grid)
    adapter = GroundingAdapterConfig(train_projector=not args.no_train_projector,
                                     train_output_head=not args.no_train_output_head,
                                     vision_lora=opts["vision_lora"], train_vision_positions=opts["vision_lora"],
                                     position_code=opts["position_code"], **a)
    train, trainer = grounding_train_config(args)
    print(f"grounding adapter: {adapter}\ntraining: {train}\ntrainer: {trainer}")
    result = train_from_folders(args.data, args.val_data, args.out, getattr(args, "backbone", None) or "tiny",
                                adapter, train, args.eval_limit, device="cpu" if args.cpu else "auto",
                                init_from=args.init_from, trainer_options=trainer,
                                prompt_order=getattr(args, "prompt_order", None))
    h = result["history"]
    losses = (f"; answer-token loss {h['train_loss'][0]:.3f} -> {h['train_loss'][-1]:.3f}"
              if h["train_loss"] else "")
    print(f"grounding: {result['train_samples']} training samples, {h['steps']} optimizer steps, "
          f"{result['epochs']} epochs ({result['stop_reason']}) in {result['train_seconds']:.0f} s{losses}")
    if result["heldout"]:
        from dearllava.models.grounding.metrics import GroundingMetrics

        print(f"held-out ({result['eval_samples']} samples): " + GroundingMetrics(**result["heldout"]).summary())
    print(f"checkpoints in {args.out}/best and {args.out}/last, metrics.json in {args.out}/best")
    return 0


def _cuda() -> bool:
    import torch

    return torch.cuda.is_available()


def register(subparsers) -> None:
    p = subparsers.add_parser(COMMAND, help=HELP)
    sub = p.add_subparsers(dest="grounding_command", metavar="ACTION")
    c = sub.add_parser("collect", help="render grounding samples (RGB + query + box) from built-in worlds")
    c.add_argument("--worlds", nargs="+", required=True, help="training worlds, e.g. office:0 campus:0 indoor:1")
    c.add_argument("--val-worlds", nargs="*", default=[], help="held-out worlds (written to OUT/val)")
    c.add_argument("--out", type=Path, required=True, help="output folder (OUT/train, OUT/val)")
    c.add_argument("--views", type=int, default=60, help="views per world (60)")
    c.add_argument("--size", nargs=2, type=int, metavar=("W", "H"), default=(640, 360), help="render size (640 360)")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--paraphrase-split", type=int, nargs="?", const=0, default=None, metavar="SEED",
                   help="hold out a seeded set of phrasings (synonyms, word variants, command templates; "
                        "docs/grounding.md): never in OUT/train, half of the OUT/val samples use one where their "
                        "query has one; samples are tagged seen/heldout and `grounding eval` reports both "
                        "(SEED default 0)")
    c.add_argument("--heldout-fraction", type=float, default=0.34,
                   help="with --paraphrase-split: fraction of each group's alternative phrasings held out (0.34)")
    c.add_argument("--paraphrase-prob", type=float, default=0.5,
                   help="probability that a sample's query is said in other words than its canonical text (0.5)")
    c.add_argument("--relation-weight", type=float, default=1.0,
                   help="how much more often entities with a place (people at desks, next to benches) are view "
                        "targets and queries that name one ('person sitting at the desk') are drawn (1.0)")
    c.add_argument("--mesh-colours", action="store_true",
                   help="render people with skin-coloured heads and forearms, shirt and trousers (default: one "
                        "colour per entity, the renders the shipped adapters were trained on)")
    c.set_defaults(func=_collect)
    e = sub.add_parser("eval", help="held-out accuracy at IoU >= 0.5 and 'not found' precision/recall")
    e.add_argument("--checkpoint", type=Path, required=True, help="grounding checkpoint folder")
    e.add_argument("--data", nargs="+", type=Path, required=True, help="grounding sample folders")
    e.add_argument("--limit", type=int, default=None, help="evaluate N evenly spaced samples (default: all)")
    e.add_argument("--predictions", type=Path, default=None, help="write per-sample answers (JSONL) here")
    e.add_argument("--out", type=Path, default=None, help="write metrics JSON here")
    e.add_argument("--num-beams", type=int, default=1,
                   help="beam search over the answer (1 = greedy, the adapter's decoding; more was measured worse)")
    e.add_argument("--mirror", action="store_true",
                   help="also ground the mirrored view (left/right swapped in the query) and average the boxes where "
                        "they agree (what the agent does unless navigate --no-mirror; docs/grounding.md)")
    e.add_argument("--view-shift", type=int, default=0, metavar="PX",
                   help="also ground the view shifted PX pixels left and right, boxes averaged where they agree "
                        "(with or without --mirror; docs/grounding.md)")
    e.add_argument("--shift-mirror", action="store_true",
                   help="shift the mirrored view too: with --mirror --view-shift PX, six views (docs/grounding.md)")
    e.add_argument("--fuse", choices=FUSE_RULES, default="first",
                   help="how the views' boxes are fused: first (the first view's box, averaged with those that "
                        "agree) or consensus (the box most views agree with; docs/grounding.md, session 14)")
    e.add_argument("--not-found-votes", type=int, default=0, metavar="K",
                   help="with further views: ground every view and answer 'not found' where at least K of them "
                        "found nothing (default 0: the first view alone decides; docs/grounding.md, session 22)")
    e.add_argument("--zoom", action="store_true",
                   help="a second look at small boxes in an enlarged crop around them (measured worse; docs/grounding.md)")
    e.set_defaults(func=_eval)
    g = sub.add_parser("goal-error", help="goal error (m) of the box -> goal projection rules on held-out renders")
    g.add_argument("--data", nargs="+", type=Path, required=True,
                   help="grounding sample folders from `dearllava grounding collect` (views are re-rendered)")
    g.add_argument("--checkpoint", type=Path, default=None,
                   help="grounding checkpoint for the predicted boxes (default: the shipped adapter)")
    g.add_argument("--true-boxes-only", action="store_true", help="skip the adapter: true boxes only")
    g.add_argument("--rules", nargs="+", default=None,
                   help="projection rules to compare, each RULE or RULE[KEY=VALUE,...] with KEY a field of "
                        "ProjectionConfig, e.g. 'depth_mode[mode_line_share=0.25]' (default: every rule's defaults)")
    g.add_argument("--limit", type=int, default=None, help="N evenly spaced positives per folder (default: all)")
    g.add_argument("--depth-noise", action="store_true",
                   help="stereo-like noise on the re-rendered depth (default: clean, as in the agent's episodes)")
    g.add_argument("--device", default="cpu")
    g.add_argument("--out", type=Path, default=None, help="write the report JSON here")
    g.add_argument("--records", type=Path, default=None, help="write per-sample errors (JSONL) here")
    g.set_defaults(func=_goal_error)
    p.set_defaults(func=lambda args: (p.print_help(), 1)[1])


def _collect(args) -> int:
    from dearllava.errors import ConfigError
    from dearllava.sim.grounding_queries import ParaphraseSplit
    from dearllava.sim.grounding_samples import GroundingCollectConfig, collect_grounding_samples

    cfg = GroundingCollectConfig(views_per_world=args.views, width=args.size[0], height=args.size[1],
                                 paraphrase_prob=args.paraphrase_prob, relation_weight=args.relation_weight,
                                 mesh_colours=args.mesh_colours)
    para = None
    if args.paraphrase_split is not None:
        if not 0 < args.heldout_fraction < 1:
            raise ConfigError(f"--heldout-fraction must be in (0, 1), got {args.heldout_fraction}")
        para = ParaphraseSplit.draw(args.paraphrase_split, args.heldout_fraction)
        print(f"paraphrase split (seed {para.seed}): {len(para.heldout)} held-out phrasings: "
              + ", ".join(para.heldout))
    for split, worlds, seed in (("train", args.worlds, args.seed), ("val", args.val_worlds, args.seed + 1)):
        if not worlds:
            continue
        meta = collect_grounding_samples(worlds, args.out / split, seed, cfg, para, split)
        n = sum(v["positives"] + v["negatives"] for v in meta["worlds"].values())
        held = sum(v["heldout_phrasings"] for v in meta["worlds"].values())
        print(f"{split}: {n} samples from {len(worlds)} world(s) in {args.out / split}"
              + (f" ({held} with a held-out phrasing)" if para is not None else ""))
    return 0


def _eval(args) -> int:
    from dearllava.models.grounding.inference import GenerationConfig
    from dearllava.models.grounding.mirror import MirrorConfig
    from dearllava.models.grounding.pipeline import evaluate_checkpoint
    from dearllava.models.grounding.zoom import ZoomConfig

    test_time = {"mirror": MirrorConfig(enabled=args.mirror, shift_px=args.view_shift, fuse=args.fuse,
                                           shift_mirror=args.shift_mirror, not_found_votes=args.not_found_votes),
                 **({"zoom": ZoomConfig()} if args.zoom else {})}
    metrics, records = evaluate_checkpoint(args.checkpoint, args.data, args.limit,
                                           generation=GenerationConfig(num_beams=args.num_beams), **test_time)
    print(f"{len(records)} samples: " + metrics.summary())
    for line in metrics.split_lines():
        print(line)
    if args.predictions:
        args.predictions.parent.mkdir(parents=True, exist_ok=True)
        args.predictions.write_text("".join(json.dumps(r) + "\n" for r in records))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(metrics.to_dict(), indent=2) + "\n")
    return 0


def _goal_error(args) -> int:
    from dearllava.eval.goal_error import goal_error_eval, goal_error_markdown
    from dearllava.eval.planners import projection_config
    from dearllava.models.grounding.projection import PROJECTION_RULES

    names = args.rules or list(PROJECTION_RULES)
    rules = {r: projection_config(r) for r in names}  # a bad rule or option fails before any model loads
    grounder = None
    if not args.true_boxes_only:
        from dearllava.agent.checkpoints import DEFAULT_CHECKPOINT_ROOT, GROUNDING_DIR
        from dearllava.models.grounding.pipeline import load_grounder

        grounder = load_grounder(args.checkpoint or DEFAULT_CHECKPOINT_ROOT / GROUNDING_DIR, args.device)
    noise = None
    if args.depth_noise:
        from dearllava.sim.camera import StereoNoise

        noise = StereoNoise()
    records = [] if args.records else None
    report = goal_error_eval(args.data, rules, grounder, args.limit, noise, records=records)
    print(f"{report['samples']} positives ({report['box_mismatch']} re-renders differ from the stored box); "
          f"goal error to the true entity, metres:")
    print(goal_error_markdown(report))
    for key in ("per_world", "per_class"):
        for name, d in report[key].items():
            print(f"{name} ({next(iter(next(iter(d.values())).values()))['samples']}): " + "; ".join(
                f"{src} {rule} median {s['median_m']:.2f} p90 {s['p90_m']:.2f}"
                for src, rs in d.items() for rule, s in rs.items() if s["goals"]))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=2) + "\n")
    if records is not None:
        args.records.parent.mkdir(parents=True, exist_ok=True)
        args.records.write_text("".join(json.dumps(r, default=float) + "\n" for r in records))
    return 0
