"""``dearllava train --planner NAME --data DIR [DIR ...] --out DIR``: train a planner with the imperative loss.

Multi-process / multi-GPU: ``accelerate launch [--num_processes N] -m dearllava.cli.main train ...``.

Planner-specific options live in argument groups registered in :data:`PLANNER_ARGUMENTS`
(planner name -> ``add_arguments(group)`` callable or lazy ``"module:function"``; a lazy module
that does not exist yet is skipped). The chosen planner's builder
(:func:`dearllava.train.factory.build_planner_model`) receives ``vars(args)``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
from pathlib import Path

COMMAND = "train"
HELP = "train a planner on iPlanner-format folders"

log = logging.getLogger(__name__)


def _add_iplanner_arguments(group) -> None:
    from dearllava.cli.options import add_option
    from dearllava.models.plannernet_config import PlannerNetConfig  # light: no torch

    # Left out (None): PlannerNetConfig's default (the VLM planner reads --num-keypoints too; same default).
    add_option(group, PlannerNetConfig, "goal_channels", "--goal-channels", "PlannerNet goal encoding width",
               unset=True)
    add_option(group, PlannerNetConfig, "num_keypoints", "--num-keypoints", "PlannerNet keypoints K", unset=True)


PLANNER_ARGUMENTS = {
    "iplanner": _add_iplanner_arguments,
    # The VLM planner's options (backbone, LoRA rank, ...), built from VLMPlannerConfig; light to import.
    "vlm": "dearllava.cli.vlm_options:add_train_arguments",
    # The grounding adapter is trained on grounding sample folders (not iPlanner env folders) by the
    # same trainer with its own task (dearllava.train.grounding); see dearllava.cli.grounding.
    "grounding": "dearllava.cli.grounding:add_train_arguments",
}

DEFAULT_MODALITY = {"iplanner": "depth", "vlm": "depth"}

DATA_OPTIONS = ("max_episode", "goal_step", "max_depth", "val_fraction")
"""iPlanner data options whose flags default to None, so that ``--planner grounding``, which does not
use them, can tell that one was given; the planners get ``DatasetConfig``'s defaults for them."""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        COMMAND,
        help=HELP,
        description="Train a planner with the imperative loss (--planner grounding: the VLM's grounding adapter with "
                    "the answer-token loss). Runs on CPU, one GPU, or many via accelerate launch.",
    )
    p.add_argument("--planner", default="iplanner", help="planner to train: iplanner (PlannerNet), vlm, or grounding (the VLM's grounding adapter)")
    p.add_argument("--data", nargs="+", type=Path, required=True, help="iPlanner env folders (each with its cost map); grounding sample folders for --planner grounding")
    p.add_argument("--out", type=Path, required=True, help="output folder (last/, best/, metrics.csv, tb/)")
    from dearllava.cli.options import add_option
    from dearllava.train.config import CANDIDATE_CHOICES, LR_SCHEDULES, MIXED_PRECISION, TrainConfig

    # Defaults and types come from TrainConfig (the field each flag sets in run()).
    g = p.add_argument_group("training")
    add_option(g, TrainConfig, "epochs", "--epochs", "total epochs")
    add_option(g, TrainConfig, "batch_size", "--batch-size", "samples per step per process")
    add_option(g, TrainConfig, "lr", "--lr", "AdamW learning rate")
    add_option(g, TrainConfig, "weight_decay", "--weight-decay", "AdamW weight decay")
    add_option(g, TrainConfig, "lr_schedule", "--lr-schedule", "plateau: ReduceLROnPlateau on the val loss "
               "(iPlanner's); cosine: per step down to --min-lr over --epochs; constant", choices=LR_SCHEDULES)
    add_option(g, TrainConfig, "patience", "--patience", "ReduceLROnPlateau / early-stop patience in epochs")
    add_option(g, TrainConfig, "min_lr", "--min-lr", "learning-rate floor")
    add_option(g, TrainConfig, "max_steps_per_epoch", "--max-steps", "cut each epoch after this many steps")
    add_option(g, TrainConfig, "max_val_steps", "--max-val-steps", "cut validation after this many batches")
    add_option(g, TrainConfig, "grad_accum_steps", "--grad-accum", "gradient accumulation steps")
    add_option(g, TrainConfig, "num_workers", "--num-workers", "DataLoader workers")
    add_option(g, TrainConfig, "mixed_precision", "--mixed-precision", "accelerate mixed precision",
               choices=MIXED_PRECISION)
    add_option(g, TrainConfig, "seed", "--seed", "seeds model init, data order and dropout")
    add_option(g, TrainConfig, "cpu", "--cpu", "train on CPU even if a GPU is present")
    add_option(g, TrainConfig, "resume", "--resume", "continue from OUT/last")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_option(g, TrainConfig, "keep_epochs", "--keep-epochs",
               "also keep every epoch's weights in OUT/epochs/epoch_NNN (not resumable), to check or average "
               "epochs after training (dearllava model average)")
    lo = p.add_argument_group("loss (defaults: the paper's initial weights; saved with the run, kept by --resume)")
    from dearllava.losses.imperative_config import ImperativeLossConfig

    # Left out, a loss weight is the paper's (ImperativeLossConfig) or, with --resume, the run's saved one.
    add_option(lo, ImperativeLossConfig, "alpha", "--loss-alpha", "obstacle-cost weight alpha", unset=True)
    add_option(lo, ImperativeLossConfig, "beta", "--loss-beta", "goal weight beta", unset=True)
    add_option(lo, ImperativeLossConfig, "gamma", "--loss-gamma", "motion weight gamma", unset=True)
    add_option(lo, ImperativeLossConfig, "fear_weight", "--fear-weight", "fear BCE weight lambda", unset=True)
    add_option(lo, TrainConfig, "optimum_weight", "--optimum-weight",
               "beyond the paper: weight of a Huber term pulling the keypoints to the loss's own per-sample "
               "optimum, computed once before training (0: off, the paper's label-free loss)")
    add_option(lo, TrainConfig, "hard_fraction", "--hard-fraction",
               "beyond the paper: fraction of each batch, the plans with the highest obstacle cost, whose "
               "obstacle cost is added again (a CVaR term; 0: off)")
    add_option(lo, TrainConfig, "hard_weight", "--hard-weight", "weight of that term relative to alpha")
    add_option(lo, TrainConfig, "candidate_choice", "--candidate-choice",
               "with --head-hypotheses: how the score learns its pick: cross_entropy (the cheapest as a class) "
               "or regret (the expected extra loss of its pick)", choices=CANDIDATE_CHOICES)
    add_option(lo, TrainConfig, "candidate_spread", "--candidate-spread",
               "with --head-hypotheses: weight of every candidate's own loss beside the cheapest's")
    add_option(lo, TrainConfig, "mirror_probability", "--mirror-augment",
               "beyond the paper: probability that a training sample is shown flipped left-right with its goal "
               "mirrored, its plan mirrored back before the loss (grounding: its box mirrored, 'left' and "
               "'right' swapped in its query) (0: off)", metavar="P")
    d = p.add_argument_group("data")
    d.add_argument("--image-size", nargs=2, type=int, metavar=("H", "W"), default=None,
                   help="resize images to H W (default: the stored size)")
    from dearllava.data.config import DatasetConfig

    # Left out (None): DatasetConfig's default for the planners; --planner grounding refuses them when given.
    add_option(d, DatasetConfig, "max_episode", "--max-episode", "furthest goal in frames", unset=True)
    add_option(d, DatasetConfig, "goal_step", "--goal-step", "frames between goals", unset=True)
    add_option(d, DatasetConfig, "max_depth", "--max-depth", "depth beyond this (m) becomes 0", unset=True)
    add_option(d, DatasetConfig, "val_fraction", "--val-fraction", "validation share of images", unset=True)
    d.add_argument("--modality", choices=("depth", "rgb", "both"), default=None,
                   help="images the dataset loads and the planner sees: depth (default), rgb (vlm only: the "
                        "RGB ablation; iplanner refuses it) or both (loads RGB too; both planners still plan "
                        "from depth). Not used by --planner grounding (RGB samples)")
    from dearllava.data.goals import GOAL_SOURCES

    # Left out (None): DatasetConfig's default, or with --resume the run's saved value (goal_options).
    add_option(d, DatasetConfig, "goal_source", "--goal-source",
               "training goals: odometry (iPlanner: later poses of the path), freespace (drawn from the cost "
               "map's free space around each frame: far, sideways, behind) or mixed (each pair takes its "
               "free-space goal with probability --freespace-fraction). --resume keeps the run's saved choice",
               choices=GOAL_SOURCES, unset=True)
    add_option(d, DatasetConfig, "freespace_fraction", "--freespace-fraction",
               "mixed: probability that a pair gets a free-space goal", unset=True)
    add_option(d, DatasetConfig, "goal_min_distance", "--goal-min-distance",
               "free-space goals: nearest planar distance from the robot, m", unset=True)
    add_option(d, DatasetConfig, "goal_max_distance", "--goal-max-distance",
               "free-space goals: furthest planar distance from the robot, m", unset=True)
    _add_selection_arguments(p)
    for name, adder in PLANNER_ARGUMENTS.items():
        if isinstance(adder, str):
            module_name, _, func = adder.partition(":")
            try:
                adder = getattr(importlib.import_module(module_name), func)
            except ModuleNotFoundError as exc:
                if module_name.startswith(exc.name or "\0"):
                    continue  # that planner's package is not written yet
                raise
        adder(p.add_argument_group(f"{name} planner"))
    p.set_defaults(func=run)


GOAL_ARGUMENTS = ("goal_source", "freespace_fraction", "goal_min_distance", "goal_max_distance")
"""Goal-sampling options of ``dearllava train`` (``--goal-source`` ...), named as their DatasetConfig fields."""


def goal_options(args: argparse.Namespace) -> dict:
    """DatasetConfig goal-sampling fields for this run.

    A fresh run takes the options given (DatasetConfig defaults for the rest). With ``--resume``
    and a checkpoint in ``OUT/last`` that saved its ``data_config.json``, every goal field comes
    from it, so the resumed run trains on the same goals; an option given on the command line that
    differs from the saved value is a ConfigError. A checkpoint without that file (an older run)
    was trained on odometry goals, and is resumed as such unless options say otherwise.
    """
    from dearllava.data.config import GOAL_CONFIG_FIELDS
    from dearllava.errors import ConfigError
    from dearllava.train.checkpoint import read_data_config

    given = {k: getattr(args, k) for k in GOAL_ARGUMENTS if getattr(args, k, None) is not None}
    saved = read_data_config(Path(args.out) / "last") if getattr(args, "resume", False) else None
    if not saved:
        return given
    restored = {k: saved[k] for k in GOAL_CONFIG_FIELDS if k in saved}
    for k, v in given.items():
        if k in restored and restored[k] != v:
            flag = "--" + k.replace("_", "-")
            raise ConfigError(
                f"--resume: {args.out}/last was trained with {k}={restored[k]!r}; {flag} {v!r} differs "
                "(omit it to keep the run's value, or train into a new --out)"
            )
    return given | restored


# ---- closed-loop model selection (--select-*) -------------------------------------------------------
def _add_selection_arguments(p) -> None:
    s = p.add_argument_group(
        "closed-loop model selection",
        "Off by default (best/ = lowest validation loss). With --select-suite, the planner drives that suite "
        "after every --select-every epochs and after the last one; best/ is the epoch with the highest mean "
        "SPL (ties: lower validation loss), select_* columns go to metrics.csv, the criterion to "
        "best/selection.json. Point robot, run in the main process.",
    )
    s.add_argument("--select-suite", default=None, metavar="SUITE",
                   help="suite name or scenario file to select on; 'val' = 4 unseen worlds (indoor/forest seeds "
                        "950-951) x 6 episodes, disjoint from training and the paper/realworld suites; 'val-large' = "
                        "8 such worlds (950-953) x 12 episodes, to choose between close epochs")
    s.add_argument("--select-every", type=int, default=1, metavar="N", help="score every N epochs (1)")
    s.add_argument("--select-episodes", type=int, default=None, metavar="N",
                   help="only the first N episodes of each scenario (default: all)")
    s.add_argument("--select-image-scale", type=float, default=None, metavar="S",
                   help="render at S x 640x360 (default: the training images' width / 640)")


def _build_selector(args, train_set):
    """The :class:`~dearllava.eval.selection.ClosedLoopSelector` for ``--select-*``, or None."""
    if args.select_suite is None:
        return None
    from dearllava.errors import ConfigError
    from dearllava.eval.selection import ClosedLoopSelector, SelectionConfig

    if args.select_every < 1:
        raise ConfigError(f"--select-every must be >= 1, got {args.select_every}")
    scale = args.select_image_scale
    if scale is None:
        from dearllava.geometry.camera import IPLANNER_SIM_CAMERA

        scale = train_set.envs[0].camera.width / IPLANNER_SIM_CAMERA.width
    return ClosedLoopSelector(SelectionConfig(suite=args.select_suite, episodes=args.select_episodes,
                                              image_scale=scale))
# ---- end of closed-loop model selection -------------------------------------------------------------


LOSS_OPTIONS = {"loss_alpha": "alpha", "loss_beta": "beta", "loss_gamma": "gamma", "fear_weight": "fear_weight"}


def _loss_config(args):
    """The run's :class:`ImperativeLossConfig`: the options given, else the saved run's (``--resume``),
    else the paper's. A resumed run refuses weights that differ from the ones it was trained with."""
    from dataclasses import asdict

    from dearllava.errors import ConfigError
    from dearllava.losses import ImperativeLossConfig
    from dearllava.train.checkpoint import read_loss_config

    saved = read_loss_config(args.out / "last") if args.resume else None
    given = {field: getattr(args, opt) for opt, field in LOSS_OPTIONS.items() if getattr(args, opt) is not None}
    if saved is not None:
        clash = {k: (v, saved[k]) for k, v in given.items() if k in saved and float(saved[k]) != float(v)}
        if clash:
            raise ConfigError(f"--resume: loss weights differ from the run's ({clash}; given, saved)")
        return ImperativeLossConfig(**saved)
    cfg = ImperativeLossConfig(**given)
    for name in ("alpha", "beta", "gamma", "fear_weight"):
        if not getattr(cfg, name) >= 0:
            raise ConfigError(f"loss weight {name} must be >= 0, got {getattr(cfg, name)}")
    return cfg if given else ImperativeLossConfig(**asdict(cfg))


def _optimum_weight(args) -> float:
    """``--optimum-weight``; a resumed run refuses a weight other than the one it was trained with."""
    from dearllava.errors import ConfigError
    from dearllava.train.checkpoint import find_checkpoint

    ckpt = find_checkpoint(args.out / "last") if args.resume else None
    saved_file = ckpt / "train_config.json" if ckpt is not None else None
    if saved_file is not None and saved_file.is_file():
        saved = float(json.loads(saved_file.read_text(encoding="utf-8")).get("optimum_weight", 0.0))
        if saved != float(args.optimum_weight):
            raise ConfigError(f"--resume: --optimum-weight {args.optimum_weight} differs from the run's {saved}")
    return float(args.optimum_weight)


def run(args: argparse.Namespace) -> int:
    if args.planner == "grounding":
        from dearllava.cli.grounding import run_train

        if args.select_suite is not None:
            from dearllava.errors import ConfigError

            raise ConfigError("--select-suite drives trajectory planners; it does not apply to --planner grounding")

        return run_train(args)
    from accelerate.utils import set_seed

    from dearllava.cli.grounding import check_planner_train_options

    check_planner_train_options(args)
    from dearllava.cli.options import source_default
    from dearllava.data.dataset import DatasetConfig, PlannerDataset

    for key in DATA_OPTIONS:
        if getattr(args, key, None) is None:
            setattr(args, key, source_default(DatasetConfig, key))
    from dearllava.train.config import TrainConfig
    from dearllava.train.factory import build_planner_model, check_planner_modality
    from dearllava.train.trainer import Trainer

    check_planner_modality(args.planner, args.modality)  # iplanner --modality rgb: before any data is read
    if args.init_from is not None and args.resume:
        from dearllava.errors import ConfigError

        raise ConfigError(f"--resume continues {args.out}/last; --init-from starts a new run from a checkpoint: "
                          "give one")
    set_seed(args.seed)
    data_cfg = DatasetConfig(
        max_episode=args.max_episode,
        goal_step=args.goal_step,
        max_depth=args.max_depth,
        val_fraction=args.val_fraction,
        seed=args.seed,
        image_size=tuple(args.image_size) if args.image_size else None,
        modality=args.modality or DEFAULT_MODALITY.get(args.planner, "depth"),
        **goal_options(args),
    )
    train_set = PlannerDataset(args.data, "train", data_cfg)
    val_set = PlannerDataset(args.data, "val", data_cfg)
    train_cfg = TrainConfig(
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        weight_decay=args.weight_decay,
        patience=args.patience,
        lr_schedule=args.lr_schedule,
        min_lr=args.min_lr,
        max_steps_per_epoch=args.max_steps,
        max_val_steps=args.max_val_steps,
        grad_accum_steps=args.grad_accum,
        num_workers=args.num_workers,
        mixed_precision=args.mixed_precision,
        seed=args.seed,
        cpu=args.cpu,
        resume=args.resume,
        progress=not args.no_progress,
        keep_epochs=args.keep_epochs,
        optimum_weight=_optimum_weight(args),
        hard_fraction=args.hard_fraction,
        hard_weight=args.hard_weight,
        candidate_choice=args.candidate_choice,
        candidate_spread=args.candidate_spread,
        mirror_probability=args.mirror_augment,
        max_seconds=None if args.max_minutes is None else 60.0 * args.max_minutes,
    )
    loss_cfg = _loss_config(args)
    if args.optimum_weight > 0:
        from dearllava.train.optimum_targets import TARGETS_FILE, WithOptimumTargets, optimum_targets

        train_set = WithOptimumTargets(train_set, optimum_targets(
            train_set, loss_cfg, cache=args.out / TARGETS_FILE, progress=not args.no_progress))
    selector = _build_selector(args, train_set)  # closed-loop model selection (--select-*)
    model = build_planner_model(args.planner, vars(args), train_set)
    if args.init_from is not None:
        _init_planner_weights(model, args)
    trainer = Trainer(model, train_set, val_set, args.out, train_cfg, loss_config=loss_cfg, selector=selector,
                      select_every=args.select_every)
    if trainer.is_main:
        print(
            f"training {args.planner} on {len(train_set)} pairs ({train_set.num_images} images), "
            f"validating on {len(val_set)}; {trainer.accelerator.num_processes} process(es) on {trainer.accelerator.device}"
        )
        if data_cfg.goal_source != "odometry":
            from dearllava.data.goals import format_goal_statistics

            print(f"goals ({data_cfg.goal_source}): {format_goal_statistics(train_set.goal_statistics())}")
    if trainer.is_main and selector is not None:
        selector.prepare()
        print(f"model selection: mean SPL on {args.select_suite!r} ({selector.num_episodes} episodes, "
              f"image scale {selector.config.image_scale:.3g}) every {args.select_every} epoch(s)")
    result = trainer.fit()
    if trainer.is_main:
        print(
            f"done: {result.epochs_done} epochs, best val loss {result.best_val_loss:.4f}, "
            f"{result.samples_per_s:.1f} samples/s{' (early stop)' if result.stopped_early else ''}; "
            f"checkpoints {result.last_dir} and {result.best_dir}"
        )
        if result.best_score is not None:
            print(f"best/ = epoch {result.best_epoch}, selection score (mean SPL) {result.best_score:.4f}")
    return 0


def _init_planner_weights(model, args) -> None:
    """``--init-from CKPT`` for a trajectory planner: the new run starts from that checkpoint's weights
    (its optimizer, schedule and epoch count start afresh; ``--resume`` continues a run instead). The
    checkpoint must have this run's architecture (the same model flags): any other is a ``CheckpointError``."""
    from dearllava.errors import CheckpointError
    from dearllava.train.checkpoint import find_checkpoint

    ckpt = find_checkpoint(args.init_from)
    if ckpt is None:
        raise CheckpointError(f"--init-from {args.init_from}: no checkpoint there (no config.json)")
    try:
        grown = model.load_weights(ckpt) or []
    except (RuntimeError, KeyError, ValueError) as exc:  # torch's strict load: another architecture
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"--init-from {ckpt}: its weights do not fit this model (same --planner and model "
                              f"flags as the run that saved it?): {first}") from exc
    print(f"initialised {args.planner} from {ckpt}"
          + (f"; {len(grown)} LoRA module(s) it did not have start at zero (it drives as it did)" if grown else ""))

