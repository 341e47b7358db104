"""Build a trainable planner model by name: ``build_planner_model("iplanner", options)``.

Builders are registered by planner name as callables ``builder(options: dict, dataset) -> nn.Module``
or lazy ``"module.path:function"`` strings (the VLM planner is imported only when asked for, so
training PlannerNet never imports transformers). The CLI passes ``vars(args)`` as ``options``;
a builder picks the keys it knows. ``dataset`` is the training :class:`PlannerDataset` (for the
image size); it may be None.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from torch import nn

from dearllava.errors import ConfigError, echo
from dearllava.lazy import resolve_registered

Builder = Callable[[Mapping[str, Any], Any], nn.Module]


PLANNER_MODALITIES: dict[str, tuple[str, ...]] = {"iplanner": ("depth", "both")}
"""Dataset modalities each planner can train on (a planner not listed takes any). PlannerNet plans
from the depth image only, so its items must carry depth."""


def check_planner_modality(planner: str, modality: str | None) -> None:
    """Raise :class:`ConfigError` when ``planner`` cannot train on items of ``modality``
    (``dearllava train --planner iplanner --modality rgb``), before any data is read."""
    allowed = PLANNER_MODALITIES.get(planner)
    if modality is not None and allowed is not None and modality not in allowed:
        raise ConfigError(f"--planner {planner} plans from depth (PlannerNet has no RGB input): --modality must be "
                          f"{' or '.join(allowed)}, got {echo(modality)}")


def build_iplanner(options: Mapping[str, Any], dataset=None) -> nn.Module:
    """PlannerNet for the dataset's image size (or ``options["image_size"]``); its items must carry
    depth (:func:`check_planner_modality`)."""
    from dearllava.models.plannernet import PlannerNet, PlannerNetConfig

    config = getattr(dataset, "config", None)
    check_planner_modality("iplanner", getattr(config, "modality", None) or options.get("modality"))

    size = options.get("image_size") or (dataset.image_size if dataset is not None else None)
    kwargs = {}
    if size is not None:
        kwargs["image_size"] = tuple(size)
    for key in ("goal_channels", "num_keypoints", "spline_step", "max_depth"):
        if options.get(key) is not None:
            kwargs[key] = options[key]
    return PlannerNet(PlannerNetConfig(**kwargs))


MODEL_BUILDERS: dict[str, str | Builder] = {
    "iplanner": build_iplanner,
    "vlm": "dearllava.models.vlm:build_vlm_planner",
}


def register_model_builder(name: str, builder: str | Builder) -> None:
    """Register a builder (callable or ``"module:function"``) for ``dearllava train --planner NAME``."""
    MODEL_BUILDERS[name] = builder


def build_planner_model(name: str, options: Mapping[str, Any] | None = None, dataset=None) -> nn.Module:
    """A freshly initialised trainable planner ``name`` (see module doc)."""
    builder = resolve_registered(MODEL_BUILDERS, name)
    return builder(dict(options or {}), dataset)
