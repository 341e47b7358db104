"""Supervised training of the grounding adapter: cross-entropy on the answer tokens only.

The backbone stays frozen; only the parameters of the active ``grounding`` adapter (LoRA matrices
and, with ``train_projector``, the projector copy) get gradients. AdamW with the paper's weight
decay; early stopping on the held-out answer-token loss.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from dearllava.errors import ConfigError
from dearllava.models.grounding.adapter import GROUNDING_ADAPTER
from dearllava.models.grounding.prompt import encode_training_batch

log = logging.getLogger(__name__)


@dataclass
class GroundingTrainConfig:
    """Training options.

    Attributes:
        epochs: passes over the training set (20). batch_size: 8.
        lr: AdamW learning rate. The paper uses 1e-5..1e-4 on the pretrained 7B model; the random tiny
            backbone needs more (the shipped adapter uses 1e-3). Default 1e-4.
        weight_decay: 0.001 (paper). patience: early-stopping epochs without val improvement (4, paper).
        max_steps: stop after this many optimiser steps (None = no limit). seed: shuffling seed (0).
        grad_clip: gradient-norm clip (1.0).
    """

    epochs: int = 20
    batch_size: int = 8
    lr: float = 1e-4
    weight_decay: float = 0.001
    patience: int = 4
    max_steps: int | None = None
    seed: int = 0
    grad_clip: float = 1.0

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or not (self.lr > 0) or self.patience < 1:
            raise ConfigError(f"invalid GroundingTrainConfig: {self}")


@dataclass
class GroundingHistory:
    """Per-epoch mean answer-token losses and the step count."""

    train_loss: list[float] = field(default_factory=list)
    val_loss: list[float] = field(default_factory=list)
    steps: int = 0
    best_epoch: int = -1
    seconds: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)


def _batch(dataset, idx) -> tuple[list, list, list]:
    items = [dataset[int(i)] for i in idx]
    return [it["rgb"] for it in items], [it["query"] for it in items], [it["box"] for it in items]


def answer_loss(model, processor, rgbs, queries, boxes) -> torch.Tensor:
    """Mean cross-entropy over the answer tokens (``labels = -100`` elsewhere) with the active adapter.

    ``model`` is the transformers model of the backbone (the HF loss shifts labels by one token).
    """
    enc = encode_training_batch(processor, rgbs, queries, boxes)
    device = next(model.parameters()).device
    enc = {k: v.to(device) for k, v in enc.items()}
    return model(**enc).loss


@torch.no_grad()
def evaluate_loss(model, processor, dataset, batch_size: int = 8) -> float:
    was = model.training
    model.eval()
    total, n = 0.0, 0
    for s in range(0, len(dataset), batch_size):
        idx = list(range(s, min(s + batch_size, len(dataset))))
        loss = answer_loss(model, processor, *_batch(dataset, idx))
        total += float(loss) * len(idx)
        n += len(idx)
    model.train(was)
    return total / max(n, 1)


def trainable_parameters(model, adapter: str = GROUNDING_ADAPTER) -> list[torch.nn.Parameter]:
    """Parameters owned by ``adapter`` (name contains ``.<adapter>.``); everything else is frozen here."""
    params = []
    for name, p in model.named_parameters():
        mine = f".{adapter}." in name
        p.requires_grad_(mine)
        if mine:
            params.append(p)
    if not params:
        raise ConfigError(f"the model has no parameters of adapter {adapter!r}")
    return params


def train_grounding(backbone, train_set, val_set=None, config: GroundingTrainConfig = GroundingTrainConfig(),
                    adapter: str = GROUNDING_ADAPTER, on_epoch=None) -> GroundingHistory:
    """Train ``adapter`` of the VLMBackbone on ``train_set`` (a GroundingDataset-like sequence).

    The best state (lowest val loss; train loss without a val set) is restored at the end.
    ``on_epoch(epoch, history)`` is called after every epoch (e.g. to save a checkpoint).
    """
    backbone.use(adapter)
    model, processor = backbone.model, backbone.processor
    params = trainable_parameters(model, adapter)
    opt = torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay)
    rng = np.random.default_rng(config.seed)
    hist = GroundingHistory()
    best, best_state, bad = math.inf, None, 0
    t0 = time.perf_counter()
    model.train()
    for epoch in range(config.epochs):
        order = rng.permutation(len(train_set))
        losses = []
        for s in range(0, len(order), config.batch_size):
            loss = answer_loss(model, processor, *_batch(train_set, order[s : s + config.batch_size]))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, config.grad_clip)
            opt.step()
            losses.append(float(loss.detach()))
            hist.steps += 1
            if config.max_steps is not None and hist.steps >= config.max_steps:
                break
        hist.train_loss.append(float(np.mean(losses)))
        score = hist.train_loss[-1]
        if val_set is not None and len(val_set):
            hist.val_loss.append(evaluate_loss(model, processor, val_set, config.batch_size))
            score = hist.val_loss[-1]
        log.info("grounding epoch %d: train %.4f%s", epoch, hist.train_loss[-1],
                 f" val {hist.val_loss[-1]:.4f}" if hist.val_loss else "")
        if score < best - 1e-6:
            best, bad, hist.best_epoch = score, 0, epoch
            best_state = {id(p): p.detach().clone() for p in params}
        else:
            bad += 1
        if on_epoch is not None:
            on_epoch(epoch, hist)
        if bad >= config.patience or (config.max_steps is not None and hist.steps >= config.max_steps):
            break
    if best_state is not None:
        with torch.no_grad():
            for p in params:
                p.copy_(best_state[id(p)])
    model.eval()
    hist.seconds = time.perf_counter() - t0
    return hist
