"""Held-out evaluation of grounding adapters on sample folders.

Used by ``dearllava grounding eval`` and, after training, by
:func:`dearllava.train.grounding.train_from_folders` (``dearllava train --planner grounding``).
"""

from __future__ import annotations

import logging

import numpy as np

from dearllava.errors import ConfigError
from dearllava.models.grounding.adapter import GroundingAdapter
from dearllava.models.grounding.inference import GenerationConfig, Grounder
from dearllava.models.grounding.metrics import GroundingMetrics, grounding_metrics

log = logging.getLogger(__name__)

#: Sub-folders of a training run (as the shared trainer writes them).
LAST_DIR, BEST_DIR = "last", "best"


def eval_indices(n: int, limit: int | None) -> list[int]:
    """Indices of the evaluated samples: all, or ``limit`` evenly spaced ones (a fixed subset that
    covers every world of a folder; sample files are grouped by world)."""
    if limit is None or limit >= n:
        return list(range(n))
    if limit < 1:
        raise ConfigError(f"the evaluation limit must be >= 1, got {limit}")
    return sorted({round(v) for v in np.linspace(0, n - 1, limit)})


def evaluate_grounder(grounder: Grounder, dataset, limit: int | None = None) -> tuple[GroundingMetrics, list[dict]]:
    """Greedy answers on ``dataset`` (all samples, or ``limit`` evenly spaced) -> metrics and records."""
    answers, targets, levels, phrasing, worlds, places, records = [], [], [], [], [], [], []
    for i in eval_indices(len(dataset), limit):
        item = dataset[i]
        ans = grounder.ground(item["rgb"], item["query"])
        answers.append(ans)
        targets.append(item["box"])
        levels.append(int(item.get("level", 1)))
        sample = item.get("sample")
        extra = dict(getattr(sample, "extra", None) or {})
        phrasing.append(extra.get("phrasing") if extra.get("phrasing") in ("seen", "heldout") else None)
        worlds.append(getattr(sample, "world", "") or "")
        places.append("relation" in extra)
        records.append({"index": i, "query": item["query"], "level": levels[-1], "target": item["box"],
                        "world": worlds[-1], "phrasing": phrasing[-1], "place": places[-1],
                        "status": ans.status, "box": ans.box.as_list() if ans.box else None, "raw": ans.raw})
        if ans.views:  # every test-time view's own box (scripts/not_found_votes.py re-fuses them)
            records[-1]["views"] = [b.as_list() if b is not None else None for b in ans.views]
    return grounding_metrics(answers, targets, levels, phrasings=phrasing, worlds=worlds,
                             places=places if any(places) else None), records  # folders that record places


def evaluate_checkpoint(ckpt_dir, data_dirs, limit: int | None = None, device: str = "cpu",
                        generation: GenerationConfig | None = None, **test_time) -> tuple[GroundingMetrics, list[dict]]:
    """Load a grounding checkpoint on its backbone and evaluate it on sample folders (``test_time``:
    the :class:`Grounder`'s ``mirror`` / ``zoom``)."""
    generation = GenerationConfig() if generation is None else generation
    from dearllava.data.grounding import GroundingDataset

    return evaluate_grounder(load_grounder(ckpt_dir, device, generation, **test_time), GroundingDataset(data_dirs), limit)


def load_grounder(ckpt_dir, device: str = "cpu", generation: GenerationConfig | None = None,
                  **test_time) -> Grounder:
    """A :class:`Grounder` for a saved grounding checkpoint, on the backbone its config names (``test_time``:
    its ``mirror`` / ``zoom``, off unless given)."""
    generation = GenerationConfig() if generation is None else generation
    adapter = GroundingAdapter.from_pretrained(ckpt_dir, device=device)
    return Grounder(adapter.backbone, adapter.name, generation, adapter.config.grid, adapter.config.prompt_order,
                    **test_time)
