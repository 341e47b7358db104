"""Parameter counts of a VLM planner without loading weights (meta device).

The llava-v1.6-vicuna-7b architecture is built in code from the published
``llava-hf/llava-v1.6-vicuna-7b-hf`` configuration (nothing is downloaded):

* language model (Vicuna-7B v1.5, Llama): hidden 4096, 32 layers, 32 heads (no GQA), MLP 11008,
  vocabulary 32064 rows (32000 SentencePiece tokens + ``<image>`` = 32000 + ``<pad>`` = 32001,
  padded to a multiple of 64), RMSNorm eps 1e-5, 4096 positions, untied ``lm_head``;
* vision (CLIP ViT-L/14-336): hidden 1024, 24 layers, 16 heads, MLP 4096, 336 px, patch 14;
* LLaVA-NeXT: 2-layer GELU projector 1024 -> 4096 -> 4096, ``image_newline`` (4096),
  ``image_token_index`` 32000, features of layer -2 without CLS, grid pinpoints
  ``[[336, 672], [672, 336], [672, 672], [1008, 336], [336, 1008]]``.

:func:`planner_parameter_counts` adds the ``<goal>`` token (id 32002 fits the padded vocabulary, so
no resize), the ``planning`` LoRA through peft (the same :class:`LoraSpec` as training) and the
trajectory head / goal encoder modules of the planner, and counts.
"""

from __future__ import annotations

from dataclasses import dataclass

from dearllava.errors import ConfigError

VICUNA_7B = "llava-v1.6-vicuna-7b"

LLAVA_V16_PINPOINTS = [[336, 672], [672, 336], [672, 672], [1008, 336], [336, 1008]]


def llava_v16_vicuna_7b_config():
    """``LlavaNextConfig`` equal (in every size-relevant value) to ``llava-hf/llava-v1.6-vicuna-7b-hf``."""
    from transformers import CLIPVisionConfig, LlamaConfig, LlavaNextConfig

    text = LlamaConfig(
        vocab_size=32064,
        hidden_size=4096,
        intermediate_size=11008,
        num_hidden_layers=32,
        num_attention_heads=32,
        num_key_value_heads=32,
        max_position_embeddings=4096,
        rms_norm_eps=1e-5,
        pad_token_id=0,
        bos_token_id=1,
        eos_token_id=2,
        tie_word_embeddings=False,
    )
    vision = CLIPVisionConfig(
        hidden_size=1024,
        intermediate_size=4096,
        num_hidden_layers=24,
        num_attention_heads=16,
        image_size=336,
        patch_size=14,
        projection_dim=768,
        vocab_size=32000,
    )
    return LlavaNextConfig(
        vision_config=vision,
        text_config=text,
        image_token_index=32000,
        image_grid_pinpoints=LLAVA_V16_PINPOINTS,
        vision_feature_layer=-2,
        vision_feature_select_strategy="default",
        projector_hidden_act="gelu",
        image_seq_length=576,
        tie_word_embeddings=False,
    )


#: Tokens of the llava-hf Vicuna tokenizer: 32000 + <image> + <pad>; <goal> becomes id 32002.
VICUNA_TOKENIZER_SIZE = 32002


@dataclass
class ParameterCounts:
    """Counts of one planner architecture (numbers of scalars).

    Attributes:
        backbone: base model without adapters (vision + projector + LM + lm_head).
        lora: the planning adapter. head: trajectory head. goal: ``<goal>`` embedding (+ projection).
        trainable: lora + head + goal. fraction: trainable / backbone.
    """

    backbone: int
    lora: int
    head: int
    goal: int

    @property
    def trainable(self) -> int:
        return self.lora + self.head + self.goal

    @property
    def fraction(self) -> float:
        return self.trainable / self.backbone

    def to_dict(self) -> dict:
        return {
            "backbone": self.backbone,
            "lora": self.lora,
            "head": self.head,
            "goal": self.goal,
            "trainable": self.trainable,
            "trainable_fraction": self.fraction,
        }


def meta_parameter_counts(
    model_config,
    lora_targets=("q", "k", "v"),
    lora_r: int = 16,
    lora_alpha: int = 32,
    pooling: str = "attention",
    goal_encoding: str = "text",
) -> ParameterCounts:
    """Build ``LlavaNextForConditionalGeneration(model_config)`` on the meta device, add the planning
    LoRA with peft and the head/goal modules, and count (no memory is allocated for weights)."""
    from accelerate import init_empty_weights
    from peft import get_peft_model
    from transformers import LlavaNextForConditionalGeneration

    from dearllava.models.vlm.adapters import PLANNING_ADAPTER
    from dearllava.models.vlm.backbone import LoraSpec
    from dearllava.models.vlm.goal import GoalEncoder
    from dearllava.models.vlm.head import HeadConfig, TrajectoryHead

    with init_empty_weights():
        model = LlavaNextForConditionalGeneration(model_config)
        backbone = sum(p.numel() for p in model.parameters())
        spec = LoraSpec(r=lora_r, alpha=lora_alpha, dropout=0.0, targets=tuple(lora_targets))
        peft_model = get_peft_model(model, spec.to_peft(model), adapter_name=PLANNING_ADAPTER)
        lora = sum(p.numel() for n, p in peft_model.named_parameters() if "lora_" in n)
        hidden = int(model_config.text_config.hidden_size)
        head = TrajectoryHead(HeadConfig(hidden=hidden, pooling=pooling))
        goal = GoalEncoder(hidden, goal_encoding)
    return ParameterCounts(
        backbone=backbone,
        lora=lora,
        head=sum(p.numel() for p in head.parameters()),
        goal=sum(p.numel() for p in goal.parameters()),
    )


def planner_parameter_counts(backbone: str = VICUNA_7B, **kwargs) -> ParameterCounts:
    """Counts for ``backbone`` (``"llava-v1.6-vicuna-7b"`` on the meta device, or a tiny backbone)."""
    if backbone == VICUNA_7B:
        return meta_parameter_counts(llava_v16_vicuna_7b_config(), **kwargs)
    from dearllava.models.vlm.backbone import is_tiny_backbone, resolve_backbone

    if is_tiny_backbone(backbone):
        from transformers import AutoConfig

        return meta_parameter_counts(AutoConfig.from_pretrained(resolve_backbone(backbone)), **kwargs)
    raise ConfigError(
        f"parameter counts without weights are known for {VICUNA_7B!r} and the tiny backbones, not {backbone!r}"
    )


def vicuna_7b_image_tokens(height: int, width: int, grid: tuple[int, int] | None = (2, 2)) -> dict:
    """Any-Resolution layout of an ``H x W`` image for llava-v1.6 (336 px tiles): tiles and image tokens.

    ``grid`` as :attr:`VLMPlannerConfig.grid` ((2, 2): one 672 x 672 pinpoint; None: llava-v1.6's own
    pinpoints). The count is the processor's own formula (``LlavaNextProcessor``), computed with a
    stand-in tokenizer (the count does not depend on the tokenizer).
    """
    from transformers import LlavaNextProcessor
    from transformers.models.llava_next.image_processing_pil_llava_next import LlavaNextImageProcessorPil

    from dearllava.models.vlm.inputs import AnyResSplitter
    from dearllava.models.vlm.tiny import build_tiny_tokenizer

    pinpoints = LLAVA_V16_PINPOINTS if grid is None else [[grid[0] * 336, grid[1] * 336]]
    ip = LlavaNextImageProcessorPil(
        size={"shortest_edge": 336}, crop_size={"height": 336, "width": 336}, image_grid_pinpoints=pinpoints
    )
    proc = LlavaNextProcessor(
        image_processor=ip,
        tokenizer=build_tiny_tokenizer(),
        patch_size=14,
        vision_feature_select_strategy="default",
        num_additional_image_tokens=1,
    )
    tokens = int(proc._get_num_multimodal_tokens(image_sizes=[(height, width)]).num_image_tokens[0])
    geo = AnyResSplitter(ip).geometry(height, width)
    return {"tiles": geo.num_tiles, "tile": 336, "image_tokens": tokens, "canvas": list(geo.canvas)}
