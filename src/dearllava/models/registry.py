"""Load any saved planner by spec: ``iplanner:DIR``, ``vlm:DIR`` or a bare checkpoint ``DIR``.

A checkpoint folder holds ``config.json`` with ``{"planner": NAME, ...}``; a bare ``DIR`` is
dispatched on that name. Loaders are registered by name: a callable ``loader(dir, device) ->
nn.Module`` or a lazy ``"module.path:function"`` string, imported on first use (so loading an
iPlanner checkpoint never imports transformers). Add one with :func:`register_planner_loader`.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

import torch
from torch import nn

from dearllava.errors import CheckpointError
from dearllava.lazy import resolve_registered

Loader = Callable[[Path, str | torch.device], nn.Module]

PLANNER_LOADERS: dict[str, str | Loader] = {
    "iplanner": "dearllava.models.plannernet:load_plannernet",
    "vlm": "dearllava.models.vlm.planner:load_vlm_planner",
}


def register_planner_loader(name: str, loader: str | Loader) -> None:
    """Register ``loader`` (callable or ``"module:function"``) for checkpoints whose config says ``name``."""
    PLANNER_LOADERS[name] = loader


def _resolve(name: str) -> Loader:
    return resolve_registered(PLANNER_LOADERS, name)


def checkpoint_planner_name(directory: str | os.PathLike) -> str:
    """The ``"planner"`` field of ``DIR/config.json``."""
    cfg = Path(directory) / "config.json"
    if not cfg.is_file():
        raise CheckpointError(f"{cfg}: not a planner checkpoint (config.json missing)")
    try:
        with open(cfg, encoding="utf-8") as f:
            name = json.load(f).get("planner")
    except (json.JSONDecodeError, AttributeError) as exc:
        raise CheckpointError(f"{cfg}: invalid checkpoint config ({exc})") from None
    if not isinstance(name, str):
        raise CheckpointError(f"{cfg}: no \"planner\" field")
    return name


def parse_spec(spec: str | os.PathLike) -> tuple[str, Path]:
    """``"NAME:DIR"`` or ``"DIR"`` -> ``(planner name, dir)``; a bare dir is read from its config.json."""
    text = str(spec)
    name, sep, rest = text.partition(":")
    if sep and name in PLANNER_LOADERS:
        directory = Path(rest)
        found = checkpoint_planner_name(directory)
        if found != name:
            raise CheckpointError(f"{directory / 'config.json'}: checkpoint is a {found!r} planner, not {name!r}")
        return name, directory
    directory = Path(text)
    return checkpoint_planner_name(directory), directory


def load_planner_module(spec: str | os.PathLike, device: str | torch.device = "cpu") -> nn.Module:
    """The trainable ``nn.Module`` of a checkpoint spec (see module doc)."""
    name, directory = parse_spec(spec)
    return _resolve(name)(directory, device)


def load_planner(spec: str | os.PathLike, device: str | torch.device = "cpu"):
    """A :class:`dearllava.planning.Planner` for a checkpoint spec (``iplanner:DIR``, ``vlm:DIR``, ``DIR``)."""
    from dearllava.models.inference import ModulePlanner

    name, directory = parse_spec(spec)
    module = _resolve(name)(directory, device)
    return ModulePlanner(module, name=name, device=device)
