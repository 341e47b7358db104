"""Grounding inference: RGB image + query -> parsed box (greedy ``model.generate``)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch

from dearllava.errors import ConfigError
from dearllava.models.grounding.adapter import GROUNDING_ADAPTER
from dearllava.models.grounding.answer import GroundingAnswer, parse_answer
from dearllava.models.grounding.mirror import (
    NO_MIRROR,
    MirrorConfig,
    fuse_answers,
    mirror_box,
    mirror_query,
    mirror_view,
    shift_view,
    unshift_box,
)
from dearllava.models.grounding.prompt import clean_query, encode_prompts
from dearllava.models.grounding.prompt_order import DEFAULT_PROMPT_ORDER, check_prompt_order
from dearllava.models.grounding.zoom import NO_ZOOM, ZoomConfig, box_from_window, crop_view, zoom_window


@dataclass
class GenerationConfig:
    """Decoding of the answer: greedy (``num_beams`` 1) unless ``num_beams`` > 1 (beam search, measured
    worse: the short ``not found`` is the likelier sequence, docs/grounding.md, session 10).
    ``max_new_tokens`` 12 fits ``[a, b, c, d]</s>`` (10 tokens)."""

    max_new_tokens: int = 12
    num_beams: int = 1

    def __post_init__(self) -> None:
        if self.max_new_tokens < 1 or self.num_beams < 1:
            raise ConfigError(f"max_new_tokens and num_beams must be >= 1, got {self.max_new_tokens}, {self.num_beams}")


@torch.no_grad()
def generate_answers(model, processor, rgbs, queries, config: GenerationConfig | None = None,
                     prompt_order: str = DEFAULT_PROMPT_ORDER) -> list[str]:
    """Raw generated texts (special tokens removed) for a batch.

    ``model`` is the transformers model (LoRA layers injected in place): whatever adapter is active
    is used. ``rgbs`` are uint8 ``[H, W, 3]`` images, ``queries`` the user's words, ``prompt_order``
    the one the adapter was trained with (``GroundingAdapterConfig.prompt_order``).
    """
    config = GenerationConfig() if config is None else config
    enc = encode_prompts(processor, rgbs, queries, prompt_order)
    device = next(model.parameters()).device
    enc = {k: v.to(device) for k, v in enc.items()}
    tok = processor.tokenizer
    out = model.generate(
        **enc,
        max_new_tokens=config.max_new_tokens,
        do_sample=False,
        num_beams=config.num_beams,
        pad_token_id=tok.pad_token_id,
        eos_token_id=tok.eos_token_id,
    )
    new = out[:, enc["input_ids"].shape[1]:]
    return [tok.decode(row, skip_special_tokens=True).strip() for row in new]


class Grounder:
    """Ground a query in an RGB image with the ``grounding`` adapter of a shared VLMBackbone.

    ``ground`` activates the adapter (``backbone.use``, peft ``set_adapter``; skipped when already
    active) and leaves it active; the agent switches back to ``planning`` itself. ``grid``: the
    adapter's Any-Res grid (``GroundingAdapterConfig.grid``; None: the backbone's), set around each
    call only, so the planner's grid is left as it was. ``prompt_order``: where the adapter's prompt
    puts the query (``GroundingAdapterConfig.prompt_order``). Test-time views, both off by default here (the
    agent's own defaults are ``AgentConfig.mirror`` / ``zoom``): ``mirror`` grounds the mirrored view too and
    averages the two boxes where they agree (:mod:`~dearllava.models.grounding.mirror`); ``zoom`` takes a
    second look at a small box in an enlarged crop around it (:mod:`~dearllava.models.grounding.zoom`,
    measured worse; after the mirror when both are on).
    """

    def __init__(self, backbone, adapter: str = GROUNDING_ADAPTER, generation: GenerationConfig | None = None,
                 grid: tuple[int, int] | None = None, prompt_order: str = DEFAULT_PROMPT_ORDER,
                 zoom: ZoomConfig = NO_ZOOM, mirror: MirrorConfig = NO_MIRROR):
        generation = GenerationConfig() if generation is None else generation
        from dearllava.models.grounding.adapter import adapter_pinpoints

        self.backbone = backbone
        self.adapter = adapter
        self.generation = generation
        self.grid = None if grid is None else tuple(grid)
        self.prompt_order = check_prompt_order(prompt_order)
        self._pinpoints = adapter_pinpoints(backbone, self.grid)
        self.zoom = zoom
        self.mirror = mirror

    def ground(self, rgb: np.ndarray, query: str) -> GroundingAnswer:
        """``rgb`` uint8 ``[H, W, 3]``; returns the parsed answer (never raises on bad generations).

        Raises :class:`dearllava.errors.GroundingError` for an empty/whitespace query.
        """
        return self.ground_batch([rgb], [query])[0]

    def ground_batch(self, rgbs, queries) -> list[GroundingAnswer]:
        queries = [clean_query(q) for q in queries]
        answers = self._generate(rgbs, queries)
        further = [i for i, a in enumerate(answers) if self.mirror.grounds_further(a)]
        if further:
            looks = []  # (sample, view, query, mirrored, shift in px)
            for i in further:
                for mirrored, k in self.mirror.looks():
                    view = mirror_view(rgbs[i]) if mirrored else np.asarray(rgbs[i])
                    looks.append((i, shift_view(view, k) if k else view,
                                  mirror_query(queries[i]) if mirrored else queries[i], mirrored, k))
            boxes: dict[int, list] = {i: [] for i in further}  # each further view's box, None: nothing found
            # one view per generation: a batch would pad prompts of different lengths (left, right)
            second = [self._generate([view], [q])[0] for _, view, q, _, _ in looks]
            for (i, _, _, mirrored, k), a in zip(looks, second):
                b = None
                if a.found:
                    b = unshift_box(a.box, k, np.asarray(rgbs[i]).shape[1]) if k else a.box
                    if b is not None and mirrored:
                        b = mirror_box(b)
                boxes[i].append(b)
            for i in further:
                answers[i] = fuse_answers(answers[i], boxes[i], self.mirror)
        looks = [(i, w) for i, a in enumerate(answers) if a.found and (w := zoom_window(a.box, self.zoom)) is not None]
        if looks:
            second = self._generate([crop_view(np.asarray(rgbs[i]), w) for i, w in looks], [queries[i] for i, _ in looks])
            for (i, w), a in zip(looks, second):
                if a.found:
                    answers[i] = replace(a, box=box_from_window(a.box, w), window=w)
                elif self.zoom.on_lost == "not_found":
                    answers[i] = replace(a, window=w)
        return answers

    def _generate(self, rgbs, queries) -> list[GroundingAnswer]:
        if self.backbone.active != self.adapter:
            self.backbone.use(self.adapter)
        from dearllava.models.vlm.planner import anyres_grid

        model = self.backbone.model
        was_training = model.training
        model.eval()
        try:
            with anyres_grid(model, self.backbone.processor, self._pinpoints):
                texts = generate_answers(model, self.backbone.processor, rgbs, queries, self.generation,
                                         self.prompt_order)
        finally:
            model.train(was_training)
        return [parse_answer(t) for t in texts]
