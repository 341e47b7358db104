"""The trainer every model shares (PlannerNet, the VLM planner, the grounding adapter), built on ``accelerate``.

The same code runs on CPU, one GPU, or many GPUs/nodes (``accelerate launch ... -m
dearllava.cli.main train ...``). Per epoch: train (AdamW over the task's parameter groups), validate,
step the learning-rate schedule (``TrainConfig.lr_schedule``: ReduceLROnPlateau on the validation
score, iPlanner's; a cosine stepped per optimizer step; or constant), write ``out/best`` when it
improved and ``out/last`` always, append a row to ``out/metrics.csv`` and TensorBoard (``out/tb``).

What is trained is a :class:`~dearllava.train.task.TrainTask` (batch, loss terms, the validation score,
the checkpoint folder's content). The default is :class:`~dearllava.train.task.PlanningTask`: the
imperative loss (:func:`dearllava.losses.imperative_loss`) with the dataset's :class:`CostMapBank`;
its model contract (see docs/INTERFACES.md): ``forward(batch) -> PlannerOutput``,
``save_checkpoint(dir)`` (config.json + safetensors) and ``load_weights(dir)`` (used by ``--resume``).
The grounding adapter's task is :class:`dearllava.train.grounding.GroundingTask`.

Stops: ``epochs`` done; early stopping (below); ``max_steps`` optimizer steps in total; the
``max_seconds`` wall-clock box (the last two end the epoch in progress, which is validated and saved).

Checkpoint folders:
    ``out/last/``: the task's checkpoint + ``trainer_state.pt`` (optimizer, scheduler, epoch, step
    counters, best validation score, early-stop counter, the epoch rows, RNG states) -- what
    ``resume`` continues from. It holds tensors and plain values only and is read with
    ``torch.load(weights_only=True)``, so a crafted file cannot run code
    (:func:`dearllava.train.checkpoint.load_trainer_state`).
    Both folders also hold ``train_config.json``; the planning task adds ``loss_config.json`` and
    ``data_config.json`` (the training set's ``DatasetConfig``; ``dearllava train --resume`` reuses
    its goal sampling).
    ``out/best/``: the task's checkpoint of the best epoch, plus ``selection.json`` (criterion, epoch,
    score / validation loss of that epoch).
    ``out/epochs/epoch_NNN/`` (only with ``TrainConfig.keep_epochs``): every epoch's checkpoint, without
    trainer state.
All are written atomically (temp folder, then rename; see :mod:`dearllava.train.checkpoint`).

Model selection: by default ``best/`` is the epoch with the lowest validation score (the task's
``score_term``; the training mean without validation data). With a ``selector`` -- any callable
``selector(model) -> {"score": float, ...}``, higher is better, e.g.
:class:`dearllava.eval.selection.ClosedLoopSelector` (mean SPL of a closed-loop validation suite),
composed by the CLI since ``train`` does not import ``eval`` -- the trainer calls it after every
``select_every``-th epoch and after the last one (on the main process, under ``torch.no_grad``, with
every sub-module's train/eval mode and the RNG states restored after it), and ``best/`` is the scored
epoch with the highest score (ties: lower validation loss). Every numeric value it returns goes to
``metrics.csv`` / TensorBoard as ``select_<key>`` (NaN in epochs without a selection). The best score
so far is part of ``trainer_state.pt``, so ``resume`` keeps it. The plateau schedule and early
stopping always follow the validation score, never the selector.
"""

from __future__ import annotations

import json
import logging
import math
import os
import random
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader

from dearllava.errors import ConfigError, DearLlavaError
from dearllava.train.checkpoint import (
    TRAINER_STATE_FILE,
    atomic_write_dir,
    find_checkpoint,
    load_trainer_state,
    remove_stale_temps,
    save_trainer_state,
)
from dearllava.train.config import TrainConfig
from dearllava.train.metrics import MetricsLogger
from dearllava.train.task import CheckpointRecord, PlanningTask, StepContext, TrainTask

log = logging.getLogger(__name__)

STOP_REASONS = ("epochs", "early_stop", "max_steps", "max_seconds")


def _schedule_kind(state: dict | None) -> str | None:
    """Which learning-rate schedule a saved scheduler state belongs to (``plateau``/``cosine``), or None."""
    if not isinstance(state, dict):
        return None
    if "patience" in state and "num_bad_epochs" in state:
        return "plateau"
    return "cosine" if "lr_lambdas" in state else None


def _constant_factor(step: int) -> float:
    """The constant schedule's ``step -> lr / base lr`` (module level: the state saves without code)."""
    return 1.0


@dataclass
class TrainResult:
    """What :meth:`Trainer.fit` returns.

    Attributes:
        epochs_done: completed epochs in total (including those before a resume).
        best_val_loss: best validation score (the task's ``score_term``; inf if never validated).
        stopped_early: early stopping ended the run.
        samples_per_s: training throughput of the last epoch (all processes together).
        last_dir / best_dir: checkpoint folders.
        best_epoch: the epoch saved in ``best_dir`` (0 if none).
        best_score: the selector's score of that epoch (None without a selector; -inf if never scored).
        stop_reason: ``"epochs"``, ``"early_stop"``, ``"max_steps"`` or ``"max_seconds"``.
        global_step / optimizer_steps: training batches / optimizer updates in total (resumes included).
        history: the ``metrics.csv`` rows of every epoch (resumes included, when the state kept them).
    """

    epochs_done: int
    best_val_loss: float
    stopped_early: bool
    samples_per_s: float
    last_dir: Path
    best_dir: Path
    best_epoch: int = 0
    best_score: float | None = None
    stop_reason: str = "epochs"
    global_step: int = 0
    optimizer_steps: int = 0
    history: list[dict] = field(default_factory=list)


#: Sub-folder of ``out`` with every epoch's weights (``TrainConfig.keep_epochs``).
EPOCHS_DIR = "epochs"


class Trainer:
    """Train ``model`` on ``train_set`` with ``task`` (default: the imperative loss); validate on ``val_set``.

    Args:
        model: trainable model (see module doc for the planning task's contract).
        train_set / val_set: datasets (for the planning task :class:`~dearllava.data.dataset.PlannerDataset`;
            ``val_set`` may be None or empty: the training score is then monitored instead, with a warning).
        out_dir: output folder (checkpoints, metrics.csv, tb/).
        config: :class:`TrainConfig`.
        loss_config: :class:`dearllava.losses.ImperativeLossConfig` of the default planning task (the
            paper's weights when None); not with ``task``.
        collate_fn: optional DataLoader collate function (default: the task's, else torch's dict collation).
        selector: optional ``selector(model) -> Mapping`` with a float ``"score"`` (higher is better) and
            further numeric metrics; when given, ``best/`` follows the score (see module doc). It gets the
            unwrapped model and may have ``metric_names`` (keys logged in every epoch row, so that the CSV
            header holds them from the first epoch on), ``criterion`` (a name) and ``describe() -> dict``
            (recorded in ``best/selection.json``).
        select_every: call the selector after every ``select_every``-th epoch (and after the last).
        task: the :class:`~dearllava.train.task.TrainTask` (None: :class:`PlanningTask` from ``config``
            and ``loss_config``).

    Raises:
        ConfigError: an empty training split, a model the task cannot train, no trainable parameters,
            or a ``config`` option the task cannot honour (the planning-only ``optimum_weight`` /
            ``hard_fraction`` / ``hard_weight`` with another task).
    """

    def __init__(
        self,
        model: nn.Module,
        train_set,
        val_set,
        out_dir: str | os.PathLike,
        config: TrainConfig | None = None,
        loss_config=None,
        collate_fn=None,
        selector: Callable[[nn.Module], Mapping] | None = None,
        select_every: int = 1,
        task: TrainTask | None = None,
    ):
        from accelerate import Accelerator
        from accelerate.utils import DataLoaderConfiguration

        self.config = config or TrainConfig()
        if task is None:
            task = PlanningTask.from_config(self.config, loss_config)
        else:
            if loss_config is not None:
                raise ConfigError("loss_config belongs to the planning task; give it to PlanningTask(...)")
            if not isinstance(task, PlanningTask) and (
                self.config.optimum_weight > 0 or self.config.hard_fraction > 0 or self.config.hard_weight != 1.0
            ):
                raise ConfigError(f"optimum_weight / hard_fraction / hard_weight shape the imperative loss; "
                                  f"{type(task).__name__} cannot honour them")
        self.task = task
        self.loss_config = getattr(task, "loss_config", None)
        self.out_dir = Path(out_dir)
        self.last_dir = self.out_dir / "last"
        self.best_dir = self.out_dir / "best"
        if len(train_set) == 0:
            raise ConfigError("the training split is empty")
        task.check_model(model)
        self.accelerator = Accelerator(
            cpu=self.config.cpu,
            mixed_precision=self.config.mixed_precision,
            gradient_accumulation_steps=self.config.grad_accum_steps,
            dataloader_config=DataLoaderConfiguration(use_seedable_sampler=True, data_seed=self.config.seed),
        )
        if self.accelerator.is_main_process:  # temp folders of a checkpoint swap a crash interrupted
            for stale in remove_stale_temps(self.last_dir) + remove_stale_temps(self.best_dir):
                log.warning("removed %s, left by an interrupted checkpoint write", stale)
        if selector is not None and not callable(selector):
            raise ConfigError(f"selector must be callable (model -> dict with 'score'), got {type(selector).__name__}")
        if not isinstance(select_every, int) or select_every < 1:
            raise ConfigError(f"select_every must be an integer >= 1, got {select_every!r}")
        self.selector, self.select_every = selector, select_every
        self.select_columns = ["score"] + [k for k in getattr(selector, "metric_names", ()) if k != "score"]
        self.train_set, self.val_set = train_set, val_set
        self.has_val = val_set is not None and len(val_set) > 0
        if not self.has_val:
            log.warning("no validation samples: monitoring the training loss for LR schedule/early stop")
        self.term_names = list(task.term_names)
        self.score_term = task.score_term
        if self.score_term not in self.term_names:
            raise ConfigError(f"{type(task).__name__}: score term {self.score_term!r} is not among {self.term_names}")

        # Resume: model weights before wrapping, optimizer/scheduler state after.
        # best_val: lowest monitored score (LR schedule, early stop); best_epoch: the epoch in best/;
        # best_score / best_score_val: the selector's score of best/ and that epoch's loss (tie-break);
        # global_step / optimizer_steps: batches / optimizer updates; history: the epoch rows.
        self.state = {"epoch": 0, "best_val": math.inf, "bad_epochs": 0, "global_step": 0,
                      "best_epoch": 0, "best_score": -math.inf, "best_score_val": math.inf, "cosine_start_step": 0,
                      "optimizer_steps": 0, "history": [], "lr_schedule": self.config.lr_schedule}
        resume_from = find_checkpoint(self.last_dir) if self.config.resume else None
        trainer_state = None
        if self.config.resume and resume_from is None:
            log.warning("--resume: no checkpoint in %s, starting from scratch", self.last_dir)
        if resume_from is not None:
            trainer_state = load_trainer_state(resume_from / TRAINER_STATE_FILE)  # never runs code from it
            task.load(model, resume_from)
            for k in self.state:
                if k != "lr_schedule":  # states before selection lack best_*, older ones the step counters
                    self.state[k] = trainer_state.get(k, self.state[k])
            log.info("resuming from %s after epoch %d", resume_from, self.state["epoch"])
            self._forget_other_selection(self._saved_best_selector())

        groups = task.param_groups(model, self.config.lr)
        n_params = sum(len(list(g["params"])) if isinstance(g, dict) else 1 for g in groups)
        if not n_params:
            raise ConfigError(f"{type(model).__name__} has no trainable parameters")
        optimizer = torch.optim.AdamW(groups, lr=self.config.lr, weight_decay=self.config.weight_decay)
        self.base_lrs = [float(g["lr"]) for g in optimizer.param_groups]
        if self.config.lr_schedule == "plateau":
            self.scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
                optimizer, mode="min", factor=self.config.lr_factor, patience=self.config.patience,
                min_lr=self.config.min_lr
            )
        self.loader_kw = {
            "batch_size": self.config.batch_size,
            "num_workers": self.config.num_workers,
            "collate_fn": collate_fn if collate_fn is not None else task.collate_fn,
            "persistent_workers": self.config.num_workers > 0,
        }
        train_loader = DataLoader(train_set, shuffle=True, **self.loader_kw)
        val_items = val_set
        if self.has_val and self.config.max_val_steps is not None:
            val_items = _fixed_val_subset(val_set, self.config.max_val_steps * self.config.batch_size, self.config.seed)
        val_loader = DataLoader(val_items, shuffle=False, **self.loader_kw) if self.has_val else None
        if val_loader is not None:
            self.model, self.optimizer, self.train_loader, self.val_loader = self.accelerator.prepare(
                model, optimizer, train_loader, val_loader
            )
        else:
            self.model, self.optimizer, self.train_loader = self.accelerator.prepare(model, optimizer, train_loader)
            self.val_loader = None
        self._epoch_loaders: dict[tuple[int, ...], DataLoader] = {}
        saved_schedule = None
        if trainer_state is not None:
            saved_schedule = trainer_state.get("lr_schedule") or _schedule_kind(trainer_state.get("scheduler"))
        if self.config.lr_schedule == "cosine":  # per optimizer step; the run's length is known only now
            if saved_schedule != "cosine":  # a fresh run, or a resumed run switching schedule: start here
                self.state["cosine_start_step"] = self.state["epoch"] * self._optimizer_steps_per_epoch()
            self.scheduler = torch.optim.lr_scheduler.LambdaLR(self.optimizer, self._cosine_factor())
        elif self.config.lr_schedule == "constant":
            self.scheduler = torch.optim.lr_scheduler.LambdaLR(self.optimizer, _constant_factor)
        if trainer_state is not None:
            self.optimizer.load_state_dict(trainer_state["optimizer"])
            if saved_schedule == self.config.lr_schedule:
                self.scheduler.load_state_dict(trainer_state["scheduler"])
            else:
                log.warning("--resume: the saved run used the %s learning-rate schedule; %s starts now, after "
                            "epoch %d", saved_schedule, self.config.lr_schedule, self.state["epoch"])
                for group, lr in zip(self.optimizer.param_groups, self.base_lrs):
                    group["lr"] = lr
            self._set_rng_state(trainer_state.get("rng"))

        task.setup(train_set, val_set if self.has_val else None, self.accelerator.device)
        self.metrics = MetricsLogger(self.out_dir, tensorboard=True) if self.accelerator.is_main_process else None
        self._fit_t0: float | None = None
        self._stop: str | None = None

    # ------------------------------------------------------------------ helpers
    @property
    def is_main(self) -> bool:
        return self.accelerator.is_main_process

    @property
    def lr(self) -> float:
        return float(self.optimizer.param_groups[0]["lr"])

    def _unwrapped(self) -> nn.Module:
        return self.accelerator.unwrap_model(self.model)

    @staticmethod
    def _rng_state() -> dict:
        """RNG states as plain values and tensors (``trainer_state.pt`` loads with ``weights_only=True``):
        numpy's MT19937 key as an int64 tensor instead of an ndarray."""
        name, key, pos, has_gauss, cached = np.random.get_state()
        numpy_state = {"bit_generator": str(name), "key": torch.from_numpy(np.asarray(key, dtype=np.int64)),
                       "pos": int(pos), "has_gauss": int(has_gauss), "cached_gaussian": float(cached)}
        return {"python": random.getstate(), "numpy": numpy_state, "torch": torch.get_rng_state()}

    @staticmethod
    def _set_rng_state(state) -> None:
        if not state:
            return
        random.setstate(state["python"])
        ns = state["numpy"]
        if isinstance(ns, dict):  # plain format; older states hold np.random.get_state()'s tuple itself
            key = np.asarray(ns["key"].numpy() if torch.is_tensor(ns["key"]) else ns["key"]).astype(np.uint32)
            ns = (ns["bit_generator"], key, int(ns["pos"]), int(ns["has_gauss"]), float(ns["cached_gaussian"]))
        np.random.set_state(ns)
        torch.set_rng_state(state["torch"])

    def _loss(self, batch, training: bool):
        return self.task.loss(self.model, batch, StepContext(training, self.accelerator.autocast,
                                                             self.accelerator.device))

    def _terms_vector(self, terms, n: int) -> torch.Tensor:
        """Batch-size-weighted sums of every loss term plus the sample count (for cross-process means);
        a term the loss did not return counts as NaN."""
        device = self.accelerator.device
        vals = [torch.as_tensor(getattr(terms, k, math.nan)).detach().float().reshape(()).to(device) * n
                for k in self.term_names]
        return torch.stack(vals + [torch.tensor(float(n), device=device)])

    def _reduce_means(self, sums: torch.Tensor) -> dict[str, float]:
        total = self.accelerator.reduce(sums.clone(), reduction="sum").cpu()
        n = max(float(total[-1]), 1.0)
        return {k: float(total[i]) / n for i, k in enumerate(self.term_names)} | {"samples": float(total[-1])}

    # ------------------------------------------------------------------ epochs
    def _cosine_factor(self):
        """The cosine schedule's ``step -> lr / base lr``: from 1 down to ``min_lr / lr`` over the
        optimizer steps left between ``state["cosine_start_step"]`` and the end of ``epochs``
        (a closure of plain numbers, so the scheduler's state saves without code)."""
        total = self.config.epochs * self._optimizer_steps_per_epoch()
        span = max(1, total - int(self.state.get("cosine_start_step", 0)))
        floor = min(1.0, self.config.min_lr / self.config.lr)

        def factor(step: int) -> float:
            return floor + (1.0 - floor) * 0.5 * (1.0 + math.cos(math.pi * min(step, span) / span))

        return factor

    def _steps_per_epoch(self, loader=None) -> int:
        steps = len(loader if loader is not None else self.train_loader)
        if self.config.max_steps_per_epoch is not None:
            steps = min(steps, self.config.max_steps_per_epoch)
        return steps

    def _optimizer_steps_per_epoch(self) -> int:
        return max(1, -(-self._steps_per_epoch() // self.config.grad_accum_steps))

    def _epoch_loader(self, epoch: int):
        """The training loader of ``epoch``: all items, or the task's subset for it (prepared once)."""
        items = self.task.epoch_items(self.train_set, epoch)
        if items is None:
            return self.train_loader
        key = tuple(int(i) for i in items)
        if not key:
            raise ConfigError(f"{type(self.task).__name__}: epoch {epoch} has no training items")
        if key not in self._epoch_loaders:
            from torch.utils.data import Subset

            loader = DataLoader(Subset(self.train_set, list(key)), shuffle=True, **self.loader_kw)
            self._epoch_loaders[key] = self.accelerator.prepare(loader)
        return self._epoch_loaders[key]

    def _limit_reached(self) -> str | None:
        """``"max_steps"`` / ``"max_seconds"`` when that limit is reached (the same answer on every process)."""
        cfg = self.config
        if cfg.max_steps is not None and self.state["optimizer_steps"] >= cfg.max_steps:
            return "max_steps"
        if cfg.max_seconds is not None and self._fit_t0 is not None:
            up = time.perf_counter() - self._fit_t0 >= cfg.max_seconds
            if self.accelerator.num_processes > 1:  # clocks differ: stop where any process ran out
                flag = torch.tensor([float(up)], device=self.accelerator.device)
                up = float(self.accelerator.reduce(flag, reduction="sum")[0]) > 0
            if up:
                return "max_seconds"
        return None

    def train_epoch(self, epoch: int) -> dict[str, float]:
        """One training epoch (1-based ``epoch``); returns mean terms over all processes + samples/s."""
        from tqdm.auto import tqdm

        self.model.train()
        loader = self._epoch_loader(epoch)
        loader.set_epoch(epoch)
        steps = self._steps_per_epoch(loader)
        sums = torch.zeros(len(self.term_names) + 1, device=self.accelerator.device)
        bar = tqdm(
            total=steps, desc=f"epoch {epoch}/{self.config.epochs}", leave=False,
            disable=not (self.config.progress and self.accelerator.is_local_main_process),
        )
        t0 = time.perf_counter()
        for step, batch in enumerate(loader):
            if step >= steps:
                break
            with self.accelerator.accumulate(self.model):
                terms = self._loss(batch, training=True)
                if not torch.isfinite(getattr(terms, self.score_term)):
                    raise DearLlavaError(
                        f"non-finite training loss at epoch {epoch} step {step}: "
                        + ", ".join(f"{k}={float(getattr(terms, k, math.nan)):.4g}" for k in self.term_names)
                    )
                self.accelerator.backward(terms.objective)
                if self.config.grad_clip is not None and self.accelerator.sync_gradients:
                    self.accelerator.clip_grad_norm_(self.model.parameters(), self.config.grad_clip)
                self.optimizer.step()
                self.optimizer.zero_grad(set_to_none=True)
                if self.accelerator.sync_gradients:
                    self.state["optimizer_steps"] += 1
                    if self.config.lr_schedule == "cosine":
                        self.scheduler.step()
            n = self.task.batch_size(batch)
            sums += self._terms_vector(terms, n)
            self.state["global_step"] += 1
            running = {k: float(sums[i] / sums[-1]) for i, k in enumerate(self.term_names)}
            bar.set_postfix({k: f"{v:.3f}" for k, v in running.items()}, refresh=False)
            bar.update(1)
            if self.metrics is not None and self.state["global_step"] % self.config.log_every == 0:
                for k, v in running.items():
                    self.metrics.scalar(f"step/train_{k}", v, self.state["global_step"])
            self._stop = self._limit_reached()
            if self._stop is not None:
                break
        bar.close()
        elapsed = time.perf_counter() - t0
        means = self._reduce_means(sums)
        means["samples_per_s"] = means["samples"] / max(elapsed, 1e-9)
        means["time_s"] = elapsed
        return means

    @torch.no_grad()
    def validate(self) -> dict[str, float] | None:
        """Mean loss terms over the validation split (all processes), or None without validation data."""
        if self.val_loader is None:
            return None
        self.model.eval()
        sums = torch.zeros(len(self.term_names) + 1, device=self.accelerator.device)
        for step, batch in enumerate(self.val_loader):
            if self.config.max_val_steps is not None and step >= self.config.max_val_steps:
                break
            terms = self._loss(batch, training=False)
            sums += self._terms_vector(terms, self.task.batch_size(batch))
        return self._reduce_means(sums)

    # ------------------------------------------------------------------ checkpoints
    def _save(self, directory: Path, with_state: bool, extra_json: dict[str, dict] | None = None) -> None:
        model = self._unwrapped()
        record = CheckpointRecord(epoch=int(self.state["epoch"]), global_step=int(self.state["global_step"]),
                                  optimizer_steps=int(self.state["optimizer_steps"]),
                                  best_epoch=int(self.state["best_epoch"]), history=list(self.state["history"]),
                                  resumable=with_state)

        def write(tmp: Path) -> None:
            self.task.save(model, tmp, record)
            with open(tmp / "train_config.json", "w", encoding="utf-8") as f:
                json.dump(self.config.to_dict(), f, indent=2)
            for name, content in (extra_json or {}).items():
                with open(tmp / name, "w", encoding="utf-8") as f:
                    json.dump(content, f, indent=2)
            if with_state:
                save_trainer_state(
                    dict(self.state, optimizer=self.optimizer.state_dict(), scheduler=self.scheduler.state_dict(),
                         rng=self._rng_state()),
                    tmp / TRAINER_STATE_FILE,
                )

        atomic_write_dir(directory, write)

    # ------------------------------------------------------------------ model selection
    def select(self) -> dict[str, float]:
        """Call the selector on the unwrapped model (no grad; module modes and RNG states restored);
        returns its numeric values (``"score"`` included).

        Raises:
            ConfigError: no selector, or its result is not a mapping with a numeric ``"score"``.
        """
        if self.selector is None:
            raise ConfigError("this trainer has no selector")
        model = self._unwrapped()
        modes = [(m, m.training) for m in model.modules()]
        rng = self._rng_state()
        try:
            with torch.no_grad():
                result = self.selector(model)
        finally:
            for m, training in modes:
                m.training = training
            self._set_rng_state(rng)
        if not isinstance(result, Mapping) or not _is_number(result.get("score")):
            raise ConfigError(f"the selector must return a mapping with a numeric 'score', got {result!r}")
        return {str(k): float(v) for k, v in result.items() if _is_number(v)}

    def _selector_key(self) -> str:
        """The selector's description (``describe()``) as canonical JSON; "" without one."""
        describe = getattr(self.selector, "describe", None)
        if self.selector is None or not callable(describe):
            return ""
        return json.dumps(describe(), sort_keys=True, default=str)

    def _saved_best_selector(self) -> str | None:
        """The selector that chose ``best/``, as recorded in its ``selection.json`` (canonical JSON);
        None when there is none or it cannot be read."""
        try:
            record = json.loads((self.best_dir / "selection.json").read_text())
        except (OSError, ValueError):
            return None
        selector = record.get("selector") if isinstance(record, dict) else None
        return json.dumps(selector, sort_keys=True, default=str) if selector is not None else None

    def _forget_other_selection(self, saved_key: str | None) -> None:
        """A resumed run whose selector differs from the one that chose ``best/`` (another suite, robot
        or episode count) cannot compare scores with it: the saved best score is dropped, so the next
        selection replaces ``best/`` (a warning says so). Unknown (``saved_key`` None): kept as it is."""
        if saved_key is None or self.selector is None or saved_key == self._selector_key():
            return
        if self.state["best_score"] != -math.inf:
            log.warning("--resume: best/ (epoch %d, score %.4f) was chosen by another selector than this run's; "
                        "its score is not comparable, so the next selection replaces best/",
                        self.state["best_epoch"], self.state["best_score"])
        self.state["best_score"], self.state["best_score_val"] = -math.inf, math.inf

    def _selection_due(self, epoch: int, last: bool) -> bool:
        return self.selector is not None and (epoch % self.select_every == 0 or last)

    def _is_best_score(self, score: float, loss: float) -> bool:
        """Higher score wins; an equal score wins with a lower loss; NaN never wins."""
        if math.isnan(score) or score == -math.inf:
            return False
        best = self.state["best_score"]
        return score > best or (score == best and loss < self.state["best_score_val"])

    def _selection_record(self, epoch: int, loss: float, selected: dict | None) -> dict:
        """Content of ``best/selection.json``."""
        split = "val" if self.has_val else "train"
        rec = {"criterion": f"{split}_loss", "epoch": epoch,
               "loss": loss if math.isfinite(loss) else None, "loss_key": f"{split}_{self.score_term}"}
        if self.selector is not None:
            rec["criterion"] = str(getattr(self.selector, "criterion", "selector"))
            metrics = {k: (v if math.isfinite(v) else None) for k, v in selected.items()}  # strict JSON: no NaN
            rec |= {"score": metrics["score"], "higher_is_better": True, "tie_break": rec["loss_key"],
                    "metrics": metrics, "select_every": self.select_every}
            describe = getattr(self.selector, "describe", None)
            if callable(describe):
                rec["selector"] = describe()
        return rec

    # ------------------------------------------------------------------ main loop
    def fit(self) -> TrainResult:
        """Train until ``config.epochs`` epochs are done, early stopping, ``max_steps`` or
        ``max_seconds``; returns a :class:`TrainResult`."""
        cfg = self.config
        stopped_early = False
        stop_reason = "epochs"
        samples_per_s = 0.0
        if self.is_main:
            self.out_dir.mkdir(parents=True, exist_ok=True)
        self._fit_t0 = time.perf_counter()
        self._stop = None
        start = self.state["epoch"] + 1
        if start <= cfg.epochs and cfg.max_steps is not None and self.state["optimizer_steps"] >= cfg.max_steps:
            log.info("max_steps %d already reached (%d optimizer steps): nothing to train", cfg.max_steps,
                     self.state["optimizer_steps"])
            start, stop_reason = cfg.epochs + 1, "max_steps"
        for epoch in range(start, cfg.epochs + 1):
            lr_before = self.lr  # the rate the epoch starts with (cosine lowers it within the epoch)
            train = self.train_epoch(epoch)
            val = self.validate()
            samples_per_s = train["samples_per_s"]
            monitored = (val or train)[self.score_term]
            improved = monitored < self.state["best_val"]
            if improved:
                self.state["best_val"] = monitored
                self.state["bad_epochs"] = 0
            else:
                self.state["bad_epochs"] += 1
            plateau = False
            if cfg.lr_schedule == "plateau":
                sched_best = self.scheduler.best
                self.scheduler.step(monitored)
                # iPlanner's rule: a plateau (the scheduler's patience ran out) that can no longer lower
                # the learning rate, because it is already at min_lr, ends training.
                plateau = self.scheduler.best == sched_best and self.scheduler.num_bad_epochs == 0
            if (plateau and self.lr >= lr_before * (1 - 1e-9)) or (
                cfg.early_stop_patience is not None and self.state["bad_epochs"] >= cfg.early_stop_patience
            ):
                stopped_early = True
            self.state["epoch"] = epoch
            last_epoch = stopped_early or self._stop is not None or epoch == cfg.epochs
            selected = None
            if self.is_main and self._selection_due(epoch, last=last_epoch):
                selected = self.select()
            if self.selector is None:
                new_best = improved
            else:
                new_best = selected is not None and self._is_best_score(selected["score"], monitored)
                if new_best:
                    self.state["best_score"], self.state["best_score_val"] = selected["score"], monitored
            if new_best:
                self.state["best_epoch"] = epoch
            row = {"epoch": epoch, "lr": lr_before}
            row |= {f"train_{k}": train[k] for k in self.term_names}
            row |= {f"val_{k}": (val[k] if val else float("nan")) for k in self.term_names}
            row |= {"samples_per_s": samples_per_s, "epoch_time_s": train["time_s"], "train_samples": train["samples"]}
            if self.selector is not None:
                columns = self.select_columns + [k for k in (selected or {}) if k not in self.select_columns]
                row |= {f"select_{k}": (selected or {}).get(k, float("nan")) for k in columns}
                row["select_best_epoch"] = self.state["best_epoch"]
            self.state["history"] = list(self.state["history"]) + [
                {k: float(v) if _is_number(v) else v for k, v in row.items()}]
            if self.is_main:
                if new_best:
                    self._save(self.best_dir, with_state=False,
                               extra_json={"selection.json": self._selection_record(epoch, monitored, selected)})
                self._save(self.last_dir, with_state=True)
                if self.config.keep_epochs:
                    self._save(self.out_dir / EPOCHS_DIR / f"epoch_{epoch:03d}", with_state=False)
                self.metrics.epoch(row)
                scored = f", select score {selected['score']:.4f}" if selected is not None else ""
                log.info(
                    "epoch %d: train %.4f, val %s, lr %.2e, %.1f samples/s%s%s", epoch, train[self.score_term],
                    f"{val[self.score_term]:.4f}" if val else "n/a", lr_before, samples_per_s, scored,
                    " (best)" if new_best else "",
                )
            self.accelerator.wait_for_everyone()
            if stopped_early:
                log.info("early stopping after epoch %d", epoch)
                stop_reason = "early_stop"
                break
            if self._stop is not None:
                log.info("%s reached in epoch %d: training stops", self._stop, epoch)
                stop_reason = self._stop
                break
        if self.metrics is not None:
            self.metrics.close()
        self.accelerator.wait_for_everyone()
        return TrainResult(self.state["epoch"], self.state["best_val"], stopped_early, samples_per_s,
                           self.last_dir, self.best_dir, best_epoch=int(self.state["best_epoch"]),
                           best_score=float(self.state["best_score"]) if self.selector is not None else None,
                           stop_reason=stop_reason, global_step=int(self.state["global_step"]),
                           optimizer_steps=int(self.state["optimizer_steps"]), history=list(self.state["history"]))


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def _fixed_val_subset(val_set, size: int, seed: int):
    """A seeded random subset of ``size`` validation samples, the same every epoch.

    With ``max_val_steps`` the validation is cut short; taking the first batches of an unshuffled
    multi-environment set would validate on the first environment only, so the subset is drawn
    uniformly over the whole split instead.
    """
    from torch.utils.data import Subset

    n = len(val_set)
    if size >= n:
        return val_set
    idx = torch.randperm(n, generator=torch.Generator().manual_seed(seed))[:size].sort().values
    return Subset(val_set, idx.tolist())
