"""Grounding-adapter training on the shared trainer: :class:`GroundingTask` plugs the answer-token
loss into :class:`~dearllava.train.trainer.Trainer`, so resume, early stopping, the learning-rate
schedules, gradient accumulation, mixed precision, DataLoader workers, cut validation, the time
box, ``metrics.csv`` / TensorBoard and multi-process training work as for the planners.

* Loss: cross-entropy on the answer tokens (``train_answer`` / ``val_answer`` in ``metrics.csv``;
  optional soft coordinate targets, ``coord_sigma``), plus, in training steps only, the pointer
  probe's loss times ``pointer_weight`` (``train_pointer``; :mod:`dearllava.models.grounding.pointer`).
  The validation score (``best/``, plateau schedule, early stopping) is the held-out answer-token loss.
* Parameters: the ``grounding`` adapter's own (LoRA, per-adapter copies, position code) and the
  probe; the vision / projector ones at ``lr * vision_lr_scale``.
* Curriculum: the first ``curriculum_epochs`` epochs train on level-1 queries only.
* Checkpoints: ``best/`` and ``last/`` in the grounding checkpoint layout
  (:mod:`dearllava.models.grounding.checkpoint`: ``config.json`` with ``"epoch"`` (1-based) and
  ``"history"``, ``adapter_config.json``, ``adapter_model.safetensors``, ``position_code.safetensors``),
  loadable by ``GroundingAdapter.from_pretrained`` and ``dearllava grounding eval``; the trainer adds
  ``train_config.json`` and, in ``last/``, ``trainer_state.pt`` and the probe
  (``pointer_probe.safetensors``, training only: the shipped adapter has no probe).

Entry points: :func:`train_grounding` (a backbone with a ``grounding`` adapter + datasets) and
:func:`train_from_folders` (sample folders -> run folder with held-out metrics; what
``dearllava train --planner grounding`` calls).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import torch
from torch import nn

from dearllava.errors import ConfigError
from dearllava.models.grounding.adapter import GROUNDING_ADAPTER
from dearllava.models.grounding.prompt_order import DEFAULT_PROMPT_ORDER
from dearllava.train.config import TrainConfig
from dearllava.train.task import CheckpointRecord, StepContext, TaskTerms, TrainTask, finite_or_none

log = logging.getLogger(__name__)

PROBE_FILE = "pointer_probe.safetensors"
"""The pointer probe's weights in ``last/`` (resume only; never part of the adapter)."""

GROUNDING_LR_SCHEDULES = (None, "plateau", "cosine", "constant")


@dataclass
class GroundingTrainConfig:
    """Grounding training options.

    The shared ones become :class:`TrainConfig` fields (:meth:`trainer_config`); the grounding-only
    ones (``coord_sigma``, ``vision_lr_scale``, ``curriculum_epochs``, ``pointer_*``) configure
    :class:`GroundingTask`.

    Attributes:
        epochs: passes over the training set (20) -> ``TrainConfig.epochs``. batch_size: 8.
        lr: AdamW learning rate. The paper uses 1e-5..1e-4 on the pretrained 7B model; the random tiny
            backbone needs more (the shipped adapter uses 1e-3). Default 1e-4.
        weight_decay: 0.001 (paper). patience: early-stopping epochs without val improvement (4, paper)
            -> ``TrainConfig.early_stop_patience``.
        max_steps: stop after this many optimizer steps in total (None = no limit). seed: data order
            seed (0; the caller seeds the adapter's initialisation).
        grad_clip: gradient-norm clip (1.0).
        coord_sigma: std (in coordinate steps of 0.01) of the soft coordinate targets; 0 = one-hot
            cross-entropy (0). vision_lr_scale: lr factor of the vision/projector parameters (1).
        curriculum_epochs: epochs on level-1 queries only before all levels (0).
        max_seconds: wall-clock box of training, seconds; the epoch in progress ends, is validated and
            saved (None = no limit).
        log_every: steps between TensorBoard step logs (50).
        lr_patience: epochs without val improvement before the lr is multiplied by ``lr_factor``
            (ReduceLROnPlateau: ``TrainConfig.patience`` of the ``plateau`` schedule; None = constant lr).
        lr_factor: 0.3. min_lr: floor of the decayed lr (1e-6).
        lr_schedule: None (plateau with ``lr_patience``, constant without), ``"plateau"`` (needs
            ``lr_patience``), ``"cosine"`` or ``"constant"`` (both without ``lr_patience``).
        pointer_weight: weight of the auxiliary pointer-probe loss (0 = answer tokens only, the
            paper's recipe). pointer_pos_weight: BCE weight of in-box tokens (5).
            pointer_layer: language-model layer the probe reads (None = the middle one).
        mirror_probability: share of training samples shown mirrored left-right, with "left" / "right"
            swapped in the query and the box mirrored (0 = off, the paper's recipe; beyond the paper,
            :mod:`dearllava.train.grounding_augment`). Validation is never augmented.
        max_shift_px: training samples are also moved a random ``-N..N`` pixels sideways, the box with them
            (0 = off; a shift that would cut a quarter of the box is not made).
    """

    epochs: int = 20
    batch_size: int = 8
    lr: float = 1e-4
    weight_decay: float = 0.001
    patience: int = 4
    max_steps: int | None = None
    seed: int = 0
    grad_clip: float = 1.0
    coord_sigma: float = 0.0
    vision_lr_scale: float = 1.0
    curriculum_epochs: int = 0
    max_seconds: float | None = None
    log_every: int = 50
    lr_patience: int | None = None
    lr_factor: float = 0.3
    min_lr: float = 1e-6
    lr_schedule: str | None = None
    pointer_weight: float = 0.0
    pointer_pos_weight: float = 5.0
    pointer_layer: int | None = None
    mirror_probability: float = 0.0
    max_shift_px: int = 0

    def __post_init__(self) -> None:
        from dearllava.train.grounding_augment import check_augmentation

        check_augmentation(self.mirror_probability, self.max_shift_px)
        if self.epochs < 1 or self.batch_size < 1 or not (self.lr > 0) or self.patience < 1:
            raise ConfigError(f"invalid GroundingTrainConfig: {self}")
        if self.coord_sigma < 0 or not (self.vision_lr_scale > 0) or self.curriculum_epochs < 0 or self.pointer_weight < 0:
            raise ConfigError(f"invalid GroundingTrainConfig: {self}")
        if self.lr_schedule not in GROUNDING_LR_SCHEDULES:
            raise ConfigError(f"lr_schedule must be one of {GROUNDING_LR_SCHEDULES}, got {self.lr_schedule!r}")
        if self.lr_schedule == "plateau" and self.lr_patience is None:
            raise ConfigError("the plateau schedule needs lr_patience")
        if self.lr_schedule in ("cosine", "constant") and self.lr_patience is not None:
            raise ConfigError(f"lr_patience applies to the plateau schedule, not {self.lr_schedule!r}")

    SHARED = ("epochs", "batch_size", "lr", "weight_decay", "seed", "grad_clip", "min_lr", "lr_factor",
              "max_seconds", "max_steps", "log_every")
    """Fields that are the :class:`TrainConfig` field of the same name."""

    def trainer_config(self, **options) -> TrainConfig:
        """The :class:`TrainConfig` of these options plus further trainer ``options`` (``grad_accum_steps``,
        ``mixed_precision``, ``num_workers`` (default 0), ``max_val_steps``, ``max_steps_per_epoch``,
        ``resume``, ``cpu``, ``progress`` (default False) ...).

        Raises:
            ConfigError: an option this config already sets (give it here instead), or one that is
                not a TrainConfig field.
        """
        mapped = {k: getattr(self, k) for k in self.SHARED}
        schedule = self.lr_schedule or ("plateau" if self.lr_patience is not None else "constant")
        mapped |= {"early_stop_patience": self.patience, "lr_schedule": schedule}
        if schedule == "plateau":
            mapped["patience"] = self.lr_patience
        clash = sorted(set(options) & (set(mapped) | {"patience"}))
        if clash:
            raise ConfigError(f"{clash} are GroundingTrainConfig options; set them there")
        unknown = sorted(set(options) - set(TrainConfig.__dataclass_fields__))
        if unknown:
            raise ConfigError(f"unknown trainer options {unknown}")
        return TrainConfig(**({"num_workers": 0, "progress": False} | mapped | dict(options)))


#: The tiny-scale aids of grounding training (docs/grounding.md), by what they configure: adapter
#: options (:class:`~dearllava.models.grounding.adapter.GroundingAdapterConfig`) and training options
#: (:class:`GroundingTrainConfig`).
TINY_SCALE_OPTIONS = ("vision_lora", "position_code", "coord_sigma", "vision_lr_scale", "curriculum_epochs",
                      "lr_patience", "pointer_weight")

#: Their values on the built-in tiny backbones (what the shipped adapters were trained with).
TINY_SCALE_ON = {"vision_lora": True, "position_code": True, "coord_sigma": 2.0, "lr_patience": 1,
                 "pointer_weight": 1.0}


def tiny_scale_defaults(tiny: bool) -> dict:
    """Defaults of :data:`TINY_SCALE_OPTIONS`: :data:`TINY_SCALE_ON` on a tiny backbone (``tiny``: e.g.
    :func:`dearllava.models.vlm.backbone.is_tiny_backbone`), else the paper's recipe: LoRA on the
    language model only (no vision LoRA, no position code) and :class:`GroundingTrainConfig`'s own
    defaults (one-hot answers, constant lr, no pointer probe)."""
    train_defaults = {f.name: f.default for f in dataclasses.fields(GroundingTrainConfig)}
    neutral = {"vision_lora": False, "position_code": False}
    neutral.update({k: train_defaults[k] for k in TINY_SCALE_OPTIONS if k not in neutral})
    return {**neutral, **TINY_SCALE_ON} if tiny else neutral


@dataclass
class GroundingHistory:
    """Per-epoch mean answer-token losses (train, held-out), the pointer probe's train loss (when
    used), the optimizer step count, the best epoch (1-based; 0 = none), the training seconds
    (sum of the epochs' times, resumes included) and why training stopped (``TrainResult.stop_reason``;
    empty while it runs)."""

    train_loss: list[float] = field(default_factory=list)
    val_loss: list[float] = field(default_factory=list)
    pointer_loss: list[float] = field(default_factory=list)
    steps: int = 0
    best_epoch: int = 0
    seconds: float = 0.0
    stop_reason: str = ""

    @classmethod
    def from_rows(cls, rows: Sequence[Mapping], steps: int, best_epoch: int, stop_reason: str = "") -> GroundingHistory:
        """From the trainer's epoch rows (``metrics.csv`` columns)."""

        def column(key):
            vals = [finite_or_none(float(r[key])) for r in rows if key in r]
            return vals if any(v is not None for v in vals) else []

        return cls(column("train_answer"), column("val_answer"), column("train_pointer"), int(steps),
                   int(best_epoch), float(sum(float(r.get("epoch_time_s", 0.0)) for r in rows)), stop_reason)

    def to_dict(self) -> dict:
        return asdict(self)


class GroundingCollate:
    """DataLoader collate: grounding items (``{rgb, query, box, ...}``) -> the encoded batch
    (:func:`~dearllava.models.grounding.prompt.encode_training_batch`: processor inputs + ``labels``)
    plus ``boxes`` ``[B, 4]`` (normalised; zeros for negatives) and ``has_box`` ``[B]``.
    ``prompt_order``: the adapter's (``GroundingAdapterConfig.prompt_order``)."""

    def __init__(self, processor, prompt_order: str = DEFAULT_PROMPT_ORDER):
        self.processor = processor
        self.prompt_order = prompt_order

    def __call__(self, items: Sequence[Mapping]) -> dict[str, torch.Tensor]:
        from dearllava.models.grounding.prompt import encode_training_batch

        boxes = [it["box"] for it in items]
        enc = encode_training_batch(self.processor, [it["rgb"] for it in items], [it["query"] for it in items], boxes,
                                    self.prompt_order)
        enc["boxes"] = torch.tensor([list(b) if b is not None else [0.0] * 4 for b in boxes], dtype=torch.float32)
        enc["has_box"] = torch.tensor([b is not None for b in boxes])
        return enc


class GroundingTrainModel(nn.Module):
    """What the trainer trains: the backbone with its active ``adapter`` and, with
    ``config.pointer_weight > 0``, the training-only :class:`PointerProbe`.

    ``forward(batch) -> {"answer": loss, "pointer": loss}`` (the pointer loss only in training mode
    with a probe): losses are computed inside ``forward``, so that under DDP every trained parameter,
    the probe's included, is used by the wrapped module's forward pass.
    """

    def __init__(self, backbone, config: GroundingTrainConfig, adapter: str = GROUNDING_ADAPTER):
        super().__init__()
        from dearllava.models.grounding.train import coordinate_token_ids, trainable_parameters

        backbone.use(adapter)
        self.backbone = backbone
        self.adapter = adapter
        self.coord_sigma = float(config.coord_sigma)
        trainable_parameters(backbone.model, adapter)  # only this adapter's parameters get gradients
        self.coord_ids = coordinate_token_ids(backbone.processor.tokenizer) if config.coord_sigma > 0 else None
        if config.coord_sigma > 0 and self.coord_ids is None:
            log.warning("coordinate values are not single tokens here: coord_sigma ignored (plain cross-entropy)")
        self.probe = None
        self.pointer_weight = float(config.pointer_weight)
        if config.pointer_weight > 0:
            from dearllava.models.grounding.pointer import PointerProbe, pointer_layer

            ref = next(p for p in backbone.model.parameters() if p.requires_grad)
            self.probe = PointerProbe(backbone.model.config.text_config.hidden_size).to(device=ref.device,
                                                                                       dtype=ref.dtype)
            self.pointer_layer = pointer_layer(backbone.model.config, config.pointer_layer)
            self.pointer_pos_weight = float(config.pointer_pos_weight)

    def forward(self, batch: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        from dearllava.models.grounding.train import encoded_batch_loss

        enc = {k: v for k, v in batch.items() if k not in ("labels", "boxes", "has_box")}
        boxes = [b.tolist() if h else None for b, h in zip(batch["boxes"], batch["has_box"])]
        pointer = None
        if self.probe is not None and self.training:
            pointer = (self.probe, self.pointer_layer, self.pointer_pos_weight)
        out = encoded_batch_loss(self.backbone.model, enc, batch["labels"], boxes, self.coord_ids, self.coord_sigma,
                                 pointer)
        if pointer is None:
            return {"answer": out}
        return {"answer": out[0], "pointer": out[1]}


class GroundingTask(TrainTask):
    """The grounding adapter's :class:`TrainTask` (see module doc) for a :class:`GroundingTrainModel`.

    Args:
        config: :class:`GroundingTrainConfig` (its grounding-only options are used here).
        processor: the backbone's processor (batches are encoded in the DataLoader's collate).
        info: more ``config.json`` keys of every checkpoint folder (adapter options, data folders ...).
        prompt_order: where the prompt puts the query (``GroundingAdapterConfig.prompt_order``).
    """

    score_term = "answer"

    def __init__(self, config: GroundingTrainConfig, processor, info: Mapping[str, Any] | None = None,
                 prompt_order: str = DEFAULT_PROMPT_ORDER):
        self.config = config
        self.collate_fn = GroundingCollate(processor, prompt_order)
        self.term_names = ["answer"] + (["pointer"] if config.pointer_weight > 0 else [])
        self.info = dict(info or {})
        self._levels: list[int] | None = None

    def check_model(self, model: nn.Module) -> None:
        if not isinstance(model, GroundingTrainModel):
            raise ConfigError(f"GroundingTask trains a GroundingTrainModel, got {type(model).__name__}")

    def setup(self, train_set, val_set, device) -> None:
        if self.config.curriculum_epochs:
            items = getattr(train_set, "items", None)  # GroundingDataset: levels without decoding images
            if isinstance(items, list) and all(hasattr(s, "level") for _, s in items):
                self._levels = [int(s.level) for _, s in items]
            else:
                self._levels = [int(train_set[i].get("level", 1)) for i in range(len(train_set))]

    def param_groups(self, model: GroundingTrainModel, lr: float) -> list:
        from dearllava.models.grounding.train import parameter_groups, trainable_parameters

        bb_model = model.backbone.model
        groups = parameter_groups(bb_model, trainable_parameters(bb_model, model.adapter), lr,
                                  self.config.vision_lr_scale)
        if model.probe is not None:
            groups.append({"params": list(model.probe.parameters()), "lr": lr})
        return groups

    def epoch_items(self, train_set, epoch: int) -> Sequence[int] | None:
        if self._levels is None or epoch > self.config.curriculum_epochs:
            return None
        return [i for i, level in enumerate(self._levels) if level == 1]

    def batch_size(self, batch) -> int:
        return int(batch["input_ids"].shape[0])

    def loss(self, model: nn.Module, batch, ctx: StepContext) -> TaskTerms:
        with ctx.autocast():
            out = model(batch)
        answer = out["answer"].float()
        if "pointer" in out:
            pointer = out["pointer"].float()
            return TaskTerms(answer + self.config.pointer_weight * pointer, answer=answer, pointer=pointer)
        return TaskTerms(answer, answer=answer)

    def save(self, model: GroundingTrainModel, directory: Path, record: CheckpointRecord) -> None:
        from dearllava.models.grounding.checkpoint import save_grounding_checkpoint

        history = GroundingHistory.from_rows(record.history, record.optimizer_steps, record.best_epoch)
        info = {**self.info, "train": asdict(self.config), "epoch": record.epoch, "history": history.to_dict()}
        save_grounding_checkpoint(model.backbone, directory, info, model.adapter)
        if record.resumable and model.probe is not None:
            from safetensors.torch import save_file

            save_file({k: v.detach().cpu().contiguous() for k, v in model.probe.state_dict().items()},
                      str(directory / PROBE_FILE))

    def load(self, model: GroundingTrainModel, directory: Path) -> None:
        from dearllava.models.grounding.checkpoint import load_grounding_weights

        load_grounding_weights(model.backbone, directory, model.adapter)
        if model.probe is not None and (Path(directory) / PROBE_FILE).is_file():
            from dearllava.safeio import load_safetensors

            ref = next(model.probe.parameters())
            model.probe.load_state_dict(load_safetensors(Path(directory) / PROBE_FILE, device=str(ref.device),
                                                         what="pointer probe"))

    def describe(self) -> dict[str, Any]:
        return {"name": "grounding", **asdict(self.config)}


def train_grounding(backbone, train_set, val_set=None, config: GroundingTrainConfig | None = None,
                    out_dir=None, adapter: str = GROUNDING_ADAPTER, trainer_options: Mapping[str, Any] | None = None,
                    info: Mapping[str, Any] | None = None, prompt_order: str = DEFAULT_PROMPT_ORDER) -> GroundingHistory:
    """Train ``adapter`` of the VLMBackbone on ``train_set`` (a GroundingDataset-like sequence of
    ``{rgb, query, box, level}`` items) with the shared trainer.

    Args:
        backbone: a VLMBackbone that has ``adapter`` (e.g. :func:`~dearllava.models.grounding.adapter.add_grounding_adapter`).
        val_set: held-out items (None: the training loss selects ``best/``).
        config: :class:`GroundingTrainConfig` (defaults when None).
        out_dir: run folder (``best/``, ``last/``, ``metrics.csv``, ``tb/``); None: a temporary folder,
            removed afterwards.
        trainer_options: further :class:`TrainConfig` fields (see :meth:`GroundingTrainConfig.trainer_config`).
        info: more ``config.json`` keys of the checkpoints.
        prompt_order: where the prompt puts the query (``GroundingAdapterConfig.prompt_order``; the
            caller records it in ``info["adapter"]``).

    Returns:
        :class:`GroundingHistory` (steps = optimizer steps). The backbone ends with the weights of
        ``best/`` (the best epoch), in eval mode.
    """
    from dearllava.train.trainer import Trainer

    config = config or GroundingTrainConfig()
    train_cfg = config.trainer_config(**dict(trainer_options or {}))
    tmp = tempfile.TemporaryDirectory(prefix="grounding-run-") if out_dir is None else None
    try:
        out = Path(tmp.name if tmp is not None else out_dir)
        model = GroundingTrainModel(backbone, config, adapter)
        task = GroundingTask(config, backbone.processor, info, prompt_order)
        if config.mirror_probability > 0 or config.max_shift_px > 0:
            from dearllava.train.grounding_augment import AugmentedGroundingDataset

            train_set = AugmentedGroundingDataset(train_set, config.mirror_probability, config.max_shift_px)
        trainer = Trainer(model, train_set, val_set, out, train_cfg, task=task)
        result = trainer.fit()
        model = trainer._unwrapped()
        if (out / "best" / "config.json").is_file():
            task.load(model, out / "best")  # the best epoch's weights, as best/ holds them
        backbone.model.eval()
        return GroundingHistory.from_rows(result.history, result.optimizer_steps, result.best_epoch,
                                          result.stop_reason)
    finally:
        if tmp is not None:
            tmp.cleanup()


def train_from_folders(train_dirs, val_dirs, out_dir, backbone: str = "tiny", adapter_config=None,
                       train_config: GroundingTrainConfig | None = None, eval_limit: int | None = None,
                       device: str = "cpu", init_from=None, trainer_options: Mapping[str, Any] | None = None,
                       prompt_order: str | None = None) -> dict:
    """Train a grounding adapter on sample folders, evaluate on ``val_dirs``, write the checkpoints.

    Args:
        train_dirs / val_dirs: grounding sample folders (``dearllava grounding collect``); ``val_dirs``
            may be empty (no held-out metrics; the training loss selects ``best/``).
        out_dir: run folder.
        backbone: backbone name or folder. adapter_config: :class:`GroundingAdapterConfig` of a new adapter.
        train_config: :class:`GroundingTrainConfig`.
        eval_limit: evaluate ``eval_limit`` evenly spaced held-out samples (None: all).
        device: ``"cpu"`` forces the CPU (``TrainConfig.cpu``); anything else lets accelerate choose
            (a GPU when there is one); ``trainer_options["cpu"]`` decides when given.
        init_from: a grounding checkpoint (or run folder) to start from instead of a fresh adapter; its
            own adapter configuration is used (``adapter_config``'s grid replaces its grid when set) and its
            backbone must be ``backbone``. Not with a resume.
        prompt_order: where the prompt puts the query (``GroundingAdapterConfig.prompt_order``), replacing
            that of ``adapter_config`` or of ``init_from``'s checkpoint; None keeps theirs. A resume keeps the
            run's own and refuses another.
        trainer_options: further :class:`TrainConfig` fields (``resume``, ``grad_accum_steps``,
            ``mixed_precision``, ``num_workers``, ``max_val_steps``, ``max_steps_per_epoch``, ``progress`` ...).
            With ``resume`` and a checkpoint in ``out_dir/last``, training continues from it (its saved
            adapter configuration is used).

    Writes into ``out_dir``: ``last/`` (after every epoch, with the trainer state) and ``best/`` (lowest
    held-out answer-token loss; after training it also holds ``metrics.json``: held-out accuracy at
    IoU >= 0.5, "not found" precision/recall, the history), ``metrics.json`` (same), ``metrics.csv``,
    ``tb/`` and ``predictions.jsonl`` (greedy answers of the evaluated held-out samples). Returns the
    metrics dict (also ``stop_reason`` and ``epochs``, the epochs done in total).
    """
    from accelerate import PartialState

    from dearllava.data.grounding import GroundingDataset
    from dearllava.models.grounding.adapter import (
        GroundingAdapterConfig,
        add_grounding_adapter,
        grounding_backbone,
    )
    from dearllava.models.grounding.checkpoint import load_grounding_checkpoint, read_grounding_config
    from dearllava.models.grounding.inference import Grounder
    from dearllava.models.grounding.pipeline import evaluate_grounder
    from dearllava.models.vlm.planner import set_anyres_grid
    from dearllava.train.checkpoint import find_checkpoint

    train_config = train_config or GroundingTrainConfig()
    adapter_config = adapter_config or GroundingAdapterConfig()
    options = dict(trainer_options or {})
    options.setdefault("cpu", device == "cpu")
    out = Path(out_dir)
    resume_from = find_checkpoint(out / "last") if options.get("resume") else None
    if resume_from is not None and init_from is not None:
        raise ConfigError(f"--resume continues {out}/last; --init-from starts a new run from a checkpoint: give one")
    train_config.trainer_config(**options)  # refuse bad options before loading anything
    torch.manual_seed(train_config.seed)
    train_set = GroundingDataset(train_dirs)
    val_set = GroundingDataset(val_dirs) if val_dirs else None
    state = PartialState(cpu=bool(options["cpu"]))
    bb = grounding_backbone(backbone, str(state.device))
    if init_from is not None:
        cfg = load_grounding_checkpoint(bb, init_from)
        given_grid = adapter_config.grid  # the grid is no weight: a new run may change it
        adapter_config = GroundingAdapterConfig.from_dict(cfg.get("adapter", {}))
        if given_grid is not None:
            adapter_config = replace(adapter_config, grid=given_grid)
        if prompt_order is not None:  # nor is the prompt order (the adapter then learns the new one)
            adapter_config = replace(adapter_config, prompt_order=prompt_order)
        log.info("grounding: continuing from %s (%s)", init_from, adapter_config)
    else:
        if resume_from is not None:  # the run's own adapter; the trainer loads its weights
            saved = read_grounding_config(resume_from)
            adapter_config = GroundingAdapterConfig.from_dict(saved.get("adapter", {}))
            if prompt_order is not None and prompt_order != adapter_config.prompt_order:
                raise ConfigError(f"{resume_from} was trained with prompt order {adapter_config.prompt_order!r}; "
                                  f"a resume cannot switch it to {prompt_order!r}")
            init_from = saved.get("init_from")
            log.info("grounding: resuming %s with its adapter options (%s)", resume_from, adapter_config)
        elif prompt_order is not None:
            adapter_config = replace(adapter_config, prompt_order=prompt_order)
        add_grounding_adapter(bb, adapter_config)
    if adapter_config.grid is not None:
        # Only the grounding adapter lives in this process: its grid is the backbone's for the run
        # (the collate, in the DataLoader's workers too, and the forward passes read it).
        set_anyres_grid(bb.model, bb.processor, *adapter_config.grid)
    info = {"adapter": adapter_config.to_dict(), "vocab_size": int(bb.model.get_input_embeddings().num_embeddings),
            "train_data": [str(d) for d in train_dirs], "val_data": [str(d) for d in (val_dirs or [])],
            "init_from": None if init_from is None else str(init_from)}
    t0 = time.perf_counter()
    hist = train_grounding(bb, train_set, val_set, train_config, out, trainer_options=options, info=info,
                           prompt_order=adapter_config.prompt_order)
    train_seconds = time.perf_counter() - t0
    metrics, records = (None, [])
    t1 = time.perf_counter()
    summary = {
        "train_samples": len(train_set),
        "val_samples": len(val_set) if val_set is not None else 0,
        "eval_samples": 0,
        "history": hist.to_dict(),
        "epochs": len(hist.train_loss),
        "stop_reason": hist.stop_reason,
        "train_seconds": train_seconds,
        "eval_seconds": 0.0,
        "heldout": None,
    }
    if not state.is_main_process:
        return summary
    if val_set is not None:
        metrics, records = evaluate_grounder(Grounder(bb, grid=adapter_config.grid, prompt_order=adapter_config.prompt_order),
                                             val_set, eval_limit)
    summary |= {"eval_samples": len(records), "eval_seconds": time.perf_counter() - t1,
                "heldout": metrics.to_dict() if metrics else None}
    for d in (out, out / "best"):
        if d.is_dir():
            (d / "metrics.json").write_text(json.dumps(summary, indent=2) + "\n")
    with (out / "predictions.jsonl").open("w") as fh:
        for r in records:
            fh.write(json.dumps(r) + "\n")
    return summary


