"""Training-only pointer probe: which image tokens does the query name? (an auxiliary grounding loss).

Why: with the answer-token loss alone, the tiny random backbone learns the answer's format and the
box size a query usually has, but never *where* the target is (the horizontal centre of its
answers correlates 0.01 with the truth, docs/grounding.md). The box answer is a sparse signal: four
coordinate tokens per sample, reachable only once the language model has learned to match the
query against the image tokens. The probe supervises that matching directly: from the language
model's hidden state at the answer position (the query read so far) and at every image token, a
bilinear score per token, trained with binary cross-entropy to say "this token's centre lies inside
the target box" (all zero for a "not found" sample). Gradients flow into the adapter's LoRA
weights, so the matching it learns is available to the answer tokens.

The probe is thrown away after training: it is not part of the adapter, not saved, and inference
(``model.generate``) never runs it. With a pretrained backbone the answer loss alone is the
paper's recipe; the probe is a tiny-scale training aid (``GroundingTrainConfig.pointer_weight``).
"""

from __future__ import annotations

import torch
from torch import nn

from dearllava.errors import ConfigError
from dearllava.models.grounding.position import packed_token_positions
from dearllava.models.grounding.prompt import IGNORE_INDEX


class PointerProbe(nn.Module):
    """Bilinear score ``<W_q h_answer, W_k h_token> / sqrt(dim)`` per image token."""

    def __init__(self, hidden_size: int, dim: int = 64):
        super().__init__()
        self.query = nn.Linear(hidden_size, dim)
        self.key = nn.Linear(hidden_size, dim)
        self.scale = dim ** -0.5

    def forward(self, h_answer: torch.Tensor, h_tokens: torch.Tensor) -> torch.Tensor:
        """``h_answer`` ``[d]``, ``h_tokens`` ``[n, d]`` -> scores ``[n]``."""
        return (self.key(h_tokens) @ self.query(h_answer)) * self.scale


def pointer_layer(model_config, layer: int | None = None) -> int:
    """Index into ``hidden_states`` of the language model layer the probe reads (default: the middle
    decoder layer's output, ``num_layers // 2``, at least 1)."""
    n = int(model_config.text_config.num_hidden_layers)
    idx = max(1, n // 2) if layer is None else int(layer)
    if not 1 <= idx <= n:
        raise ConfigError(f"pointer layer must be in 1..{n}, got {idx}")
    return idx


def inside_box(xs: torch.Tensor, ys: torch.Tensor, box) -> torch.Tensor:
    """1.0 where the token centre ``(xs, ys)`` (normalised) lies in ``box`` ``[x1, y1, x2, y2]``; 0 for None."""
    if box is None:
        return torch.zeros_like(xs)
    x1, y1, x2, y2 = (float(v) for v in box)
    return ((xs >= x1) & (xs <= x2) & (ys >= y1) & (ys <= y2)).to(xs.dtype)


def pointer_loss(probe: PointerProbe, hidden: torch.Tensor, input_ids: torch.Tensor, labels: torch.Tensor,
                 image_sizes, boxes, model_config, pos_weight: float = 5.0) -> torch.Tensor:
    """Mean over the batch of the probe's BCE (``pos_weight`` on in-box tokens: targets are small).

    ``hidden`` ``[B, T, d]`` (one layer's hidden states), ``input_ids`` / ``labels`` ``[B, T]`` as made
    by :func:`dearllava.models.grounding.prompt.encode_training_batch` (one image per sample),
    ``image_sizes`` ``[B, 2]`` (H, W), ``boxes`` normalised ``[x1, y1, x2, y2]`` or None.
    """
    image_token = model_config.image_token_id
    losses = []
    weight = torch.tensor(pos_weight, device=hidden.device, dtype=torch.float32)
    for b in range(hidden.shape[0]):
        pos = (input_ids[b] == image_token).nonzero()[:, 0]
        xs, ys = packed_token_positions(image_sizes[b].tolist(), model_config)
        if len(xs) != len(pos):
            raise ConfigError(f"pointer: {len(pos)} image tokens in the sequence, the layout predicts {len(xs)}")
        answer = (labels[b] != IGNORE_INDEX).nonzero()
        if len(answer) == 0:
            raise ConfigError("pointer: a sample without answer tokens")
        at = int(answer[0, 0]) - 1  # the position that predicts the first answer token
        keep = ~torch.isnan(xs)
        score = probe(hidden[b, at], hidden[b, pos[keep.to(pos.device)]]).float()
        target = inside_box(xs[keep], ys[keep], boxes[b]).to(score.device)
        losses.append(nn.functional.binary_cross_entropy_with_logits(score, target, pos_weight=weight))
    return torch.stack(losses).mean()
