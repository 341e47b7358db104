"""Vision-language backbones through transformers, and the LoRA-adapter wrapper around them.

:func:`build_backbone` loads ``(model, processor)`` for

* ``"tiny"``: the built-in random-init LLaVA-NeXT shipped as package data (:mod:`.tiny`);
* an alias from :data:`BACKBONE_ALIASES` (``"llava-v1.6-vicuna-7b"`` ->
  ``llava-hf/llava-v1.6-vicuna-7b-hf``, the paper's backbone);
* any Hugging Face model name or local folder of an image-text-to-text model.

Tested here (CPU, random weights): the ``tiny`` LLaVA-NeXT (CLIP + Llama). The 7B architecture
is built on the meta device for parameter counts (:mod:`.params`). Other LLaVA-NeXT checkpoints
(``llava-hf/llava-v1.6-mistral-7b-hf``, ``llava-hf/llava-v1.6-34b-hf``) go through the same class
and are expected to work but are untested here (no weights offline). Other families are loaded with
``AutoModelForImageTextToText``; :class:`VLMBackbone` only relies on ``model.model(inputs_embeds=...,
pixel_values=..., attention_mask=...)`` returning ``last_hidden_state`` and on a language model
sub-module named ``language_model``/``text_model``, but nothing outside LLaVA-NeXT is tested.

:class:`VLMBackbone` owns the frozen base model and one ``peft.PeftModel`` holding named LoRA
adapters (``planning`` here, ``grounding`` from the grounding adapter) on the same weights.
"""

from __future__ import annotations

import functools
import importlib.util
import logging
import os
import re
import socket
import threading
import urllib.parse
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import nn

from dearllava.errors import CheckpointError, ConfigError
from dearllava.models.vlm.config import (
    DTYPES,
    LORA_TARGET_NAMES,
    VISION_TARGET_NAMES,
    check_dtype,
    check_quantization,
)
from dearllava.models.vlm.tiny import TINY_BACKBONES, tiny_backbone_asset_dir

log = logging.getLogger(__name__)

#: Short names accepted wherever a backbone is named (CLI ``--backbone``, checkpoint configs).
BACKBONE_ALIASES: dict[str, str] = {
    "llava-v1.6-vicuna-7b": "llava-hf/llava-v1.6-vicuna-7b-hf",
    "llava-v1.6-vicuna-13b": "llava-hf/llava-v1.6-vicuna-13b-hf",
    "llava-v1.6-mistral-7b": "llava-hf/llava-v1.6-mistral-7b-hf",
}

_DTYPES = {name: getattr(torch, name) for name in DTYPES}


def resolve_dtype(dtype: str | torch.dtype) -> torch.dtype:
    """``"float32" | "bfloat16" | "float16"`` (or a torch dtype) -> torch dtype."""
    if isinstance(dtype, torch.dtype):
        return dtype
    check_dtype(dtype)
    return _DTYPES[dtype]


def resolve_backbone(name_or_path: str) -> str:
    """Backbone name -> what ``from_pretrained`` gets: the tiny asset folder, an alias target, or as is."""
    if name_or_path in TINY_BACKBONES:
        path = tiny_backbone_asset_dir(name_or_path)
        if not (path / "config.json").is_file():
            how = TINY_BACKBONES[name_or_path][1].format(path=path)
            raise CheckpointError(f"the {name_or_path} backbone is missing at {path}; regenerate it with `{how}`")
        return str(path)
    return BACKBONE_ALIASES.get(name_or_path, name_or_path)


def is_tiny_backbone(name_or_path: str) -> bool:
    """True for the built-in tiny backbones (``TINY_BACKBONES``) and folders built from them
    (they carry ``tiny_build.json``): the tiny-scale training defaults apply to these."""
    if name_or_path in TINY_BACKBONES:
        return True
    return (Path(str(name_or_path)) / "tiny_build.json").is_file()


_TRUE = {"1", "on", "yes", "true"}


def _hub_offline_flag() -> str | None:
    """The environment variable that puts the Hugging Face hub offline, if one is set."""
    for var in ("HF_HUB_OFFLINE", "TRANSFORMERS_OFFLINE"):
        if os.environ.get(var, "").strip().lower() in _TRUE:
            return var
    return None


def _in_hub_cache(repo_id: str) -> bool:
    """True if ``repo_id``'s ``config.json`` is in the local Hugging Face cache (no network)."""
    try:
        from huggingface_hub import try_to_load_from_cache

        return isinstance(try_to_load_from_cache(repo_id, "config.json"), str)
    except Exception:  # noqa: BLE001 - invalid repo id, no huggingface_hub: not cached
        return False


@functools.lru_cache(maxsize=4)
def _hub_reachable(timeout_s: float = 3.0) -> bool:
    """Whether a TCP connection to the hub's endpoint (``HF_ENDPOINT``) opens within ``timeout_s``
    (name resolution included: it runs in a thread, so an unresolvable host cannot stall)."""
    endpoint = os.environ.get("HF_ENDPOINT", "https://huggingface.co")
    parsed = urllib.parse.urlparse(endpoint)
    host = parsed.hostname or "huggingface.co"
    port = parsed.port or (80 if parsed.scheme == "http" else 443)
    ok: list[bool] = []

    def probe() -> None:
        try:
            with socket.create_connection((host, port), timeout=timeout_s):
                ok.append(True)
        except OSError:
            ok.append(False)

    t = threading.Thread(target=probe, daemon=True)
    t.start()
    t.join(timeout_s + 0.5)
    return bool(ok and ok[0])


def ensure_backbone_available(name_or_path: str) -> str:
    """:func:`resolve_backbone`, then, for a hub name that is not in the local cache, fail at once
    (instead of ~30 s of hub retries) when ``HF_HUB_OFFLINE`` is set or the hub is unreachable,
    naming the model and how to provide it locally. Returns what ``from_pretrained`` gets."""
    source = resolve_backbone(name_or_path)
    if Path(source).exists() or _in_hub_cache(source):
        return source
    flag = _hub_offline_flag()
    if flag is None and _hub_reachable():
        return source
    why = f"{flag} is set" if flag else "the Hugging Face hub cannot be reached (no network)"
    shown = repr(name_or_path) + (f" ({source})" if source != name_or_path else "")
    raise CheckpointError(
        f"backbone {shown} is not a local folder nor in the Hugging Face cache, and {why}: download it where "
        f"there is network (`huggingface-cli download {source} --local-dir DIR`) and pass the folder "
        f"(--backbone DIR, or \"backbone\": \"DIR\" in the checkpoint's config.json), or fill the cache (HF_HOME)"
    )


def _quantization_config(quantization: str | None, dtype: torch.dtype):
    if quantization is None:
        return None
    check_quantization(quantization)
    if importlib.util.find_spec("bitsandbytes") is None:
        raise ConfigError(
            f"{quantization} quantization needs the bitsandbytes package, which is not installed: "
            f"pip install 'dearllava[quant]' (its CPU backend runs the tiny backbone; the 7B needs a CUDA GPU)"
        )
    from transformers import BitsAndBytesConfig

    # The vision tower and projector stay unquantised: they are small and kept bit-identical.
    # transformers 5 matches these from the start of the module name (or as a suffix): the
    # "model."-prefixed forms are what it needs, the short ones what earlier versions matched.
    skip = ["model.vision_tower", "model.multi_modal_projector", "vision_tower", "multi_modal_projector", "lm_head"]
    if quantization == "4bit":
        return BitsAndBytesConfig(
            load_in_4bit=True,
            bnb_4bit_quant_type="nf4",
            bnb_4bit_compute_dtype=dtype,
            bnb_4bit_use_double_quant=True,
            llm_int8_skip_modules=skip,
        )
    return BitsAndBytesConfig(load_in_8bit=True, llm_int8_skip_modules=skip)


def build_backbone(
    name_or_path: str,
    dtype: str | torch.dtype = "float32",
    device_map: str | dict | None = None,
    quantization: str | None = None,
):
    """Load a vision-language backbone and its processor through transformers.

    Args:
        name_or_path: ``"tiny"``, an alias of :data:`BACKBONE_ALIASES`, a Hugging Face name or a folder.
        dtype: weight dtype of the backbone (``"bfloat16"`` on GPU for 7B models).
        device_map: passed to ``from_pretrained`` (``"auto"``, ``{"": 0}``, ...); None = CPU.
        quantization: None, ``"4bit"`` (NF4, bitsandbytes) or ``"8bit"``; needs bitsandbytes.

    Returns:
        ``(model, processor)``: a ``LlavaNextForConditionalGeneration`` (or the model class of
        ``AutoModelForImageTextToText`` for other families) in eval mode, and its ``AutoProcessor``.
    """
    torch_dtype = resolve_dtype(dtype)
    source = ensure_backbone_available(name_or_path)  # offline and not cached: fail now, not after retries
    from transformers import (
        AutoConfig,
        AutoModelForImageTextToText,
        AutoProcessor,
        LlavaNextForConditionalGeneration,
    )

    try:
        config = AutoConfig.from_pretrained(source)
    except OSError as exc:
        raise CheckpointError(f"cannot load backbone {name_or_path!r} ({source}): {exc}") from exc
    kwargs = {"dtype": torch_dtype}
    if device_map is not None:
        kwargs["device_map"] = device_map
    qconfig = _quantization_config(quantization, torch_dtype)
    if qconfig is not None:
        kwargs["quantization_config"] = qconfig
    cls = (
        LlavaNextForConditionalGeneration
        if config.model_type == "llava_next"
        else AutoModelForImageTextToText
    )
    model = cls.from_pretrained(source, **kwargs)
    if qconfig is not None:
        keep_4bit_trainable_on_cpu(model)
    processor = AutoProcessor.from_pretrained(source)
    model.eval()
    return model, processor


def keep_4bit_trainable_on_cpu(model: nn.Module) -> int:
    """Stop bitsandbytes' 4-bit layers from repacking their weights for CPU inference; returns how many.

    On a CPU with AVX512-BF16, ``bnb.nn.Linear4bit`` converts its weight on the first eval-mode,
    no-grad forward pass (e.g. the planner's pooling initialisation) to a packed layout whose kernel
    (``gemv_4bit``) has no backward: no gradient flows back through the frozen base any more, and
    every LoRA gradient of the tiny planner came out zero (bitsandbytes 0.50.2). Without the repacking
    the layers use the dequantise-and-matmul path, which is differentiable (no effect on a GPU).
    """
    n = 0
    for module in model.modules():
        if hasattr(module, "support_avx512bf16_for_cpu"):
            module.support_avx512bf16_for_cpu = False
            n += 1
    return n


def language_model_prefix(model: nn.Module) -> str:
    """Dotted module name of the language model inside an image-text-to-text model.

    ``"model.language_model"`` for LLaVA-NeXT in transformers 5. Used to restrict LoRA targets.
    """
    inner = getattr(model, "model", model)
    for attr in ("language_model", "text_model"):
        lm = getattr(inner, attr, None)
        if isinstance(lm, nn.Module):
            for name, module in model.named_modules():
                if module is lm:
                    return name
    raise ConfigError(f"cannot find the language model inside {type(model).__name__}")


def vision_tower_prefix(model: nn.Module) -> str:
    """Dotted module name of the vision tower (``"model.vision_tower"`` for LLaVA-NeXT)."""
    inner = getattr(model, "model", model)
    for attr in ("vision_tower", "vision_model", "visual"):
        vt = getattr(inner, attr, None)
        if isinstance(vt, nn.Module):
            for name, module in model.named_modules():
                if module is vt:
                    return name
    raise ConfigError(f"cannot find the vision tower inside {type(model).__name__}")


def lora_target_regex(model: nn.Module, targets: Sequence[str]) -> str:
    """peft ``target_modules`` regex matching only the language model's projections in ``targets``.

    ``targets`` are short names (``q, k, v, o, gate, up, down``) or full module names (``q_proj``).
    peft full-matches the regex against module names, so the CLIP tower (whose attention also has
    ``q_proj``/``k_proj``/``v_proj``) is excluded by the language-model prefix.
    """
    if not targets:
        raise ConfigError("LoRA needs at least one target projection")
    names = []
    for t in targets:
        t = t.strip()
        names.append(LORA_TARGET_NAMES.get(t, t))
    prefix = re.escape(language_model_prefix(model))
    return rf"(.*\.)?{prefix}\..*\.({'|'.join(re.escape(n) for n in names)})"


def vision_feature_layers(model) -> list[int]:
    """Indices of the vision encoder layers whose output reaches the projector.

    LLaVA-NeXT reads ``hidden_states[vision_feature_layer]`` of the tower (index 0 = embeddings,
    ``i`` = output of layer ``i - 1``; negative from the end, or a list of such indices).
    """
    cfg = model.config
    n = int(cfg.vision_config.num_hidden_layers)
    sel = cfg.vision_feature_layer
    sel = [sel] if isinstance(sel, int) else list(sel)
    deepest = max(s if s >= 0 else n + 1 + s for s in sel)
    return list(range(deepest))


def vision_lora_regex(model, targets) -> str:
    """peft regex for the vision-tower LoRA: ``targets`` (keys of :data:`VISION_TARGET_NAMES`) in the
    encoder layers that feed the selected features. Raises :class:`ConfigError` if nothing matches."""
    unknown = [t for t in targets if t not in VISION_TARGET_NAMES]
    if unknown or not targets:
        raise ConfigError(f"vision LoRA targets must be among {sorted(VISION_TARGET_NAMES)}, got {list(targets)}")
    layers = vision_feature_layers(model)
    if not layers:
        raise ConfigError("the vision features are the raw embeddings: no encoder layer to adapt")
    prefix = re.escape(vision_tower_prefix(model))
    paths = "|".join(re.escape(VISION_TARGET_NAMES[t]) for t in targets)
    regex = rf"(.*\.)?{prefix}\.(.*\.)?layers\.({'|'.join(map(str, layers))})\.({paths})"
    if not any(re.fullmatch(regex, name) for name, _ in model.named_modules()):
        raise ConfigError(f"no vision-tower module matches {regex!r} (not a CLIP-style tower?)")
    return regex


@dataclass
class LoraSpec:
    """A LoRA adapter (defaults: the paper's planning adapter).

    Attributes:
        r: rank (16). alpha: scaling numerator, scale = alpha / r (32). dropout: on the adapter input (0.05).
        targets: projections of the language model (``("q", "k", "v")``; options ``o``, ``gate``,
            ``up``, ``down``).
        vision_targets: projections of the vision tower's feature layers that carry LoRA too
            (:func:`vision_lora_regex`; empty: none, the paper's planner).
        extra_regex: further modules (a peft regex) that carry LoRA.
    """

    r: int = 16
    alpha: int = 32
    dropout: float = 0.05
    targets: tuple[str, ...] = ("q", "k", "v")
    vision_targets: tuple[str, ...] = ()
    extra_regex: str | None = None
    extra: dict = field(default_factory=dict)

    def to_peft(self, model: nn.Module):
        from peft import LoraConfig

        if self.r < 1:
            raise ConfigError(f"LoRA rank must be >= 1, got {self.r}")
        regex = lora_target_regex(model, self.targets)
        if self.vision_targets:
            regex = f"(?:{regex})|(?:{vision_lora_regex(model, self.vision_targets)})"
        if self.extra_regex:
            regex = f"(?:{regex})|(?:{self.extra_regex})"
        return LoraConfig(
            r=self.r,
            lora_alpha=self.alpha,
            lora_dropout=self.dropout,
            target_modules=regex,
            bias="none",
            **self.extra,
        )


class VLMBackbone(nn.Module):
    """A frozen vision-language model with named LoRA adapters (one ``peft.PeftModel``).

    * :meth:`add_lora` / :meth:`load_lora` add an adapter (the first one wraps the model in a
      ``PeftModel``, later ones call ``add_adapter``/``load_adapter`` on it);
    * :meth:`use` activates one adapter (``set_adapter``), makes only its language-model weights
      trainable and switches off any adapter layer inside the vision tower;
    * :meth:`hidden_states` runs one multimodal forward pass and returns the last hidden states.

    Base weights never require grad. ``model`` is always the underlying transformers model.
    """

    def __init__(self, model: nn.Module, processor, name: str):
        super().__init__()
        self.name = name
        self.processor = processor
        for p in model.parameters():
            p.requires_grad_(False)
        self.model = model  # the transformers model (LoRA layers are injected into it in place)
        self.peft = None  # peft.PeftModel once an adapter exists (not registered twice as a submodule)
        self.active: str | None = None
        self._vision_prefix = vision_tower_prefix(model)

    @classmethod
    def from_name(cls, name_or_path: str, dtype="float32", device_map=None, quantization=None) -> VLMBackbone:
        """:func:`build_backbone` + wrap."""
        model, processor = build_backbone(
            name_or_path, dtype=dtype, device_map=device_map, quantization=quantization
        )
        return cls(model, processor, name_or_path)

    # ------------------------------------------------------------------ adapters
    @property
    def adapters(self) -> list[str]:
        return [] if self.peft is None else list(self.peft.peft_config)

    def add_lora(self, name: str, spec: LoraSpec | None = None, peft_config=None) -> None:
        """Add a new LoRA adapter ``name`` (``spec`` or a ready ``peft.LoraConfig``) and activate it."""
        from peft import get_peft_model

        if name in self.adapters:
            raise ConfigError(f"adapter {name!r} already exists on this backbone")
        cfg = peft_config if peft_config is not None else (spec or LoraSpec()).to_peft(self.model)
        was_training = self.model.training
        if self.peft is None:
            object.__setattr__(self, "peft", get_peft_model(self.model, cfg, adapter_name=name))
        else:
            self.peft.add_adapter(name, cfg)
        # peft creates the new LoRA dropout modules in training mode even inside an eval-mode model
        # (random outputs at inference): re-apply the model's mode to every sub-module.
        self.model.train(was_training)
        self.use(name)

    def load_lora(self, name: str, path: str | Path) -> None:
        """Load a saved adapter (``save_pretrained`` folder) as ``name`` and activate it."""
        from peft import PeftModel

        path = Path(path)
        if not (path / "adapter_config.json").is_file():
            raise CheckpointError(f"no peft adapter at {path} (adapter_config.json missing)")
        if name in self.adapters:
            raise ConfigError(f"adapter {name!r} already exists on this backbone")
        from dearllava.safeio import check_safetensors

        check_safetensors(path / "adapter_model.safetensors", what=f"LoRA adapter {name!r}")  # one line, not peft's traceback
        was_training = self.model.training
        if self.peft is None:
            object.__setattr__(
                self, "peft", PeftModel.from_pretrained(self.model, str(path), adapter_name=name)
            )
        else:
            self.peft.load_adapter(str(path), adapter_name=name)
        self.model.train(was_training)  # peft switches the whole model to eval; keep the caller's mode
        self.use(name)

    def save_lora(self, name: str, path: str | Path) -> None:
        """Write adapter ``name`` in peft's ``save_pretrained`` layout (safetensors) directly into ``path``."""
        if name not in self.adapters:
            raise CheckpointError(f"no adapter {name!r} on this backbone (have {self.adapters})")
        from peft.utils import get_peft_model_state_dict
        from safetensors.torch import save_file

        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        # Written by hand rather than PeftModel.save_pretrained so that a named adapter lands in
        # `path` itself (peft puts non-default names in a sub-folder) -- same files, same keys.
        state = get_peft_model_state_dict(self.peft, adapter_name=name)
        save_file(
            {k: v.detach().cpu().contiguous() for k, v in state.items()},
            str(path / "adapter_model.safetensors"),
        )
        self.peft.peft_config[name].save_pretrained(str(path))

    def has_vision_lora(self, name: str) -> bool:
        """True if adapter ``name`` has LoRA layers inside the vision tower (the grounding adapter may)."""
        from peft.tuners.tuners_utils import BaseTunerLayer

        for mod_name, module in self.model.named_modules():
            in_vision = mod_name == self._vision_prefix or mod_name.startswith(self._vision_prefix + ".")
            if in_vision and isinstance(module, BaseTunerLayer) and name in getattr(module, "lora_A", {}):
                return True
        return False

    def use(self, name: str, vision_adapters: bool | None = None) -> None:
        """Activate adapter ``name``: only its LoRA weights require grad.

        Adapter layers inside the vision tower are switched off unless ``vision_adapters`` is True,
        so the visual features are those of the frozen base model (the paper: vision encoder frozen
        for planning, "any existing LoRA weights explicitly deactivated"). None (default) = on
        exactly when ``name`` itself owns vision-tower LoRA layers (:meth:`has_vision_lora`): the
        ``planning`` adapter has none, so for it they are off.
        """
        from peft.tuners.tuners_utils import BaseTunerLayer

        if name not in self.adapters:
            raise ConfigError(f"no adapter {name!r} on this backbone (have {self.adapters})")
        if vision_adapters is None:
            vision_adapters = self.has_vision_lora(name)
        self.peft.set_adapter(name)
        self.active = name
        for mod_name, module in self.model.named_modules():
            if not isinstance(module, BaseTunerLayer):
                continue
            in_vision = mod_name == self._vision_prefix or mod_name.startswith(self._vision_prefix + ".")
            if in_vision:
                module.enable_adapters(vision_adapters)
            for key, p in module.named_parameters():
                if "lora_" in key:
                    p.requires_grad_(name in key.split(".") and not (in_vision and not vision_adapters))

    # ------------------------------------------------------------------ forward
    def input_embeddings(self) -> nn.Embedding:
        return self.model.get_input_embeddings()

    def hidden_states(
        self,
        input_ids: torch.Tensor,
        attention_mask: torch.Tensor,
        pixel_values: torch.Tensor,
        image_sizes: torch.Tensor,
        replace_mask: torch.Tensor | None = None,
        replace_values: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """One multimodal forward pass (no generation) -> last hidden states ``[B, T, d]``.

        ``replace_values`` (``[n, d]``) are written into the input embeddings where ``replace_mask``
        (``[B, T]`` bool, ``n`` True entries) is set: the ``<goal>`` token's learned embedding.
        The image placeholders are filled by the model itself (it finds them in ``inputs_embeds``).
        """
        embeds = self.input_embeddings()(input_ids)
        if replace_mask is not None:
            embeds = embeds.masked_scatter(replace_mask.unsqueeze(-1), replace_values.to(embeds.dtype))
        inner = self.model.model
        out = inner(
            inputs_embeds=embeds,
            attention_mask=attention_mask,
            pixel_values=pixel_values.to(embeds.dtype),
            image_sizes=image_sizes,
            use_cache=False,
            return_dict=True,
        )
        return out.last_hidden_state

    def vision_state(self) -> dict[str, torch.Tensor]:
        """Copy of every vision-tower tensor (for the "frozen, bit-identical" check)."""
        vt = self.model.get_submodule(self._vision_prefix)
        return {k: v.detach().clone() for k, v in vt.state_dict().items()}

    def enable_gradient_checkpointing(self) -> None:
        """Activation checkpointing in the backbone (non-reentrant: works with frozen embeddings)."""
        kwargs = {"use_reentrant": False}
        if hasattr(self.model, "activation_checkpointing_enable"):  # transformers >= 5.x name
            self.model.activation_checkpointing_enable(activation_checkpointing_kwargs=kwargs)
        else:
            self.model.gradient_checkpointing_enable(gradient_checkpointing_kwargs=kwargs)
