"""Optional distillation targets: the imperative loss's own per-sample optimum for every training item.

Beyond the paper (a variant, off by default): the planner is still trained on the imperative loss,
and ``TrainConfig.optimum_weight > 0`` adds a Huber term pulling its keypoints towards the keypoints
that minimise that same loss for the same sample (:func:`dearllava.losses.optimum.optimise_keypoints`,
a lower-level solve on the cost map, no expert or label from outside the loss). The targets depend
only on goals, poses, cost maps and the loss weights, so they are computed once before training and
cached in the run folder (``optimum_targets.npz``), reused by ``--resume`` when they still match.

Frames and units: keypoints ``[N, K, 3]`` in each item's robot base frame, metres.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

log = logging.getLogger(__name__)

TARGETS_FILE = "optimum_targets.npz"
TARGET_KEY = "optimum_keypoints"


def _fingerprint(goals: np.ndarray, odom: np.ndarray, index: np.ndarray, loss_config, solver) -> str:
    h = hashlib.sha256()
    for a in (goals, odom, index):
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(json.dumps([asdict(loss_config), asdict(solver)], sort_keys=True, default=str).encode())
    return h.hexdigest()


def optimum_targets(dataset, loss_config=None, solver=None, cache: str | Path | None = None,
                    chunk: int = 256, progress: bool = True) -> torch.Tensor:
    """Per-item optimal keypoints ``[len(dataset), K, 3]`` (base frame, metres) of a
    :class:`~dearllava.data.dataset.PlannerDataset`, loaded from ``cache`` when it matches."""
    from tqdm.auto import tqdm

    from dearllava.losses import ImperativeLossConfig
    from dearllava.losses.optimum import LossOptConfig, optimise_keypoints

    loss_config = loss_config or ImperativeLossConfig()
    solver = solver or LossOptConfig()
    goals = np.asarray(dataset.goals, dtype=np.float32)
    odom, index = dataset.poses()
    key = _fingerprint(goals, odom, index, loss_config, solver)
    cache = Path(cache) if cache is not None else None
    if cache is not None and cache.is_file():
        with np.load(cache) as f:
            if str(f["fingerprint"]) == key:
                return torch.from_numpy(f["keypoints"])
        log.info("%s does not match this dataset / loss; recomputing the optimum targets", cache)
    bank = dataset.bank()
    out, t0 = [], time.perf_counter()
    for a in tqdm(range(0, len(goals), chunk), desc="loss optimum targets", disable=not progress, leave=False):
        res = optimise_keypoints(torch.from_numpy(goals[a:a + chunk]), torch.from_numpy(odom[a:a + chunk]), bank,
                                 torch.from_numpy(index[a:a + chunk]), loss_config, solver)
        out.append(res.keypoints.detach().float())
    keypoints = torch.cat(out)
    log.info("optimum targets for %d items in %.1f s", len(goals), time.perf_counter() - t0)
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        tmp = cache.with_suffix(".tmp.npz")
        np.savez(tmp, keypoints=keypoints.numpy(), fingerprint=np.array(key))
        tmp.replace(cache)
    return keypoints


class WithOptimumTargets(Dataset):
    """``dataset``'s items plus ``optimum_keypoints [K, 3]`` (the item's target keypoints)."""

    def __init__(self, dataset, targets: torch.Tensor):
        if len(targets) != len(dataset):
            raise ValueError(f"{len(targets)} targets for {len(dataset)} items")
        self.dataset, self.targets = dataset, targets

    def __len__(self) -> int:
        return len(self.dataset)

    def __getattr__(self, name):  # image_size, bank(), goals, ... of the wrapped dataset
        if name in ("dataset", "targets"):
            raise AttributeError(name)
        return getattr(self.dataset, name)

    def __getitem__(self, idx: int) -> dict:
        item = self.dataset[idx]
        item[TARGET_KEY] = self.targets[idx]
        return item
