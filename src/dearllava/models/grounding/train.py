"""Model-side pieces of grounding training: the answer-token loss, the trainable parameters and
their optimizer groups. The training loop is the shared trainer's (:class:`dearllava.train.grounding.
GroundingTask` on :class:`dearllava.train.trainer.Trainer`; ``dearllava train --planner grounding``).

The backbone stays frozen; only the parameters of the active ``grounding`` adapter (LoRA matrices
and the per-adapter copies of the projector / position embedding / ``lm_head``) get gradients.

* :func:`answer_token_loss`: cross-entropy on the answer tokens only; with ``coord_sigma > 0`` the
  target of a coordinate token (``"0.00".."0.99"``, single tokens in the tiny vocabulary) is a
  discretised Gaussian over the 100 coordinate tokens around the true value instead of a one-hot.
  Plain cross-entropy scores "0.41" as wrong as "0.93" when the answer is "0.40", so a model that
  cannot yet place the box exactly gets no signal towards it and settles on the average box; the
  soft target rewards near misses. Greedy decoding still emits the format unchanged (the mode of
  the predicted distribution). Other answer tokens stay one-hot.
* :func:`encoded_batch_loss` / :func:`answer_loss`: that loss of a batch (encoded, or raw images +
  queries + boxes), optionally with the training-only pointer probe's loss (:mod:`.pointer`).
* :func:`trainable_parameters` / :func:`parameter_groups`: the adapter's parameters; the vision-tower
  LoRA, position-embedding and projector copies at ``lr * vision_lr_scale`` (they start from random
  features, far from where they need to be).
"""

from __future__ import annotations

import logging

import torch

from dearllava.errors import ConfigError
from dearllava.models.grounding.adapter import GROUNDING_ADAPTER
from dearllava.models.grounding.prompt import IGNORE_INDEX, encode_training_batch

log = logging.getLogger(__name__)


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
    return encoded_batch_loss(model, enc, labels, boxes, coord_ids, coord_sigma, pointer)


def encoded_batch_loss(model, enc: dict, labels: torch.Tensor, boxes, coord_ids=None, coord_sigma: float = 0.0,
                       pointer=None) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
    """:func:`answer_loss` of a batch already encoded by :func:`encode_training_batch` (``enc`` without
    ``labels``, on the model's device); ``boxes`` as there (needed only with ``pointer``)."""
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
