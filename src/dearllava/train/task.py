"""What a model brings to the shared :class:`~dearllava.train.trainer.Trainer`: a training task.

The trainer owns everything that is the same for every model (accelerate set-up, AdamW, the
learning-rate schedule, gradient accumulation, mixed precision, multi-process reduction,
validation, early stopping, ``best/`` + ``last/`` + ``trainer_state.pt``, ``metrics.csv`` and
TensorBoard, resume, time box). A :class:`TrainTask` says what differs:

* how a batch is made (``collate_fn``) and how many samples it holds (:meth:`TrainTask.batch_size`);
* the loss (:meth:`TrainTask.loss` -> :class:`TaskTerms`: ``objective`` is what the optimizer
  minimises, the named scalar terms of :attr:`TrainTask.term_names` are logged as
  ``train_<name>`` / ``val_<name>``);
* which term selects ``best/`` and drives the plateau schedule / early stopping
  (:attr:`TrainTask.score_term`, lower is better; its validation mean, or its training mean
  without validation data);
* the optimizer's parameter groups (:meth:`TrainTask.param_groups`);
* what a checkpoint folder holds (:meth:`TrainTask.save`) and how ``--resume`` loads one back
  into the model (:meth:`TrainTask.load`);
* optionally, the items of each training epoch (:meth:`TrainTask.epoch_items`: a curriculum).

:class:`PlanningTask` is the planners' task (PlannerNet, the VLM planner): the imperative loss
on the dataset's cost maps, the trainer's default. The grounding adapter's task is
:class:`dearllava.train.grounding.GroundingTask`.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from dearllava.errors import ConfigError
from dearllava.train.checkpoint import DATA_CONFIG_FILE, LOSS_CONFIG_FILE


class TaskTerms:
    """A loss result: ``objective`` (the scalar tensor minimised) plus named scalar terms.

    ``TaskTerms(objective, answer=..., pointer=...)``; a term a task does not compute in a split
    (e.g. a training-only term in validation) is simply absent and logged as NaN.
    """

    def __init__(self, objective: torch.Tensor, **terms):
        self.objective = objective
        for k, v in terms.items():
            setattr(self, k, v)


@dataclass
class StepContext:
    """What the trainer hands to :meth:`TrainTask.loss` besides the model and the batch.

    Attributes:
        training: True in training steps, False in validation.
        autocast: accelerate's mixed-precision context (``with ctx.autocast(): out = model(...)``);
            a task keeps numerically fragile parts (BCE, log-softmax of fp16 logits) outside it.
        device: the process's device.
    """

    training: bool
    autocast: Callable[[], AbstractContextManager]
    device: torch.device


@dataclass
class CheckpointRecord:
    """Progress written with a checkpoint folder (:meth:`TrainTask.save`).

    Attributes:
        epoch: epochs completed (1-based; the epoch the weights are from).
        global_step: training batches seen so far (all epochs, resumes included).
        optimizer_steps: optimizer updates so far (batches / gradient accumulation).
        best_epoch: the epoch ``best/`` holds (0: none yet).
        history: the ``metrics.csv`` rows of all epochs so far (dicts of numbers).
        resumable: True for ``last/`` (written with ``trainer_state.pt``).
    """

    epoch: int
    global_step: int
    optimizer_steps: int
    best_epoch: int
    history: list[dict]
    resumable: bool


class TrainTask:
    """Base class of a training task (see module doc). Subclasses set :attr:`term_names` and
    implement :meth:`loss`, :meth:`batch_size`, :meth:`save` and :meth:`load`.

    Attributes:
        term_names: names of the scalar loss terms logged per epoch (``train_<name>`` / ``val_<name>``).
        score_term: the term (one of ``term_names``) whose mean selects ``best/`` and drives the
            plateau schedule and early stopping; lower is better.
        collate_fn: DataLoader collate function (None: torch's default dict collation).
    """

    term_names: Sequence[str] = ()
    score_term: str = "total"
    collate_fn: Callable | None = None

    def setup(self, train_set, val_set, device: torch.device) -> None:
        """Called once by the trainer after the device is known (before any loss)."""

    def check_model(self, model: nn.Module) -> None:
        """Raise :class:`ConfigError` when ``model`` cannot be trained by this task."""

    def param_groups(self, model: nn.Module, lr: float) -> list:
        """Parameters for AdamW: a list of tensors, or of ``{"params": [...], "lr": ...}`` groups.
        Default: every parameter that requires grad, at ``lr``."""
        return [p for p in model.parameters() if p.requires_grad]

    def epoch_items(self, train_set, epoch: int) -> Sequence[int] | None:
        """Indices of the training items of 1-based ``epoch`` (a curriculum), or None for all."""
        return None

    def batch_size(self, batch) -> int:
        """Samples in ``batch`` (weights the epoch means)."""
        raise NotImplementedError

    def loss(self, model: nn.Module, batch, ctx: StepContext) -> TaskTerms:
        """Loss of ``batch`` with ``model`` (the accelerate-wrapped module: call it, not its parts)."""
        raise NotImplementedError

    def save(self, model: nn.Module, directory: Path, record: CheckpointRecord) -> None:
        """Write the (unwrapped) model into the new checkpoint folder ``directory``; it must
        contain a ``config.json`` (what :func:`~dearllava.train.checkpoint.find_checkpoint` looks for)."""
        raise NotImplementedError

    def load(self, model: nn.Module, directory: Path) -> None:
        """Load the weights of a folder written by :meth:`save` into the (unwrapped) ``model``."""
        raise NotImplementedError

    def describe(self) -> dict[str, Any]:
        """Task options recorded in ``train_config.json`` (``"task"``)."""
        return {"name": type(self).__name__}


BATCH_KEYS = ("depth", "rgb", "goal", "odom", "map_index")
"""Keys of a planner batch that reach ``model.forward``."""


def loss_term_names() -> list[str]:
    """Scalar fields of :class:`dearllava.losses.LossTerms` (everything but ``fear_labels``)."""
    from dearllava.losses import LossTerms

    return [f.name for f in dataclasses.fields(LossTerms) if f.name != "fear_labels"]


class PlanningTask(TrainTask):
    """The planners' task: the imperative loss (:func:`dearllava.losses.imperative_loss`) with the
    dataset's :class:`CostMapBank`, so one batch can mix samples of different environments
    (``batch["map_index"]``).

    Model contract: ``forward(batch) -> PlannerOutput``, ``save_checkpoint(dir)`` (config.json +
    weights) and ``load_weights(dir)``. Terms: the :class:`LossTerms` scalars (``total`` selects),
    plus ``optimum`` (``TrainConfig.optimum_weight > 0``) and ``hard`` (``hard_fraction > 0``). With
    ``mirror_probability > 0`` training samples are mirrored at that rate (:mod:`dearllava.train.augment`).
    Checkpoint folders also get ``loss_config.json`` and ``data_config.json`` (the training set's
    ``DatasetConfig``, when it has one).

    Args:
        loss_config: :class:`dearllava.losses.ImperativeLossConfig` (default: the paper's weights).
        optimum_weight / hard_fraction / hard_weight / candidate_* / mirror_probability: as in
            :class:`~dearllava.train.config.TrainConfig`.
    """

    score_term = "total"

    def __init__(self, loss_config=None, optimum_weight: float = 0.0, hard_fraction: float = 0.0,
                 hard_weight: float = 1.0, candidate_spread: float = 0.05, candidate_score_weight: float = 1.0,
                 candidate_choice: str = "cross_entropy", mirror_probability: float = 0.0):
        from dearllava.losses import ImperativeLossConfig

        self.loss_config = loss_config or ImperativeLossConfig()
        self.optimum_weight, self.hard_fraction, self.hard_weight = optimum_weight, hard_fraction, hard_weight
        self.candidate_spread, self.candidate_score_weight = candidate_spread, candidate_score_weight
        self.candidate_choice = candidate_choice
        self.mirror_probability = mirror_probability
        self.term_names = (loss_term_names() + (["optimum"] if optimum_weight > 0 else [])
                           + (["hard"] if hard_fraction > 0 else []))
        self.train_set = None
        self.banks: dict[bool, Any] = {}

    @classmethod
    def from_config(cls, config, loss_config=None) -> PlanningTask:
        """The task of a :class:`~dearllava.train.config.TrainConfig` (its optimum / hard options)."""
        return cls(loss_config, config.optimum_weight, config.hard_fraction, config.hard_weight,
                   config.candidate_spread, config.candidate_score_weight, config.candidate_choice,
                   config.mirror_probability)

    def check_model(self, model: nn.Module) -> None:
        for attr in ("save_checkpoint", "load_weights"):
            if not callable(getattr(model, attr, None)):
                raise ConfigError(f"{type(model).__name__} lacks {attr}(dir), required by the trainer")
        if int(getattr(getattr(model, "config", None), "head_hypotheses", 1)) > 1:
            self.term_names = list(self.term_names) + [n for n in ("best", "choice") if n not in self.term_names]

    def setup(self, train_set, val_set, device: torch.device) -> None:
        self.train_set = train_set
        self.banks = {True: train_set.bank(device)}
        if val_set is not None and len(val_set) > 0:
            self.banks[False] = val_set.bank(device)

    def batch_size(self, batch) -> int:
        return int(batch["goal"].shape[0])

    def loss(self, model: nn.Module, batch, ctx: StepContext):
        from dearllava.losses import imperative_loss
        from dearllava.train.augment import mirror_inputs, mirror_mask, unmirror_output

        model_batch = {k: batch[k] for k in BATCH_KEYS if k in batch}
        mirrored = mirror_mask(self.batch_size(batch), self.mirror_probability if ctx.training else 0.0)
        with ctx.autocast():
            out = unmirror_output(model(mirror_inputs(model_batch, mirrored)), mirrored)
        if out.candidate_trajectories is not None:
            return self._candidates_loss(out, batch, ctx)
        # The loss runs in float32 outside autocast (BCE is not autocast-safe in fp16).
        terms = imperative_loss(
            out.trajectory.float(),
            out.fear.float(),
            batch["goal"].float(),
            batch["odom"].float(),
            self.banks[ctx.training],
            batch["map_index"],
            self.loss_config,
            reduction="none",
        )
        return self._objective(terms, out.keypoints, batch)

    def _objective(self, terms, keypoints: torch.Tensor, batch, extra: torch.Tensor | float = 0.0):
        """Per-sample ``terms`` -> their means plus the optional terms, and ``objective`` (what is minimised):
        the imperative loss, distillation of ``keypoints [B, K, 3]``, worst-plan weighting and ``extra``."""
        from dearllava.losses.imperative import worst_mean

        hard = worst_mean(terms.obstacle, self.hard_fraction) if self.hard_fraction > 0 else None
        terms = terms.mean()
        if hard is not None:  # worst-plan weighting (TrainConfig.hard_fraction), training objective only
            terms.hard = hard
        if self.optimum_weight > 0:
            # Distillation variant (TrainConfig.optimum_weight): only items that carry targets (the
            # training set); the validation loss stays the imperative loss alone.
            terms.optimum = torch.zeros((), device=terms.total.device)
            target = batch.get("optimum_keypoints")
            if target is not None:
                terms.optimum = torch.nn.functional.smooth_l1_loss(
                    keypoints.float(), target.float().to(keypoints.device), reduction="none"
                ).sum((1, 2)).mean()
        # What is minimised; ``total`` (logged, validated, selected on) stays the imperative loss.
        terms.objective = (terms.total + self.optimum_weight * getattr(terms, "optimum", 0.0)
                           + self.loss_config.alpha * self.hard_weight * getattr(terms, "hard", 0.0) + extra)
        return terms

    def _candidates_loss(self, out, batch, ctx: StepContext):
        """A head with several candidate plans (``TrainConfig.candidate_spread``): every candidate is scored on
        the imperative loss; the cheapest of each sample is trained (and distilled), every candidate a little,
        and the score learns its pick (``candidate_choice``). The terms logged are the best-scored candidate's."""
        from dearllava.losses import LossTerms, imperative_loss

        logits = out.candidate_logits.float()
        B, H = logits.shape
        map_index = batch["map_index"]
        if torch.is_tensor(map_index) and map_index.dim() > 0:
            map_index = map_index.repeat_interleave(H, dim=0)
        every = imperative_loss(
            out.candidate_trajectories.flatten(0, 1).float(),
            out.fear.float().reshape(-1).repeat_interleave(H, dim=0),
            batch["goal"].float().repeat_interleave(H, dim=0),
            batch["odom"].float().repeat_interleave(H, dim=0),
            self.banks[ctx.training],
            map_index,
            self.loss_config,
            reduction="none",
        )
        cost = every.total.view(B, H)
        rows = torch.arange(B, device=cost.device)
        cheapest = cost.detach().argmin(dim=1)
        chosen = logits.detach().argmax(dim=1).to(cost.device)
        picked = LossTerms(*(getattr(every, f.name).reshape(B, H)[rows, chosen] for f in dataclasses.fields(LossTerms)))
        best = cost[rows, cheapest]
        if self.candidate_choice == "regret":  # the expected extra loss of the score's pick
            regret = (cost - best[:, None]).detach().to(logits.device)
            choice = (torch.softmax(logits, dim=1) * regret).sum(dim=1).mean()
        else:
            choice = torch.nn.functional.cross_entropy(logits, cheapest.to(logits.device))
        # The objective trains the cheapest candidate, not the chosen one: its imperative loss replaces the
        # chosen candidate's (``picked.total``, logged and validated) in what is minimised.
        extra = (best.mean() - picked.total.mean() + self.candidate_spread * cost.mean()
                 + self.candidate_score_weight * choice)
        terms = self._objective(picked, out.candidates[rows.to(out.candidates.device), cheapest], batch, extra)
        terms.best, terms.choice = best.mean(), choice
        return terms

    def save(self, model: nn.Module, directory: Path, record: CheckpointRecord) -> None:
        model.save_checkpoint(directory)
        with open(directory / LOSS_CONFIG_FILE, "w", encoding="utf-8") as f:  # the weights trained with
            json.dump(dataclasses.asdict(self.loss_config), f, indent=2)
        data_config = getattr(getattr(self.train_set, "config", None), "to_dict", None)
        if callable(data_config):  # how the pairs were made (goal source, ...): --resume reuses it
            with open(directory / DATA_CONFIG_FILE, "w", encoding="utf-8") as f:
                json.dump(data_config(), f, indent=2)

    def load(self, model: nn.Module, directory: Path) -> None:
        model.load_weights(directory)


def finite_or_none(value):
    """``value`` for strict JSON: a non-finite float becomes None."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
