"""Prompt and target text of the grounding adapter, and the token batch with answer-only labels.

Conversation format of LLaVA-1.6 (Vicuna): ``"USER: <image>\\n{query} ASSISTANT:"`` followed by the
answer and the end-of-sequence token. The prompt *is* the user's query (no extra instruction: the
adapter learns that this conversation asks for a box). The adapter may instead put the query before
the image (``GroundingAdapterConfig.prompt_order``, :mod:`.prompt_order`). The answer is
:func:`dearllava.models.grounding.answer.format_answer` of the target box, or ``"not found"``.

Labels: ``-100`` everywhere except the answer tokens (and the closing ``</s>``), so the supervised
loss is on the answer only. Image preprocessing is the backbone processor's own (Any-Resolution
tiles), applied to the RGB image.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from dearllava.errors import DataFormatError, GroundingError
from dearllava.models.grounding.answer import Box, format_answer
from dearllava.models.grounding.prompt_order import DEFAULT_PROMPT_ORDER, PROMPT_TEMPLATES, check_prompt_order

if TYPE_CHECKING:
    import torch

IGNORE_INDEX = -100


def clean_query(query: object) -> str:
    """The query stripped of surrounding whitespace; raises :class:`GroundingError` when empty."""
    if not isinstance(query, str):
        raise GroundingError(f"the query must be text, got {type(query).__name__}")
    q = " ".join(query.split())
    if not q:
        raise GroundingError("the query is empty: name the target, e.g. --query \"injured person\"")
    return q


def grounding_prompt(query: str, order: str = DEFAULT_PROMPT_ORDER) -> str:
    """The prompt text for ``query`` (contains one ``<image>`` placeholder the processor expands)."""
    return PROMPT_TEMPLATES[check_prompt_order(order)].format(query=clean_query(query))


def answer_text(box: Box | list[float] | None, eos_token: str) -> str:
    """Target text appended to the prompt: ``" [x1, y1, x2, y2]</s>"`` or ``" not found</s>"``."""
    if box is not None and not isinstance(box, Box):
        box = Box(*[float(v) for v in box])
    return " " + format_answer(box) + eos_token


def _as_rgb(rgb) -> np.ndarray:
    arr = np.asarray(rgb)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise GroundingError(f"the grounding image must be RGB [H, W, 3], got shape {arr.shape}")
    if arr.dtype != np.uint8:
        if np.issubdtype(arr.dtype, np.floating) and np.nanmax(arr) <= 1.0:
            arr = np.clip(np.nan_to_num(arr) * 255.0 + 0.5, 0, 255)
        arr = np.clip(arr, 0, 255).astype(np.uint8)
    return arr


def encode_prompts(processor, rgbs, queries, order: str = DEFAULT_PROMPT_ORDER) -> dict[str, torch.Tensor]:
    """Processor inputs for generation (batch of prompts without answers; left padding)."""
    tok = processor.tokenizer
    old = tok.padding_side
    tok.padding_side = "left"
    try:
        return dict(
            processor(
                images=[_as_rgb(r) for r in rgbs],
                text=[grounding_prompt(q, order) for q in queries],
                return_tensors="pt",
                padding=True,
            )
        )
    finally:
        tok.padding_side = old


def encode_training_batch(processor, rgbs, queries, boxes, order: str = DEFAULT_PROMPT_ORDER) -> dict[str, torch.Tensor]:
    """Processor inputs with ``labels``: answer tokens supervised, prompt/padding ``-100`` (right padding).

    Raises :class:`DataFormatError` if the tokenizer merges the prompt/answer boundary (the answer
    tokens must be the tail of the full sequence).
    """
    import torch  # here, not at the top: the prompt templates are read without torch (the CLI's --help)

    tok = processor.tokenizer
    eos = tok.eos_token
    answers = [answer_text(b, eos) for b in boxes]
    texts = [grounding_prompt(q, order) + a for q, a in zip(queries, answers)]
    old = tok.padding_side
    tok.padding_side = "right"
    try:
        enc = dict(processor(images=[_as_rgb(r) for r in rgbs], text=texts, return_tensors="pt", padding=True))
    finally:
        tok.padding_side = old
    ids, mask = enc["input_ids"], enc["attention_mask"]
    labels = torch.full_like(ids, IGNORE_INDEX)
    for i, a in enumerate(answers):
        ans_ids = tok(a, add_special_tokens=False)["input_ids"]
        n = int(mask[i].sum())
        k = len(ans_ids)
        if ids[i, n - k : n].tolist() != list(ans_ids):
            raise DataFormatError(f"tokenizer merged the prompt/answer boundary for answer {a!r}")
        labels[i, n - k : n] = ids[i, n - k : n]
    enc["labels"] = labels
    return enc
