"""Pretrain the vision tower of a (tiny) LLaVA-NeXT backbone on simulator semantic labels.

Why: the shipped tiny backbone is random, so its patch features carry almost no "what is here"
information, which a real VLM's pretrained CLIP tower brings for free. This stage trains the
tower's layers that feed the language model (embeddings, pre-norm and the encoder layers up to
``vision_feature_layer``) so that every patch token predicts, through a linear probe, the class
(people by pose) and the colour of the object at its centre. The probe is thrown away; the result
is a backbone folder loadable by name like any other (``--backbone DIR``). Only the vision tower
changes: projector and language model are untouched.

The labelled views come from outside: :func:`pretrain_backbone_on_views` takes any sized iterable
of views (``.rgb``, ``.class_map``, ``.colour_map``) with ``.classes`` / ``.colours`` vocabularies,
such as :class:`dearllava.sim.semantic_views.SemanticViewSet` (simulator renders; models never import
the simulator). :func:`dearllava.train.vision_pretrain.pretrain_tiny_backbone` joins the two
(``dearllava model pretrain-tiny``).

Token geometry follows the LLaVA-NeXT processor: crop 0 is the global view (the image squashed to
one tile), crops 1.. are the Any-Resolution grid tiles (the image resized with its aspect ratio and
centred on the grid canvas, see :func:`dearllava.models.grounding.position.token_positions`).
Tokens that fall on the canvas padding get no label.
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from dearllava.errors import ConfigError
from dearllava.models.vlm.vision_pretrain_config import VisionPretrainConfig  # re-exported (no torch)

log = logging.getLogger(__name__)

IGNORE = -100


@dataclass
class VisionPretrainResult:
    """Steps, seconds and held-out per-token accuracies (class, colour) logged during training."""

    steps: int = 0
    seconds: float = 0.0
    history: list[dict] = field(default_factory=list)

    @property
    def final(self) -> dict:
        return self.history[-1] if self.history else {}

    def to_dict(self) -> dict:
        return asdict(self) | {"final": self.final}


def token_centres(model_config, image_hw) -> tuple[np.ndarray, np.ndarray]:
    """Normalised image ``(x, y)`` of every vision token, each ``[crops, side * side]`` (numpy view of
    :func:`dearllava.models.grounding.position.crop_token_positions`: crop 0 the global view, crops
    1.. the grid tiles in processor order; values outside ``[0, 1)`` are canvas padding)."""
    from dearllava.models.grounding.position import crop_token_positions

    xs, ys = crop_token_positions(image_hw, model_config)
    return xs.numpy(), ys.numpy()


def token_labels(label_map: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Sample an ``[H, W]`` label map at token centres (nearest pixel); padding tokens get ``-100``."""
    h, w = label_map.shape
    valid = (xs >= 0) & (xs < 1) & (ys >= 0) & (ys < 1)
    i = np.clip((np.nan_to_num(ys) * h).astype(int), 0, h - 1)
    j = np.clip((np.nan_to_num(xs) * w).astype(int), 0, w - 1)
    out = label_map[i, j].astype(np.int64)
    out[~valid] = IGNORE
    return out


def _tower(model):
    from dearllava.models.vlm.backbone import vision_tower_prefix

    return model.get_submodule(vision_tower_prefix(model))


def _features(model, tower, pixel_values: torch.Tensor) -> torch.Tensor:
    """Selected vision features ``[views * crops, tokens, d]`` (the CLS token dropped, as LLaVA-NeXT's
    ``default`` strategy does)."""
    layer = model.config.vision_feature_layer
    if not isinstance(layer, int):
        raise ConfigError("vision pretraining supports one vision_feature_layer, not a list")
    x = pixel_values.flatten(0, 1)
    h = tower(x, output_hidden_states=True).hidden_states[layer]
    return h[:, 1:] if model.config.vision_feature_select_strategy == "default" else h


@dataclass
class TokenTask:
    """One labelled view set of vision pretraining: ``pixel_values`` ``[N, crops, 3, S, S]`` (processor
    layout) and per-token ``labels`` (name -> int64 ``[N, crops, tokens]``, ``-100`` = no label) into
    ``classes`` (name -> vocabulary size). Each label gets its own linear probe; the held-out
    accuracy is logged as ``<name>_accuracy``."""

    name: str
    pixel_values: torch.Tensor
    labels: dict[str, torch.Tensor]
    classes: dict[str, int]

    def __post_init__(self) -> None:
        n = len(self.pixel_values)
        if n < 2 or not self.labels or set(self.labels) != set(self.classes):
            raise ConfigError(f"vision pretraining task {self.name!r} needs >= 2 views and one vocabulary per "
                              f"label, got {n} views, labels {sorted(self.labels)}, vocabularies {sorted(self.classes)}")
        for key, lab in self.labels.items():
            if lab.shape[:2] != self.pixel_values.shape[:2]:
                raise ConfigError(f"vision pretraining task {self.name!r}: label {key!r} has shape "
                                  f"{tuple(lab.shape)}, the views {tuple(self.pixel_values.shape)}")


def class_weights(labels: torch.Tensor, n: int, rule: str) -> torch.Tensor | None:
    """Cross-entropy weights ``[n]`` for ``labels`` (``-100`` ignored) by ``rule``
    (:attr:`VisionPretrainConfig.class_weighting`); None for ``"none"``. ``"sqrt_inverse"``:
    ``1 / sqrt(share)`` for every class present, normalised to mean 1 over them; absent classes 0."""
    if rule == "none":
        return None
    if rule != "sqrt_inverse":
        raise ConfigError(f"unknown class weighting {rule!r}")
    counts = torch.bincount(labels[labels != IGNORE].reshape(-1), minlength=n)[:n].double()
    present = counts > 0
    w = torch.zeros(n, dtype=torch.float64)
    w[present] = (counts.sum() / counts[present]).sqrt()
    return (w / w[present].mean()).float()


def per_class_hits(pred: torch.Tensor, target: torch.Tensor, n: int) -> torch.Tensor:
    """``[n, 2]`` per class: tokens predicted right, tokens of the class (for a mean recall that the
    frequent floor and wall tokens do not dominate)."""
    tokens = torch.bincount(target, minlength=n)[:n]
    right = torch.bincount(target[pred == target], minlength=n)[:n]
    return torch.stack([right, tokens], 1).double()


def pretrain_vision_tower(model, pixel_values: torch.Tensor, class_labels: torch.Tensor, colour_labels: torch.Tensor,
                          n_classes: int, n_colours: int, config: VisionPretrainConfig | None = None,
                          progress: bool = True) -> VisionPretrainResult:
    """Train ``model``'s vision tower in place on per-token class and colour labels (one RGB task of
    :func:`pretrain_vision_tower_tasks`)."""
    config = VisionPretrainConfig() if config is None else config
    task = TokenTask("rgb", pixel_values, {"class": class_labels, "colour": colour_labels},
                     {"class": n_classes, "colour": n_colours})
    return pretrain_vision_tower_tasks(model, [task], config, progress)


def pretrain_vision_tower_tasks(model, tasks: list[TokenTask], config: VisionPretrainConfig | None = None,
                                progress: bool = True) -> VisionPretrainResult:
    """Train ``model``'s vision tower in place on several labelled view sets at once.

    Every step takes ``config.batch_size`` views of each task and sums the cross-entropies of all
    probes, so the tower keeps serving every task (the grounding adapter reads RGB, the planner
    depth, through the same frozen tower). Each task holds out ``val_fraction`` of its views; the
    history logs ``val_loss`` (sum over tasks) and every label's held-out accuracy.
    """
    config = VisionPretrainConfig() if config is None else config
    from tqdm.auto import tqdm

    if not tasks:
        raise ConfigError("vision pretraining needs at least one task")
    tower = _tower(model)
    gen = torch.Generator().manual_seed(config.seed)
    splits = []
    for task in tasks:
        perm = torch.randperm(len(task.pixel_values), generator=gen)
        n_val = max(1, round(len(perm) * config.val_fraction))
        splits.append((perm[n_val:], perm[:n_val]))
    width = tower.config.hidden_size
    probes = nn.ModuleDict({f"{t.name}__{k}": nn.Linear(width, n) for t in tasks for k, n in t.classes.items()})
    params = list(tower.parameters()) + list(probes.parameters())
    for p in params:
        p.requires_grad_(True)
    opt = torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay)
    weights = {f"{t.name}__{k}": class_weights(t.labels[k][train], n, config.class_weighting)
               for t, (train, _) in zip(tasks, splits) for k, n in t.classes.items()}

    def loss_and_acc(task: TokenTask, idx) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        feats = _features(model, tower, task.pixel_values[idx])
        loss, accs = feats.new_zeros(()), {}
        for key, n in task.classes.items():
            z = probes[f"{task.name}__{key}"](feats).reshape(-1, n)
            t = task.labels[key][idx].reshape(-1)
            loss = loss + nn.functional.cross_entropy(z, t, weight=weights[f"{task.name}__{key}"],
                                                      ignore_index=IGNORE)
            k = t != IGNORE
            accs[key] = (z.argmax(1)[k] == t[k]).float().mean()
            accs[f"{key}_recalls"] = per_class_hits(z.argmax(1)[k], t[k], n)
        return loss, accs

    @torch.no_grad()
    def evaluate(step: int, seconds: float) -> dict:
        tower.eval()
        row = {"step": step, "seconds": round(seconds, 1), "val_loss": 0.0}
        for task, (_, val) in zip(tasks, splits):
            parts = [loss_and_acc(task, val[s:s + 64]) for s in range(0, len(val), 64)]
            row["val_loss"] += float(np.mean([float(p[0]) for p in parts]))
            for key in task.classes:
                row[f"{key}_accuracy"] = round(float(np.mean([float(p[1][key]) for p in parts])), 4)
                hits = sum(p[1][f"{key}_recalls"] for p in parts)  # [n, 2]: correct, tokens
                present = hits[:, 1] > 0
                row[f"{key}_mean_recall"] = round(float((hits[present, 0] / hits[present, 1]).mean()), 4)
        row["val_loss"] = round(row["val_loss"], 4)
        tower.train()
        return row

    res = VisionPretrainResult()
    res.history.append(evaluate(0, 0.0))
    was = tower.training
    tower.train()
    t0 = time.perf_counter()
    bar = tqdm(total=int(config.max_seconds), desc="vision pretraining", unit="s", disable=not progress)
    orders = [train[torch.randperm(len(train), generator=gen)] for train, _ in splits]
    cursors = [0] * len(tasks)
    while True:
        loss = None
        for i, task in enumerate(tasks):  # each task cycles through its own training views
            if cursors[i] >= len(orders[i]):
                orders[i], cursors[i] = splits[i][0][torch.randperm(len(splits[i][0]), generator=gen)], 0
            idx = orders[i][cursors[i]:cursors[i] + config.batch_size]
            cursors[i] += config.batch_size
            part, _ = loss_and_acc(task, idx)
            loss = part if loss is None else loss + part
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        res.steps += 1
        elapsed = time.perf_counter() - t0
        bar.set_postfix(loss=f"{float(loss.detach()):.3f}", refresh=False)
        bar.update(min(int(elapsed), bar.total) - bar.n)
        if config.log_every and res.steps % config.log_every == 0:
            res.history.append(evaluate(res.steps, elapsed))
            log.info("vision pretraining %s", res.history[-1])
        if elapsed >= config.max_seconds or (config.max_steps is not None and res.steps >= config.max_steps):
            break
    bar.close()
    res.seconds = time.perf_counter() - t0
    if res.history[-1]["step"] != res.steps:
        res.history.append(evaluate(res.steps, res.seconds))
    for p in tower.parameters():
        p.requires_grad_(False)
    tower.train(was)
    return res


def depth_token_task(model, processor, views, grid: tuple[int, int] | None, max_depth: float) -> TokenTask:
    """The depth views as a :class:`TokenTask`: images made exactly as the depth planner makes them
    (``depth / max_depth`` replicated to 3 channels, :class:`~dearllava.models.vlm.inputs.AnyResSplitter`
    on the planner's ``grid``; None = the backbone's pinpoints), labels sampled at the token centres
    of that layout.

    ``views``: a sized iterable with ``depth`` float ``[H, W]`` metres and ``label_maps`` (name ->
    ``[H, W]`` label indices), all of size ``views.image_hw``; ``views.label_classes`` (name ->
    vocabulary size).
    """
    from dearllava.data.processor import depth_to_image
    from dearllava.models.vlm.inputs import AnyResSplitter
    from dearllava.models.vlm.planner import anyres_grid, grid_pinpoints

    pinpoints = None if grid is None else grid_pinpoints(model, processor, *grid)
    with anyres_grid(model, processor, pinpoints):
        splitter = AnyResSplitter(processor.image_processor)
        xs, ys = token_centres(model.config, tuple(views.image_hw))
    pixels, labels = [], {k: [] for k in views.label_classes}
    for v in views:
        pv, _ = splitter(depth_to_image(torch.as_tensor(v.depth, dtype=torch.float32)[None, None], max_depth))
        pixels.append(pv[0])
        for k, per_view in labels.items():
            per_view.append(token_labels(v.label_maps[k], xs, ys))
    pv = torch.stack(pixels)
    if pv.shape[1] != xs.shape[0]:
        raise ConfigError(f"the depth split made {pv.shape[1]} crops, the token layout expects {xs.shape[0]}")
    return TokenTask("depth", pv, {k: torch.from_numpy(np.stack(v)) for k, v in labels.items()},
                     dict(views.label_classes))


def pretrain_backbone_on_views(views, out_dir, backbone: str = "tiny", seed: int = 0,
                               config: VisionPretrainConfig | None = None, progress: bool = True,
                               depth_views=None, depth_grid: tuple[int, int] | None = (1, 1),
                               max_depth: float = 10.0, grid: tuple[int, int] | None = None) -> dict:
    """Pretrain ``backbone``'s vision tower on labelled ``views`` and ``save_pretrained`` model +
    processor into ``out_dir`` (with ``vision_pretrain.json``).

    ``views``: a sized iterable of views with ``rgb`` uint8 ``[H, W, 3]`` and ``class_map`` /
    ``colour_map`` ``[H, W]`` label indices, all of size ``views.image_hw``, into the vocabularies
    ``views.classes`` / ``views.colours``; ``views.describe()`` (a dict) goes into the record. Views
    are drawn while the backbone is already built (``torch.manual_seed(seed)`` first).
    ``depth_views`` (optional, see :func:`depth_token_task`): depth images with per-pixel geometric
    labels, trained jointly with the RGB views so the one frozen tower serves both the grounding
    adapter (RGB) and the depth planner; ``depth_grid`` / ``max_depth`` are the planner's
    (``--grid``, ``--max-depth``). ``grid``: the Any-Res grid the RGB views are split on (the grounding
    adapter's ``--grid``; None = the backbone's pinpoints, which the saved processor keeps either way).
    Returns the JSON record (base, the views' description, seed, config, vocabularies, accuracies).
    """
    config = VisionPretrainConfig() if config is None else config
    from tqdm.auto import tqdm

    from dearllava.models.vlm.backbone import build_backbone, resolve_backbone
    from dearllava.models.vlm.planner import anyres_grid, grid_pinpoints

    torch.manual_seed(seed)
    model, processor = build_backbone(backbone)
    h, w = views.image_hw
    pixels, cls, col = [], [], []
    bar = tqdm(total=len(views), desc="labelled views", unit="view", disable=not progress)
    with anyres_grid(model, processor, None if grid is None else grid_pinpoints(model, processor, *grid)):
        xs, ys = token_centres(model.config, (h, w))
        for v in views:
            pixels.append(processor.image_processor(images=[v.rgb], return_tensors="pt")["pixel_values"][0])
            cls.append(token_labels(v.class_map, xs, ys))
            col.append(token_labels(v.colour_map, xs, ys))
            bar.update(1)
    bar.close()
    pv = torch.stack(pixels)
    if pv.shape[1] != xs.shape[0]:
        raise ConfigError(f"the processor made {pv.shape[1]} crops, the token layout expects {xs.shape[0]}")
    classes, colours = tuple(views.classes), tuple(views.colours)
    tasks = [TokenTask("rgb", pv, {"class": torch.from_numpy(np.stack(cls)), "colour": torch.from_numpy(np.stack(col))},
                       {"class": len(classes), "colour": len(colours)})]
    if depth_views is not None:
        tasks.append(depth_token_task(model, processor, depth_views, depth_grid, max_depth))
    result = pretrain_vision_tower_tasks(model, tasks, config, progress)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model.eval()
    model.save_pretrained(out)
    processor.save_pretrained(out)
    record = {"base": backbone, **views.describe(), "grid": None if grid is None else list(grid),
              "crops_per_view": int(pv.shape[1]), "seed": seed,
              "config": asdict(config), "classes": list(classes),
              "colours": list(colours), "result": result.to_dict()}
    if depth_views is not None:
        record["depth"] = {**depth_views.describe(), "grid": None if depth_grid is None else list(depth_grid),
                           "max_depth": max_depth, "label_classes": dict(depth_views.label_classes)}
    (out / "vision_pretrain.json").write_text(json.dumps(record, indent=2) + "\n")
    build = Path(resolve_backbone(backbone)) / "tiny_build.json"
    if build.is_file():  # still a tiny backbone (its sizes): keep the record
        shutil.copyfile(build, out / "tiny_build.json")
    return record
