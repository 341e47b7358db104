"""Supervised training of the grounding adapter: cross-entropy on the answer tokens only.

The backbone stays frozen; only the parameters of the active ``grounding`` adapter (LoRA matrices
and the per-adapter copies of the projector / position embedding / ``lm_head``) get gradients.
AdamW with the paper's weight decay; early stopping on the held-out answer-token loss.

Tiny-scale options of :class:`GroundingTrainConfig` (each off at its neutral value):

* ``coord_sigma``: the target of a coordinate token (``"0.00".."0.99"``, single tokens in the tiny
  vocabulary) is a discretised Gaussian over the 100 coordinate tokens around the true value
  instead of a one-hot. Plain cross-entropy scores "0.41" as wrong as "0.93" when the answer is
  "0.40", so a model that cannot yet place the box exactly gets no signal towards it and settles
  on the average box; the soft target rewards near misses. Greedy decoding still emits the
  format unchanged (the mode of the predicted distribution). Other answer tokens stay one-hot.
* ``vision_lr_scale``: learning-rate factor for the vision-tower LoRA, the position-embedding and
  projector copies (they start from random features, far from where they need to be).
* ``curriculum_epochs``: the first N epochs use only level-1 (open-vocabulary) queries.
* ``max_seconds``: wall-clock box; the epoch in progress ends early, is validated and saved.
* ``pointer_weight``: weight of the training-only pointer probe's loss (:mod:`.pointer`): the
  language model's hidden state at the answer position must single out the image tokens inside the
  target box. Added to the answer-token loss for the gradient step only; the held-out loss that
  selects the best epoch and the reported metrics are the answer-token loss and the answers alone.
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
from dearllava.models.grounding.prompt import IGNORE_INDEX, encode_training_batch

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
        coord_sigma: std (in coordinate steps of 0.01) of the soft coordinate targets; 0 = one-hot
            cross-entropy (0). vision_lr_scale: lr factor of the vision/projector parameters (1).
        curriculum_epochs: epochs on level-1 queries only before all levels (0).
        max_seconds: stop training after this wall time (None = no limit).
        log_every: steps between progress log lines (50).
        lr_patience: epochs without val improvement before the lr is multiplied by ``lr_factor``
            (torch ``ReduceLROnPlateau``, as the planners' trainer; None = constant lr).
        lr_factor: 0.3. min_lr: floor of the decayed lr (1e-6).
        pointer_weight: weight of the auxiliary pointer-probe loss (0 = answer tokens only, the
            paper's recipe). pointer_pos_weight: BCE weight of in-box tokens (5).
            pointer_layer: language-model layer the probe reads (None = the middle one).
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
    pointer_weight: float = 0.0
    pointer_pos_weight: float = 5.0
    pointer_layer: int | None = None

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or not (self.lr > 0) or self.patience < 1:
            raise ConfigError(f"invalid GroundingTrainConfig: {self}")
        if self.coord_sigma < 0 or not (self.vision_lr_scale > 0) or self.curriculum_epochs < 0 or self.pointer_weight < 0:
            raise ConfigError(f"invalid GroundingTrainConfig: {self}")


@dataclass
class GroundingHistory:
    """Per-epoch mean answer-token losses (train, held-out), the pointer probe's train loss (when
    used) and the step count."""

    train_loss: list[float] = field(default_factory=list)
    val_loss: list[float] = field(default_factory=list)
    pointer_loss: list[float] = field(default_factory=list)
    steps: int = 0
    best_epoch: int = -1
    seconds: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)


def _batch(dataset, idx) -> tuple[list, list, list]:
    items = [dataset[int(i)] for i in idx]
    return [it["rgb"] for it in items], [it["query"] for it in items], [it["box"] for it in items]


def coordinate_token_ids(tokenizer) -> torch.Tensor | None:
    """Ids of the single tokens ``"0.00".."0.99"`` (index = value * 100), or None if the tokenizer
    splits them (e.g. Llama's digit tokens: soft coordinate targets are then not available)."""
    ids = []
    for i in range(100):
        t = tokenizer(f"0.{i:02d}", add_special_tokens=False)["input_ids"]
        if len(t) != 1:
            return None
        ids.append(t[0])
    return torch.tensor(ids)


def answer_token_loss(logits: torch.Tensor, labels: torch.Tensor, coord_ids: torch.Tensor | None = None,
                      coord_sigma: float = 0.0) -> torch.Tensor:
    """Mean cross-entropy over the answer tokens (``labels != -100``), next-token shifted.

    With ``coord_sigma > 0`` and ``coord_ids`` (``[100]``), a label that is a coordinate token
    gets a Gaussian target over the coordinate tokens (std ``coord_sigma`` steps of 0.01);
    ``coord_sigma = 0`` is exactly the usual cross-entropy.
    """
    logits = logits[:, :-1].float()
    labels = labels[:, 1:]
    keep = labels != IGNORE_INDEX
    logp = torch.log_softmax(logits[keep], dim=-1)  # [N, V]
    tgt = labels[keep]
    nll = -logp.gather(1, tgt[:, None])[:, 0]
    if coord_sigma > 0 and coord_ids is not None:
        coord_ids = coord_ids.to(tgt.device)
        match = tgt[:, None] == coord_ids[None, :]  # [N, 100]
        is_coord = match.any(1)
        if is_coord.any():
            steps = torch.arange(100, device=tgt.device, dtype=logp.dtype)
            value = match[is_coord].float().argmax(1).to(logp.dtype)
            q = torch.exp(-0.5 * ((steps[None, :] - value[:, None]) / coord_sigma) ** 2)
            q = q / q.sum(1, keepdim=True)
            soft = -(q * logp[is_coord][:, coord_ids]).sum(1)
            nll = nll.masked_scatter(is_coord, soft)
    return nll.mean()


def answer_loss(model, processor, rgbs, queries, boxes, coord_ids=None, coord_sigma: float = 0.0,
                pointer=None) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
    """Answer-token loss (:func:`answer_token_loss`) of a batch with the active adapter.

    ``model`` is the transformers model of the backbone; ``rgbs`` uint8 ``[H, W, 3]`` images,
    ``boxes`` normalised ``[x1, y1, x2, y2]`` or None. With ``pointer = (probe, layer, pos_weight)``
    returns ``(answer loss, pointer loss)`` (:func:`dearllava.models.grounding.pointer.pointer_loss`).
    """
    enc = encode_training_batch(processor, rgbs, queries, boxes)
    device = next(model.parameters()).device
    labels = enc.pop("labels").to(device)
    enc = {k: v.to(device) for k, v in enc.items()}
    out = model(**enc, output_hidden_states=pointer is not None)
    loss = answer_token_loss(out.logits, labels, coord_ids, coord_sigma)
    if pointer is None:
        return loss
    from dearllava.models.grounding.pointer import pointer_loss

    probe, layer, pos_weight = pointer
    aux = pointer_loss(probe, out.hidden_states[layer], enc["input_ids"], labels, enc["image_sizes"], boxes,
                       model.config, pos_weight)
    return loss, aux


@torch.no_grad()
def evaluate_loss(model, processor, dataset, batch_size: int = 8, coord_ids=None, coord_sigma: float = 0.0) -> float:
    """Mean answer-token loss over ``dataset`` in eval mode (the training objective)."""
    was = model.training
    model.eval()
    total, n = 0.0, 0
    for s in range(0, len(dataset), batch_size):
        idx = list(range(s, min(s + batch_size, len(dataset))))
        loss = answer_loss(model, processor, *_batch(dataset, idx), coord_ids, coord_sigma)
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


def parameter_groups(model, params, lr: float, vision_lr_scale: float = 1.0) -> list[dict]:
    """AdamW groups: the vision-tower and projector parameters at ``lr * vision_lr_scale``, the rest at ``lr``."""
    from dearllava.models.vlm.backbone import vision_tower_prefix

    vision = vision_tower_prefix(model) + "."
    ids = {id(p) for n, p in model.named_parameters() if n.startswith(vision) or "multi_modal_projector" in n}
    fast = [p for p in params if id(p) in ids]
    slow = [p for p in params if id(p) not in ids]
    groups = [{"params": slow, "lr": lr}]
    if fast:
        groups.append({"params": fast, "lr": lr * vision_lr_scale})
    return groups


def train_grounding(backbone, train_set, val_set=None, config: GroundingTrainConfig = GroundingTrainConfig(),
                    adapter: str = GROUNDING_ADAPTER, on_epoch=None) -> GroundingHistory:
    """Train ``adapter`` of the VLMBackbone on ``train_set`` (a GroundingDataset-like sequence).

    The best state (lowest val loss; train loss without a val set) is restored at the end.
    ``on_epoch(epoch, history, is_best)`` is called after every epoch (e.g. to save checkpoints).
    """
    backbone.use(adapter)
    model, processor = backbone.model, backbone.processor
    params = trainable_parameters(model, adapter)
    groups = parameter_groups(model, params, config.lr, config.vision_lr_scale)
    pointer = None
    if config.pointer_weight > 0:
        from dearllava.models.grounding.pointer import PointerProbe, pointer_layer

        ref = params[0]
        probe = PointerProbe(model.config.text_config.hidden_size).to(device=ref.device, dtype=ref.dtype)
        pointer = (probe, pointer_layer(model.config, config.pointer_layer), config.pointer_pos_weight)
        groups.append({"params": list(probe.parameters()), "lr": config.lr})
        params = params + list(probe.parameters())
    opt = torch.optim.AdamW(groups, lr=config.lr, weight_decay=config.weight_decay)
    sched = None
    if config.lr_patience is not None:
        sched = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, factor=config.lr_factor, patience=config.lr_patience,
                                                           min_lr=config.min_lr)
    coord_ids = coordinate_token_ids(processor.tokenizer) if config.coord_sigma > 0 else None
    if config.coord_sigma > 0 and coord_ids is None:
        log.warning("coordinate values are not single tokens here: coord_sigma ignored (plain cross-entropy)")
    levels = None
    if config.curriculum_epochs:
        levels = np.array([int(train_set[i].get("level", 1)) for i in range(len(train_set))])
    rng = np.random.default_rng(config.seed)
    hist = GroundingHistory()
    best, best_state, bad = math.inf, None, 0
    t0 = time.perf_counter()
    out_of_time = False
    model.train()
    for epoch in range(config.epochs):
        pool = np.arange(len(train_set))
        if levels is not None and epoch < config.curriculum_epochs:
            pool = pool[levels == 1]
        order = rng.permutation(pool)
        losses, aux_losses = [], []
        for s in range(0, len(order), config.batch_size):
            loss = answer_loss(model, processor, *_batch(train_set, order[s : s + config.batch_size]),
                               coord_ids, config.coord_sigma, pointer)
            if pointer is not None:
                loss, aux = loss
                aux_losses.append(float(aux.detach()))
                total = loss + config.pointer_weight * aux
            else:
                total = loss
            opt.zero_grad(set_to_none=True)
            total.backward()
            torch.nn.utils.clip_grad_norm_(params, config.grad_clip)
            opt.step()
            losses.append(float(loss.detach()))
            hist.steps += 1
            if config.log_every and hist.steps % config.log_every == 0:
                log.info("grounding step %d (epoch %d, %d/%d): loss %.4f (last %d), %.0f s",
                         hist.steps, epoch, s + len(order[s : s + config.batch_size]), len(order),
                         float(np.mean(losses[-config.log_every:])), config.log_every, time.perf_counter() - t0)
            if config.max_steps is not None and hist.steps >= config.max_steps:
                break
            if config.max_seconds is not None and time.perf_counter() - t0 >= config.max_seconds:
                out_of_time = True
                break
        hist.train_loss.append(float(np.mean(losses)))
        if aux_losses:
            hist.pointer_loss.append(float(np.mean(aux_losses)))
        score = hist.train_loss[-1]
        if val_set is not None and len(val_set):
            hist.val_loss.append(evaluate_loss(model, processor, val_set, config.batch_size, coord_ids,
                                               config.coord_sigma))
            score = hist.val_loss[-1]
        hist.seconds = time.perf_counter() - t0
        log.info("grounding epoch %d: train %.4f%s (%d steps, %.0f s, lr %.2g)", epoch, hist.train_loss[-1],
                 f" val {hist.val_loss[-1]:.4f}" if hist.val_loss else "", hist.steps, hist.seconds,
                 opt.param_groups[0]["lr"])
        if sched is not None:
            sched.step(score)
        is_best = score < best - 1e-6
        if is_best:
            best, bad, hist.best_epoch = score, 0, epoch
            best_state = {id(p): p.detach().clone() for p in params}
        else:
            bad += 1
        if on_epoch is not None:
            on_epoch(epoch, hist, is_best)
        if bad >= config.patience or out_of_time or (config.max_steps is not None and hist.steps >= config.max_steps):
            break
    if best_state is not None:
        with torch.no_grad():
            for p in params:
                p.copy_(best_state[id(p)])
    model.eval()
    hist.seconds = time.perf_counter() - t0
    return hist
