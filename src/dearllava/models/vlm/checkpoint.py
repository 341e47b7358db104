"""VLM planner checkpoints: only what was trained, plus a config naming the base model.

Folder layout (``VLMPlanner.save_pretrained`` = ``save_vlm_checkpoint``)::

    config.json              {"planner": "vlm", "format_version": 1, "backbone": "tiny" | HF name | path,
                              "config": VLMPlannerConfig fields, "hidden_size", "goal_token",
                              "goal_token_id", "parameter_counts", ...}
    adapter/                 the "planning" LoRA in peft's save_pretrained layout
                             (adapter_config.json + adapter_model.safetensors)
    head.safetensors         trajectory head
    goal.safetensors         <goal> token embedding (+ goal projection for goal_encoding=embedding)

Loading (``VLMPlanner.from_pretrained``, alias :func:`dearllava.models.vlm.planner.load_vlm_planner`) =
base backbone from its name + ``<goal>`` token + adapter + head. This module holds the folder format
only and never imports the planner (the planner imports it).

``format_version`` is described in :mod:`dearllava.models.pretrained`. Folders written before it
hold ``"format": 1`` instead and load as version 1.
A tiny checkpoint is ~3 MB (mostly the head); a 7B one ~70 MB (12.6 M LoRA + 4.9 M head parameters in float32).
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from dearllava.errors import CheckpointError
from dearllava.models.pretrained import FORMAT_KEY, format_version
from dearllava.models.vlm.adapters import PLANNING_ADAPTER

#: Layout version of a VLM planner checkpoint folder (``config.json["format_version"]``).
FORMAT_VERSION = 1
#: The key that held the version before ``format_version`` (read, never written).
LEGACY_FORMAT_KEY = "format"
ADAPTER_DIR = "adapter"
HEAD_FILE = "head.safetensors"
GOAL_FILE = "goal.safetensors"


def _cpu(state: dict) -> dict:
    return {k: v.detach().to("cpu", torch.float32).contiguous() for k, v in state.items()}


def save_vlm_checkpoint(planner, directory: str | Path) -> Path:
    """Write ``planner``'s trained parts into ``directory`` (created); returns it."""
    from safetensors.torch import save_file

    from dearllava.models.vlm.prompt import GOAL_TOKEN

    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    planner.backbone.save_lora(PLANNING_ADAPTER, out / ADAPTER_DIR)
    save_file(_cpu(planner.head.state_dict()), str(out / HEAD_FILE))
    save_file(_cpu(planner.goal_encoder.state_dict()), str(out / GOAL_FILE))
    cfg = {
        "planner": "vlm",
        FORMAT_KEY: FORMAT_VERSION,
        "backbone": planner.config.backbone,
        "config": planner.config.to_dict(),
        "hidden_size": planner.hidden_size,
        "goal_token": GOAL_TOKEN,
        "goal_token_id": int(planner.goal_token_id),
        "adapter": PLANNING_ADAPTER,
        "parameter_counts": planner.parameter_counts(),
    }
    (out / "config.json").write_text(json.dumps(cfg, indent=2) + "\n")
    return out


def read_vlm_config(directory: str | Path) -> dict:
    """``config.json`` of a VLM checkpoint (checked: planner name, format version, files present)."""
    d = Path(directory)
    path = d / "config.json"
    if not path.is_file():
        raise CheckpointError(f"{path}: missing (not a VLM planner checkpoint)")
    try:
        cfg = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"{path}: invalid JSON ({exc})") from None
    if not isinstance(cfg, dict) or cfg.get("planner") != "vlm":
        found = cfg.get("planner") if isinstance(cfg, dict) else None
        raise CheckpointError(f"{path}: planner is {found!r}, not 'vlm'")
    format_version(cfg, path, FORMAT_VERSION, legacy_key=LEGACY_FORMAT_KEY)
    for name in (HEAD_FILE, GOAL_FILE, f"{ADAPTER_DIR}/adapter_model.safetensors"):
        if not (d / name).is_file():
            raise CheckpointError(f"{d / name}: missing from the VLM checkpoint")
    return cfg


def _load_module(module, path: Path, grow=None) -> None:
    """Load ``path`` into ``module`` (the same tensors and shapes, else ``CheckpointError``); ``grow`` maps the
    saved state to the module's first (``--init-from`` a smaller head: :meth:`TrajectoryHead.grow_hypotheses`)."""
    from dearllava.safeio import load_safetensors

    state = load_safetensors(path, what="VLM planner weights")
    if grow is not None:
        state = grow(state)
    ref = module.state_dict()
    if set(state) != set(ref):
        raise CheckpointError(f"{path}: tensors {sorted(state)} do not match the model's {sorted(ref)}")
    for k, v in state.items():
        if v.shape != ref[k].shape:
            raise CheckpointError(
                f"{path}: {k} has shape {tuple(v.shape)}, the model expects {tuple(ref[k].shape)}"
            )
    module.load_state_dict({k: v.to(ref[k].dtype) for k, v in state.items()})


def _check_goal_token(planner, cfg: dict, directory: Path) -> None:
    if int(cfg.get("goal_token_id", planner.goal_token_id)) != int(planner.goal_token_id):
        raise CheckpointError(
            f"{directory}: <goal> was token {cfg.get('goal_token_id')} when trained, "
            f"{planner.goal_token_id} in this backbone's tokenizer"
        )


def _lora_hint(planner, cfg: dict) -> str:
    """Which LoRA option the checkpoint was trained with and the planner lacks ("" if none differs)."""
    have = getattr(planner, "config", None)
    hints = []
    for key, flag in (("vision_lora_targets", "--vision-lora-targets"), ("lora_targets", "--lora-targets")):
        saved = (cfg.get("config") or {}).get(key) or []
        mine = list(getattr(have, key, ()) or ())
        missing = [t for t in saved if t not in mine]
        if missing:
            hints.append(f"{flag} {','.join(saved)}")
    return f" (the checkpoint was trained with {' and '.join(hints)}: give the same)" if hints else ""


def load_vlm_weights(planner, directory: str | Path) -> list[str]:
    """Load a checkpoint's adapter, head and goal encoder into an existing ``planner`` (same config).

    The planner may carry LoRA on *more* projections than the checkpoint (``--lora-targets
    q,k,v,o,gate,up,down`` from a ``q,k,v`` run, ``--init-from``): those modules keep their fresh
    initialisation, whose ``lora_B`` is zero, so the planner starts driving exactly as the
    checkpoint. Returns the names of such grown modules. A head with several candidate plans
    (``--head-hypotheses``) loads a one-plan head's weights the same way: every candidate starts
    from its plan and the choice from candidate 0 (:meth:`TrajectoryHead.grow_hypotheses`). A module the checkpoint has only in part,
    or a grown one whose ``lora_B`` is not zero, is a :class:`CheckpointError`."""
    from peft import set_peft_model_state_dict

    from dearllava.safeio import load_safetensors

    d = Path(directory)
    cfg = read_vlm_config(d)
    _check_goal_token(planner, cfg, d)
    state = load_safetensors(d / ADAPTER_DIR / "adapter_model.safetensors", what="LoRA adapter")
    result = set_peft_model_state_dict(planner.backbone.peft, state, adapter_name=PLANNING_ADAPTER)
    unexpected = getattr(result, "unexpected_keys", [])
    if unexpected:
        raise CheckpointError(f"{d / ADAPTER_DIR}: adapter tensors not in the model: {unexpected[:3]}..."
                              + _lora_hint(planner, cfg))
    grown = _grown_lora_modules(planner, getattr(result, "missing_keys", []), d)
    saved_h = int((cfg.get("config") or {}).get("head_hypotheses", 1))
    mine_h = int(getattr(getattr(planner, "config", None), "head_hypotheses", 1))
    if saved_h != mine_h and saved_h != 1:
        raise CheckpointError(f"{d}: its head proposes {saved_h} candidate plans, this planner's {mine_h} "
                              f"(give --head-hypotheses {saved_h})")
    _load_module(planner.head, d / HEAD_FILE, grow=getattr(planner.head, "grow_hypotheses", None))
    _load_module(planner.goal_encoder, d / GOAL_FILE)
    return grown


def _grown_lora_modules(planner, missing_keys, d: Path) -> list[str]:
    """The planning-LoRA modules absent from the checkpoint (see :func:`load_vlm_weights`)."""
    tag = f".{PLANNING_ADAPTER}."
    parts: dict[str, set[str]] = {}
    for key in missing_keys:
        for part in ("lora_A", "lora_B"):
            if f".{part}{tag}" in key:
                parts.setdefault(key.split(f".{part}{tag}")[0], set()).add(part)
    params = dict(planner.backbone.peft.named_parameters())
    for module, have in sorted(parts.items()):
        if have != {"lora_A", "lora_B"}:
            raise CheckpointError(f"{d / ADAPTER_DIR}: the checkpoint holds only "
                                  f"{sorted({'lora_A', 'lora_B'} - have)} of {module}")
        b = params.get(f"{module}.lora_B{tag}weight")
        if b is None or bool(b.detach().abs().max() > 0):
            raise CheckpointError(f"{d / ADAPTER_DIR}: {module} is not in the checkpoint and its fresh LoRA is not "
                                  "zero: the planner would not start as the checkpoint drives")
    return sorted(parts)


def check_vlm_files(directory: str | Path) -> None:
    """Check the checkpoint's safetensors files (missing, truncated, corrupt -> ``CheckpointError``
    naming the file) without loading them: a bad file fails before the backbone is loaded."""
    from dearllava.safeio import check_safetensors

    d = Path(directory)
    for name in (HEAD_FILE, GOAL_FILE):
        check_safetensors(d / name, what="VLM planner weights")
    check_safetensors(d / ADAPTER_DIR / "adapter_model.safetensors", what="LoRA adapter")


def load_vlm_parts(planner, directory: str | Path, cfg: dict) -> None:
    """Load a checkpoint's saved ``planning`` adapter (as a new adapter of ``planner.backbone``), head
    and goal encoder into a planner built with ``new_adapter=False`` from ``cfg`` (its config.json)."""
    d = Path(directory)
    _check_goal_token(planner, cfg, d)
    planner.backbone.load_lora(PLANNING_ADAPTER, d / ADAPTER_DIR)
    _load_module(planner.head, d / HEAD_FILE)
    _load_module(planner.goal_encoder, d / GOAL_FILE)
