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

log = logging.getLogger(__name__)

IGNORE = -100


@dataclass
class VisionPretrainConfig:
    """Options of :func:`pretrain_vision_tower`.

    Attributes:
        max_seconds: wall-clock budget (360 s: on one CPU thread the per-token class accuracy
            passes 0.88 and colour 0.97 in about 5 minutes on 2,800 views).
        max_steps: optional step cap (None). batch_size: views per step (32).
        lr: AdamW learning rate (2e-3). weight_decay: 1e-3.
        val_fraction: views held out for the reported accuracies (0.1). seed: 0.
        log_every: steps between held-out evaluations (200).
    """

    max_seconds: float = 360.0
    max_steps: int | None = None
    batch_size: int = 32
    lr: float = 2e-3
    weight_decay: float = 1e-3
    val_fraction: float = 0.1
    seed: int = 0
    log_every: int = 200

    def __post_init__(self) -> None:
        if not (self.max_seconds > 0) or self.batch_size < 1 or not (self.lr > 0) or not (0 < self.val_fraction < 1):
            raise ConfigError(f"invalid VisionPretrainConfig: {self}")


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


def pretrain_vision_tower(model, pixel_values: torch.Tensor, class_labels: torch.Tensor, colour_labels: torch.Tensor,
                          n_classes: int, n_colours: int, config: VisionPretrainConfig = VisionPretrainConfig(),
                          progress: bool = True) -> VisionPretrainResult:
    """Train ``model``'s vision tower in place on per-token labels.

    ``pixel_values`` ``[N, crops, 3, S, S]`` (processor output), ``class_labels`` / ``colour_labels``
    ``[N, crops, tokens]`` int64 (``-100`` = no label). Returns the held-out accuracies.
    """
    from tqdm.auto import tqdm

    n = len(pixel_values)
    if n < 2 or class_labels.shape[:2] != pixel_values.shape[:2] or colour_labels.shape != class_labels.shape:
        raise ConfigError(f"vision pretraining needs >= 2 labelled views with matching shapes, got "
                          f"{tuple(pixel_values.shape)}, {tuple(class_labels.shape)}, {tuple(colour_labels.shape)}")
    tower = _tower(model)
    gen = torch.Generator().manual_seed(config.seed)
    perm = torch.randperm(n, generator=gen)
    n_val = max(1, int(round(n * config.val_fraction)))
    val, train = perm[:n_val], perm[n_val:]
    probe = nn.Linear(tower.config.hidden_size, n_classes + n_colours)
    params = [p for p in tower.parameters()] + list(probe.parameters())
    for p in params:
        p.requires_grad_(True)
    opt = torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay)

    def loss_and_acc(idx):
        z = probe(_features(model, tower, pixel_values[idx]))
        zc, zo = z[..., :n_classes].reshape(-1, n_classes), z[..., n_classes:].reshape(-1, n_colours)
        tc, to = class_labels[idx].reshape(-1), colour_labels[idx].reshape(-1)
        loss = nn.functional.cross_entropy(zc, tc, ignore_index=IGNORE) + nn.functional.cross_entropy(zo, to, ignore_index=IGNORE)
        k = tc != IGNORE
        return loss, (zc.argmax(1)[k] == tc[k]).float().mean(), (zo.argmax(1)[k] == to[k]).float().mean()

    @torch.no_grad()
    def evaluate(step: int, seconds: float) -> dict:
        tower.eval()
        rows = [loss_and_acc(val[s:s + 64]) for s in range(0, len(val), 64)]
        tower.train()
        loss, acc_c, acc_o = (float(np.mean([float(r[i]) for r in rows])) for i in range(3))
        return {"step": step, "seconds": round(seconds, 1), "val_loss": round(loss, 4),
                "class_accuracy": round(acc_c, 4), "colour_accuracy": round(acc_o, 4)}

    res = VisionPretrainResult()
    res.history.append(evaluate(0, 0.0))
    was = tower.training
    tower.train()
    t0 = time.perf_counter()
    bar = tqdm(total=int(config.max_seconds), desc="vision pretraining", unit="s", disable=not progress)
    done = False
    while not done:
        order = train[torch.randperm(len(train), generator=gen)]
        for s in range(0, len(order), config.batch_size):
            loss, _, _ = loss_and_acc(order[s:s + config.batch_size])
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
                done = True
                break
    bar.close()
    res.seconds = time.perf_counter() - t0
    if res.history[-1]["step"] != res.steps:
        res.history.append(evaluate(res.steps, res.seconds))
    for p in tower.parameters():
        p.requires_grad_(False)
    tower.train(was)
    return res


def pretrain_backbone_on_views(views, out_dir, backbone: str = "tiny", seed: int = 0,
                               config: VisionPretrainConfig = VisionPretrainConfig(), progress: bool = True) -> dict:
    """Pretrain ``backbone``'s vision tower on labelled ``views`` and ``save_pretrained`` model +
    processor into ``out_dir`` (with ``vision_pretrain.json``).

    ``views``: a sized iterable of views with ``rgb`` uint8 ``[H, W, 3]`` and ``class_map`` /
    ``colour_map`` ``[H, W]`` label indices, all of size ``views.image_hw``, into the vocabularies
    ``views.classes`` / ``views.colours``; ``views.describe()`` (a dict) goes into the record. Views
    are drawn while the backbone is already built (``torch.manual_seed(seed)`` first).
    Returns the JSON record (base, the views' description, seed, config, vocabularies, accuracies).
    """
    from tqdm.auto import tqdm

    from dearllava.models.vlm.backbone import build_backbone, resolve_backbone

    torch.manual_seed(seed)
    model, processor = build_backbone(backbone)
    h, w = views.image_hw
    xs, ys = token_centres(model.config, (h, w))
    pixels, cls, col = [], [], []
    bar = tqdm(total=len(views), desc="labelled views", unit="view", disable=not progress)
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
    result = pretrain_vision_tower(model, pv, torch.from_numpy(np.stack(cls)), torch.from_numpy(np.stack(col)),
                                   len(classes), len(colours), config, progress)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model.eval()
    model.save_pretrained(out)
    processor.save_pretrained(out)
    record = {"base": backbone, **views.describe(), "seed": seed, "config": asdict(config), "classes": list(classes),
              "colours": list(colours), "result": result.to_dict()}
    (out / "vision_pretrain.json").write_text(json.dumps(record, indent=2) + "\n")
    build = Path(resolve_backbone(backbone)) / "tiny_build.json"
    if build.is_file():  # still a tiny backbone (its sizes): keep the record
        shutil.copyfile(build, out / "tiny_build.json")
    return record
