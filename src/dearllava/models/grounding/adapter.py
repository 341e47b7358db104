"""The ``grounding`` LoRA adapter, added to the shared :class:`dearllava.models.vlm.backbone.VLMBackbone`.

Both adapters (``planning`` and ``grounding``) live in the backbone's one ``peft.PeftModel`` over
one set of base weights; switching task is ``backbone.use(name)`` (peft ``set_adapter``): no weights
are copied or reloaded.

``train_projector`` (default True for the tiny backbone): the multimodal projector is also trained,
as a peft ``modules_to_save`` copy owned by the ``grounding`` adapter. Why: at tiny scale the frozen
vision tower is random (no pretrained VLM offline), so its features are not aligned with the
language model and LoRA inside the language model alone barely learns to read them. With the option
on, peft keeps the original projector for every other adapter (``planning`` sees the untouched
projector) and swaps in the grounding copy only while ``grounding`` is active, so adapter switching
stays exact. For a pretrained backbone (aligned projector) turn it off to match the paper (LoRA on
the language model only). The vision tower is never adapted.

``train_output_head`` (default True for the tiny backbone): likewise a per-adapter copy of the
language-model output layer (``lm_head``). Why: the tiny backbone's frozen, randomly initialised
``lm_head`` (std 0.02 on a 128-wide, RMS-normalised hidden state) can only produce logits a few
units apart, which caps how confident *any* answer can be (the answer-token loss plateaus near
5.3 nats whatever the LoRA does). A pretrained LLM head has no such limit: turn it off there.
Planning never uses ``lm_head`` (its trajectory head reads hidden states), so this copy only
affects text generation with the grounding adapter active.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from dearllava.errors import ConfigError

GROUNDING_ADAPTER = "grounding"


@dataclass
class GroundingAdapterConfig:
    """LoRA of the grounding adapter (paper: r = 16, alpha = 32 on the language model).

    Attributes:
        r / alpha / dropout: LoRA rank, scaling numerator, dropout (16, 32, 0.05).
        targets: language-model projections (short names of ``dearllava.models.vlm.backbone.
            LORA_TARGET_NAMES``); default all attention and MLP projections.
        train_projector: also train the multimodal projector as a per-adapter copy (see module docs).
        train_output_head: also train ``lm_head`` as a per-adapter copy (see module docs).
    """

    r: int = 16
    alpha: int = 32
    dropout: float = 0.05
    targets: tuple[str, ...] = ("q", "k", "v", "o", "gate", "up", "down")
    train_projector: bool = True
    train_output_head: bool = True

    def __post_init__(self) -> None:
        self.targets = tuple(self.targets)
        if self.r < 1 or self.alpha <= 0 or not (0.0 <= self.dropout < 1.0) or not self.targets:
            raise ConfigError(f"invalid GroundingAdapterConfig: {self}")

    def lora_config(self, model):
        """peft ``LoraConfig`` for the transformers ``model`` (targets restricted to its language model)."""
        from peft import LoraConfig

        from dearllava.models.vlm.backbone import lora_target_regex

        return LoraConfig(
            r=self.r,
            lora_alpha=self.alpha,
            lora_dropout=self.dropout,
            target_modules=lora_target_regex(model, self.targets),
            modules_to_save=self.modules_to_save() or None,
            bias="none",
        )

    def modules_to_save(self) -> list[str]:
        """Modules copied per adapter (peft ``modules_to_save``)."""
        return (["multi_modal_projector"] if self.train_projector else []) + (
            ["lm_head"] if self.train_output_head else []
        )

    def to_dict(self) -> dict:
        d = asdict(self)
        d["targets"] = list(self.targets)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "GroundingAdapterConfig":
        known = set(cls.__dataclass_fields__)
        return cls(**{k: v for k, v in d.items() if k in known})


def add_grounding_adapter(backbone, config: GroundingAdapterConfig = GroundingAdapterConfig(),
                          name: str = GROUNDING_ADAPTER) -> None:
    """Add a fresh ``name`` LoRA to ``backbone`` (a VLMBackbone) and activate it.

    peft creates the new LoRA/dropout modules in training mode even inside an eval-mode model; the
    model's previous mode is re-applied to every sub-module so inference stays deterministic.
    """
    was_training = backbone.model.training
    backbone.add_lora(name, peft_config=config.lora_config(backbone.model))
    backbone.model.train(was_training)
