"""End-to-end grounding runs on sample folders: train the adapter, evaluate held-out metrics, save.

Used by ``dearllava train --planner grounding`` and ``dearllava grounding eval``.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from dearllava.errors import ConfigError
from dearllava.models.grounding.adapter import (
    GroundingAdapter,
    GroundingAdapterConfig,
    add_grounding_adapter,
    grounding_backbone,
)
from dearllava.models.grounding.checkpoint import load_grounding_checkpoint, save_grounding_checkpoint
from dearllava.models.grounding.inference import GenerationConfig, Grounder
from dearllava.models.grounding.metrics import GroundingMetrics, grounding_metrics
from dearllava.models.grounding.train import GroundingTrainConfig, train_grounding

log = logging.getLogger(__name__)

#: Sub-folders of a training run (as the planners' trainer writes them).
LAST_DIR, BEST_DIR = "last", "best"


def eval_indices(n: int, limit: int | None) -> list[int]:
    """Indices of the evaluated samples: all, or ``limit`` evenly spaced ones (a fixed subset that
    covers every world of a folder; sample files are grouped by world)."""
    if limit is None or limit >= n:
        return list(range(n))
    if limit < 1:
        raise ConfigError(f"the evaluation limit must be >= 1, got {limit}")
    return sorted({int(round(v)) for v in np.linspace(0, n - 1, limit)})


def evaluate_grounder(grounder: Grounder, dataset, limit: int | None = None) -> tuple[GroundingMetrics, list[dict]]:
    """Greedy answers on ``dataset`` (all samples, or ``limit`` evenly spaced) -> metrics and records."""
    answers, targets, levels, phrasing, worlds, records = [], [], [], [], [], []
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
        records.append({"index": i, "query": item["query"], "level": levels[-1], "target": item["box"],
                        "world": worlds[-1], "phrasing": phrasing[-1],
                        "status": ans.status, "box": ans.box.as_list() if ans.box else None, "raw": ans.raw})
    return grounding_metrics(answers, targets, levels, phrasings=phrasing, worlds=worlds), records


def train_from_folders(train_dirs, val_dirs, out_dir, backbone: str = "tiny",
                       adapter_config: GroundingAdapterConfig = GroundingAdapterConfig(),
                       train_config: GroundingTrainConfig = GroundingTrainConfig(),
                       eval_limit: int | None = None, device: str = "cpu", init_from=None) -> dict:
    """Train a grounding adapter on sample folders, evaluate on ``val_dirs``, write the checkpoints.

    ``init_from``: a grounding checkpoint (or run folder) to continue from instead of a fresh
    adapter; its own adapter configuration is used (``adapter_config`` is ignored) and its backbone
    must be ``backbone``.

    Writes into ``out_dir``: ``last/`` (the adapter after every epoch) and ``best/`` (lowest held-out
    answer-token loss; after training it also holds ``metrics.json``: held-out accuracy at
    IoU >= 0.5, "not found" precision/recall, losses), ``metrics.json`` (same) and
    ``predictions.jsonl`` (greedy answers of the evaluated held-out samples). Returns the metrics dict.
    """
    import torch

    from dearllava.data.grounding import GroundingDataset

    torch.manual_seed(train_config.seed)
    train_set = GroundingDataset(train_dirs)
    val_set = GroundingDataset(val_dirs) if val_dirs else None
    bb = grounding_backbone(backbone, device)
    if init_from is not None:
        cfg = load_grounding_checkpoint(bb, init_from)
        adapter_config = GroundingAdapterConfig.from_dict(cfg.get("adapter", {}))
        log.info("grounding: continuing from %s (%s)", init_from, adapter_config)
    else:
        add_grounding_adapter(bb, adapter_config)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    extra = {"adapter": adapter_config.to_dict(), "train": asdict(train_config),
             "vocab_size": int(bb.model.get_input_embeddings().num_embeddings),
             "train_data": [str(d) for d in train_dirs], "val_data": [str(d) for d in (val_dirs or [])],
             "init_from": None if init_from is None else str(init_from)}

    def on_epoch(epoch, hist, is_best):
        info = {**extra, "epoch": epoch, "history": hist.to_dict()}
        save_grounding_checkpoint(bb, out / LAST_DIR, info)
        if is_best:
            save_grounding_checkpoint(bb, out / BEST_DIR, info)

    t0 = time.perf_counter()
    hist = train_grounding(bb, train_set, val_set, train_config, on_epoch=on_epoch)
    train_seconds = time.perf_counter() - t0
    # train_grounding restored the best epoch's weights: that is what best/ holds and what is evaluated
    save_grounding_checkpoint(bb, out / BEST_DIR, {**extra, "epoch": hist.best_epoch, "history": hist.to_dict()})
    metrics, records = (None, [])
    t1 = time.perf_counter()
    if val_set is not None:
        metrics, records = evaluate_grounder(Grounder(bb), val_set, eval_limit)
    result = {
        "train_samples": len(train_set),
        "val_samples": len(val_set) if val_set is not None else 0,
        "eval_samples": len(records),
        "history": hist.to_dict(),
        "train_seconds": train_seconds,
        "eval_seconds": time.perf_counter() - t1,
        "heldout": metrics.to_dict() if metrics else None,
    }
    for d in (out, out / BEST_DIR):
        (d / "metrics.json").write_text(json.dumps(result, indent=2) + "\n")
    with (out / "predictions.jsonl").open("w") as fh:
        for r in records:
            fh.write(json.dumps(r) + "\n")
    return result


def evaluate_checkpoint(ckpt_dir, data_dirs, limit: int | None = None, device: str = "cpu",
                        generation: GenerationConfig = GenerationConfig()) -> tuple[GroundingMetrics, list[dict]]:
    """Load a grounding checkpoint on its backbone and evaluate it on sample folders."""
    from dearllava.data.grounding import GroundingDataset

    return evaluate_grounder(load_grounder(ckpt_dir, device, generation), GroundingDataset(data_dirs), limit)


def load_grounder(ckpt_dir, device: str = "cpu", generation: GenerationConfig = GenerationConfig()) -> Grounder:
    """A :class:`Grounder` for a saved grounding checkpoint, on the backbone its config names."""
    adapter = GroundingAdapter.from_pretrained(ckpt_dir, device=device)
    return Grounder(adapter.backbone, adapter.name, generation)
