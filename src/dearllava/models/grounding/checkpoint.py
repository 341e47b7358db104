"""Grounding checkpoints: ``config.json`` + the peft adapter files of the ``grounding`` adapter.

Written by ``GroundingAdapter.save_pretrained`` (= :func:`save_grounding_checkpoint`), read by
``GroundingAdapter.from_pretrained`` (:mod:`.adapter`; = :func:`load_grounding_checkpoint` on a given
backbone); :func:`load_grounding_weights` loads a folder into an adapter the backbone already has
(the trainer's ``--resume``). Layout of ``<dir>``::

    config.json                {"planner": "grounding", "format_version": 1, "backbone": "tiny",
                                "adapter": {...}, ...}
    adapter_config.json        peft LoraConfig of the adapter
    adapter_model.safetensors  LoRA (and, with train_projector, the projector copy) weights
    position_code.safetensors  the adapter's image-wide position code (optional, :mod:`.position`)
    metrics.json               held-out metrics of the training run (optional)

The backbone is not stored: ``config.json["backbone"]`` names it for
``dearllava.models.vlm.backbone.build_backbone``. A training run folder (holding ``best/``
and ``last/``) may be given in place of its ``best/``. ``format_version`` is described in
:mod:`dearllava.models.pretrained`; folders written before it have none and load as version 1.
This module never imports :mod:`.adapter` (it imports this one).
"""

from __future__ import annotations

import json
from pathlib import Path

from dearllava.errors import CheckpointError
from dearllava.models.pretrained import FORMAT_KEY, format_version
from dearllava.models.vlm.adapters import GROUNDING_ADAPTER

CONFIG_FILE = "config.json"
#: Layout version of a grounding checkpoint folder (``config.json["format_version"]``).
FORMAT_VERSION = 1


def save_grounding_checkpoint(backbone, out_dir, extra: dict | None = None, adapter: str = GROUNDING_ADAPTER) -> Path:
    """Write ``adapter`` of the VLMBackbone and a ``config.json`` naming the backbone into ``out_dir``.

    ``extra``: more config.json keys (adapter config, training record); it cannot change the
    planner name or the format version.
    """
    out = Path(out_dir)
    backbone.save_lora(adapter, out)
    cfg = {"planner": "grounding", FORMAT_KEY: FORMAT_VERSION, "adapter_name": adapter, "backbone": backbone.name}
    cfg.update({k: v for k, v in (extra or {}).items() if k not in ("planner", FORMAT_KEY)})
    from dearllava.models.grounding.position import POSITION_FILE, position_code

    code = position_code(backbone, adapter)
    if code is not None:
        from safetensors.torch import save_file

        save_file({k: v.detach().cpu().contiguous() for k, v in code.state_dict().items()}, str(out / POSITION_FILE))
        cfg["position_code"] = code.config.to_dict()
    elif (out / POSITION_FILE).exists():
        (out / POSITION_FILE).unlink()
    (out / CONFIG_FILE).write_text(json.dumps(cfg, indent=2) + "\n")
    return out


def resolve_grounding_dir(ckpt_dir) -> Path:
    """``ckpt_dir`` itself, or ``ckpt_dir/best`` when given a training run folder without a config.json."""
    ckpt = Path(ckpt_dir)
    if not (ckpt / CONFIG_FILE).is_file() and (ckpt / "best" / CONFIG_FILE).is_file():
        return ckpt / "best"
    return ckpt


def read_grounding_config(ckpt_dir) -> dict:
    """``config.json`` of a grounding checkpoint; :class:`CheckpointError` naming the adapter otherwise."""
    ckpt = resolve_grounding_dir(ckpt_dir)
    path = ckpt / CONFIG_FILE
    if not path.is_file():
        raise CheckpointError(
            f"{ckpt}: adapter 'grounding' missing (no {CONFIG_FILE}; train one with `dearllava train --planner grounding`)"
        )
    try:
        cfg = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"{path}: invalid JSON ({exc.msg})") from None
    if not isinstance(cfg, dict) or cfg.get("planner") != "grounding":
        found = cfg.get("planner") if isinstance(cfg, dict) else None
        raise CheckpointError(f"{path}: adapter 'grounding' missing (checkpoint is {found!r})")
    format_version(cfg, path, FORMAT_VERSION)
    if not (ckpt / "adapter_config.json").is_file() or not (ckpt / "adapter_model.safetensors").is_file():
        raise CheckpointError(f"{ckpt}: adapter 'grounding' missing (adapter_config.json / adapter_model.safetensors)")
    return cfg


def check_grounding_files(ckpt_dir) -> dict:
    """Read the config and open the headers of the checkpoint's safetensors files (cheap): a missing,
    truncated or corrupt file raises :class:`CheckpointError` naming it, before any backbone is
    loaded. Returns the config."""
    from dearllava.models.grounding.position import POSITION_FILE
    from dearllava.safeio import check_safetensors

    ckpt_dir = resolve_grounding_dir(ckpt_dir)
    cfg = read_grounding_config(ckpt_dir)
    check_safetensors(ckpt_dir / "adapter_model.safetensors", what="grounding adapter")
    if "position_code" in cfg and (ckpt_dir / POSITION_FILE).is_file():
        check_safetensors(ckpt_dir / POSITION_FILE, what="grounding position code")
    return cfg


def same_backbone(want: str, have: str) -> bool:
    """Whether two backbone names mean the same backbone: equal names, or names (aliases, relative or
    absolute folders) that resolve to the same existing folder."""
    if want == have:
        return True
    from dearllava.models.vlm.backbone import resolve_backbone

    try:
        a, b = Path(resolve_backbone(want)), Path(resolve_backbone(have))
    except CheckpointError:  # a missing built-in backbone: the names alone decide
        return False
    return a.is_dir() and b.is_dir() and a.resolve() == b.resolve()


def _check_backbone(ckpt_dir, want: str | None, have: str) -> None:
    if want is not None and not same_backbone(want, have):
        raise CheckpointError(f"{ckpt_dir}: grounding adapter trained on backbone {want!r}, not {have!r}")


def load_grounding_checkpoint(backbone, ckpt_dir, adapter: str = GROUNDING_ADAPTER) -> dict:
    """Load the checkpoint's adapter into the VLMBackbone as ``adapter``; returns its config.json.

    Raises :class:`CheckpointError` if the checkpoint's backbone differs from ``backbone.name``.
    """
    from dearllava.safeio import load_safetensors

    ckpt_dir = resolve_grounding_dir(ckpt_dir)
    cfg = check_grounding_files(ckpt_dir)
    _check_backbone(ckpt_dir, cfg.get("backbone"), backbone.name)
    backbone.load_lora(adapter, ckpt_dir)
    if "position_code" in cfg:
        from dearllava.models.grounding.position import (
            POSITION_FILE,
            PositionCodeConfig,
            attach_position_code,
        )

        path = ckpt_dir / POSITION_FILE
        if not path.is_file():
            raise CheckpointError(f"{ckpt_dir}: config.json names a position code but {POSITION_FILE} is missing")
        module = attach_position_code(backbone, adapter, PositionCodeConfig(**cfg["position_code"]))
        try:
            module.load_state_dict(load_safetensors(path, device=str(next(module.parameters()).device),
                                                    what="grounding position code"))
        except RuntimeError as exc:
            raise CheckpointError(f"{path}: does not fit the position code ({exc})") from None
    return cfg


def load_grounding_weights(backbone, ckpt_dir, adapter: str = GROUNDING_ADAPTER) -> dict:
    """Load the checkpoint's weights into ``adapter``, which ``backbone`` already has (same
    configuration), in place: the parameter objects stay the same (an optimizer built on them keeps
    working). Used to resume training. Returns the checkpoint's config.json.

    Raises :class:`CheckpointError` for a missing/corrupt folder, another backbone, or weights that
    do not fit the adapter (e.g. trained with other adapter options).
    """
    from peft.utils import set_peft_model_state_dict

    from dearllava.safeio import load_safetensors

    ckpt_dir = resolve_grounding_dir(ckpt_dir)
    cfg = check_grounding_files(ckpt_dir)
    _check_backbone(ckpt_dir, cfg.get("backbone"), backbone.name)
    if adapter not in backbone.adapters:
        raise CheckpointError(f"no adapter {adapter!r} on this backbone to load {ckpt_dir} into")
    state = load_safetensors(ckpt_dir / "adapter_model.safetensors", what="grounding adapter")
    result = set_peft_model_state_dict(backbone.peft, state, adapter_name=adapter)
    missing = [k for k in result.missing_keys if f".{adapter}." in k and "grounding_position" not in k]
    if result.unexpected_keys or missing:
        raise CheckpointError(f"{ckpt_dir}: weights do not fit adapter {adapter!r} "
                              f"(missing {missing[:3]}, unexpected {list(result.unexpected_keys)[:3]})")
    from dearllava.models.grounding.position import POSITION_FILE, position_code

    code = position_code(backbone, adapter)
    if (code is None) != ("position_code" not in cfg):
        raise CheckpointError(f"{ckpt_dir}: position code {'missing' if code is not None else 'unexpected'} "
                              "for this adapter")
    if code is not None:
        try:
            code.load_state_dict(load_safetensors(ckpt_dir / POSITION_FILE, device=str(next(code.parameters()).device),
                                                  what="grounding position code"))
        except RuntimeError as exc:
            raise CheckpointError(f"{ckpt_dir / POSITION_FILE}: does not fit the position code ({exc})") from None
    return cfg
