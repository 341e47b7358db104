"""The ``grounding`` LoRA adapter, added to the shared :class:`dearllava.models.vlm.backbone.VLMBackbone`.

Both adapters (``planning`` and ``grounding``) live in the backbone's one ``peft.PeftModel`` over
one set of base weights; switching task is ``backbone.use(name)`` (peft ``set_adapter``): no weights
are copied or reloaded. peft only runs the *active* adapter's layers (a layer that holds no
``planning`` weights adds nothing while ``planning`` is active), and ``VLMBackbone.use`` also
switches every vision-tower adapter layer off for an adapter that owns none, so the planner sees
the base vision tower bit for bit (tested).

Options for the random tiny backbone (all default on; for a pretrained backbone turn them off to
match the paper's LoRA on the language model only):

``vision_lora``: LoRA also on the CLIP vision tower (attention ``q/k/v/out`` and MLP ``fc1/fc2``,
same rank as the language model). Why: the tiny tower is random and frozen, so its features carry
little usable class or position information and LoRA inside the language model alone cannot put it
back (the first 30-minute run without it scored 0/99 at IoU >= 0.5). The paper keeps the vision
encoder frozen *for planning* "with any existing LoRA weights explicitly deactivated", which is what
``VLMBackbone.use("planning")`` does. At 64 wide, r = 16 is a quarter of full rank (fc1/fc2: of
min(64, 256) = 64), close to fine-tuning those matrices, which is fine: the tower is only 2 layers.
Only the layers that feed the selected features are adapted (``vision_feature_layer = -2`` of a
2-layer tower reads layer 0's output; LoRA on layer 1 would never get a gradient).

``train_vision_positions``: a per-adapter (peft ``modules_to_save``) copy of the CLIP position
embedding. Why: the random position embedding has std 0.02 against patch embeddings of std ~0.5, so
where a patch lies in its tile is nearly invisible in the features; a box needs exactly that.

``position_code``: a learned projection of a fixed image-wide (x, y) sin/cos code, added to the
projector's output for every image token while ``grounding`` is active (:mod:`.position`). Why: the
grid tiles share one position embedding, so a tile token does not say which tile it comes from.
Off in this config's defaults; the CLI turns it on for the tiny backbones, where together with the
pointer probe (:mod:`.pointer`) it localises (alone, in a 22-minute CPU run, it did not; docs/grounding.md).

``train_projector``: the multimodal projector as a per-adapter copy (the random projector is not
aligned with the language model). ``train_output_head``: likewise ``lm_head``. Why: the tiny
backbone's frozen, randomly initialised ``lm_head`` (std 0.02 on a 128-wide, RMS-normalised hidden
state) can only produce logits a few units apart, which caps how confident *any* answer can be.
Planning never uses ``lm_head`` (its trajectory head reads hidden states). With every copy, peft
keeps the original module for every other adapter and swaps the copy in only while ``grounding``
is active.

Checkpoints: :class:`GroundingAdapter` (``from_pretrained(dir, backbone=None)`` /
``save_pretrained(dir)``, :mod:`dearllava.models.pretrained`); the folder format is :mod:`.checkpoint`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from dearllava.errors import ConfigError
from dearllava.models.grounding.prompt_order import DEFAULT_PROMPT_ORDER, check_prompt_order
from dearllava.models.vlm.adapters import GROUNDING_ADAPTER
from dearllava.models.vlm.config import VISION_TARGET_NAMES


@dataclass
class GroundingAdapterConfig:
    """LoRA of the grounding adapter (paper: r = 16, alpha = 32 on the language model).

    Attributes:
        r / alpha / dropout: LoRA rank, scaling numerator, dropout (16, 32, 0.05); the vision LoRA
            uses the same values.
        targets: language-model projections (short names of ``dearllava.models.vlm.backbone.
            LORA_TARGET_NAMES``); default all attention and MLP projections.
        vision_lora: also LoRA on the vision tower (see module docs; True for the tiny backbone).
        vision_targets: its projections (keys of :data:`VISION_TARGET_NAMES`; all six).
        train_vision_positions: per-adapter copy of the vision position embedding (True).
        train_projector: also train the multimodal projector as a per-adapter copy (True).
        train_output_head: also train ``lm_head`` as a per-adapter copy (True).
        position_code: add the grounding-owned image-wide position code to the image features
            (:mod:`.position`; False here, on from the CLI for the tiny backbones, see
            docs/grounding.md). position_freqs: its sin/cos octaves (6).
        grid: the Any-Resolution grid ``(rows, cols)`` of tiles this adapter splits an image into
            (beside the squashed global view), or None for the backbone's own pinpoints (the tiny
            backbones: 2 x 2). It is the adapter's, not the backbone's: the grounder sets it only around
            its own passes, as the planner does with its grid, so the two adapters can differ. Finer grids
            show small targets on more tokens (2 x 3 at 320 x 180: 324 grid tokens instead of 144).
        prompt_order: where the query stands in the prompt, ``image_first`` (LLaVA-1.6's order, the
            paper's) or ``query_first`` (every image token can attend to the query; :mod:`.prompt_order`).
            Like the grid it is no weight, but the adapter is trained for one order and its checkpoint
            records it; checkpoints written before the option have ``image_first``.
    """

    r: int = 16
    alpha: int = 32
    dropout: float = 0.05
    targets: tuple[str, ...] = ("q", "k", "v", "o", "gate", "up", "down")
    vision_lora: bool = True
    vision_targets: tuple[str, ...] = ("q", "k", "v", "out", "fc1", "fc2")
    train_vision_positions: bool = True
    train_projector: bool = True
    train_output_head: bool = True
    position_code: bool = False
    position_freqs: int = 6
    grid: tuple[int, int] | None = None
    prompt_order: str = DEFAULT_PROMPT_ORDER

    def __post_init__(self) -> None:
        check_prompt_order(self.prompt_order)
        self.targets = tuple(self.targets)
        self.vision_targets = tuple(self.vision_targets)
        if self.grid is not None:
            grid = tuple(self.grid)
            if len(grid) != 2 or not all(isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 8 for v in grid):
                raise ConfigError(f"grid must be (rows, cols) with 1..8 tiles each, got {self.grid!r}")
            self.grid = (int(grid[0]), int(grid[1]))
        if self.r < 1 or self.alpha <= 0 or not (0.0 <= self.dropout < 1.0) or not self.targets:
            raise ConfigError(f"invalid GroundingAdapterConfig: {self}")
        if self.vision_lora and any(t not in VISION_TARGET_NAMES for t in self.vision_targets):
            raise ConfigError(f"vision_targets must be among {sorted(VISION_TARGET_NAMES)}, got {self.vision_targets}")

    def lora_config(self, model):
        """peft ``LoraConfig`` for the transformers ``model`` (language model, and the vision tower
        with ``vision_lora``)."""
        from peft import LoraConfig

        from dearllava.models.vlm.backbone import lora_target_regex, vision_lora_regex

        regex = lora_target_regex(model, self.targets)
        if self.vision_lora:
            regex = f"(?:{regex})|(?:{vision_lora_regex(model, self.vision_targets)})"
        return LoraConfig(
            r=self.r,
            lora_alpha=self.alpha,
            lora_dropout=self.dropout,
            target_modules=regex,
            modules_to_save=self.modules_to_save() or None,
            bias="none",
        )

    def modules_to_save(self) -> list[str]:
        """Modules copied per adapter (peft ``modules_to_save``, matched by name suffix)."""
        return (
            (["position_embedding"] if self.train_vision_positions else [])
            + (["multi_modal_projector"] if self.train_projector else [])
            + (["lm_head"] if self.train_output_head else [])
        )

    def to_dict(self) -> dict:
        d = asdict(self)
        d["targets"] = list(self.targets)
        d["vision_targets"] = list(self.vision_targets)
        d["grid"] = None if self.grid is None else list(self.grid)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> GroundingAdapterConfig:
        known = set(cls.__dataclass_fields__)
        return cls(**{k: v for k, v in d.items() if k in known})


def adapter_pinpoints(backbone, grid: tuple[int, int] | None) -> list[list[int]] | None:
    """The single Any-Res pinpoint of ``grid`` for ``backbone`` (pixels), or None for its own."""
    if grid is None:
        return None
    from dearllava.models.vlm.planner import grid_pinpoints

    return grid_pinpoints(backbone.model, backbone.processor, *grid)


def add_grounding_adapter(backbone, config: GroundingAdapterConfig | None = None,
                          name: str = GROUNDING_ADAPTER) -> None:
    """Add a fresh ``name`` LoRA to ``backbone`` (a VLMBackbone) and activate it (vision LoRA on
    while it is active, if configured). The model keeps its train/eval mode (``VLMBackbone.add_lora``)."""
    config = GroundingAdapterConfig() if config is None else config
    backbone.add_lora(name, peft_config=config.lora_config(backbone.model))
    if config.position_code:
        from dearllava.models.grounding.position import PositionCodeConfig, attach_position_code

        attach_position_code(backbone, name, PositionCodeConfig(config.position_freqs))


def grounding_backbone(name: str = "tiny", device: str = "cpu"):
    """A :class:`VLMBackbone` prepared like the planner's: Any-Resolution grid and ``<goal>`` token.

    The planner adds ``<goal>`` to the tokenizer (resizing the embeddings and ``lm_head`` of the tiny
    backbone by one row); doing the same here keeps the vocabulary, and so the grounding adapter's
    ``lm_head`` copy, identical whichever adapter is loaded first.
    """
    import torch

    from dearllava.models.vlm.backbone import VLMBackbone
    from dearllava.models.vlm.prompt import ensure_goal_token

    dev = torch.device(device)
    bb = VLMBackbone.from_name(name, device_map={"": dev} if dev.type == "cuda" else None)
    ensure_goal_token(bb.processor.tokenizer, bb.model)
    for p in bb.model.parameters():
        p.requires_grad_(False)
    return bb


class GroundingAdapter:
    """The ``grounding`` LoRA adapter attached to a :class:`~dearllava.models.vlm.backbone.VLMBackbone`.

    ``GroundingAdapter(backbone, config)`` adds a fresh adapter (:func:`add_grounding_adapter`);
    :meth:`from_pretrained` attaches a saved one and :meth:`save_pretrained` writes it
    (:mod:`.checkpoint`, :mod:`dearllava.models.pretrained`). The weights live in ``backbone``: this
    object names them (``name``) and keeps their ``config`` and the loaded ``config.json`` (``info``).

    Args:
        backbone: the VLMBackbone to attach to (shared with the planner).
        config: :class:`GroundingAdapterConfig` (defaults when None).
        name: the adapter's name in the backbone (``"grounding"``).
        new_adapter: add a freshly initialised adapter (False: ``name`` is already in ``backbone``).
    """

    def __init__(self, backbone, config: GroundingAdapterConfig | None = None, name: str = GROUNDING_ADAPTER,
                 new_adapter: bool = True):
        self.backbone = backbone
        self.config = config or GroundingAdapterConfig()
        self.name = name
        self.info: dict = {}
        if new_adapter:
            add_grounding_adapter(backbone, self.config, name)

    @classmethod
    def from_pretrained(cls, directory, backbone=None, device: str = "cpu",
                        name: str = GROUNDING_ADAPTER) -> GroundingAdapter:
        """Attach the adapter saved in ``directory`` (or a training run folder's ``best/``) to
        ``backbone`` as ``name`` and activate it. Without a backbone, builds the one its
        ``config.json`` names (:func:`grounding_backbone`) on ``device``; a given backbone must be that one.

        Raises :class:`~dearllava.errors.CheckpointError` for a missing, corrupt or newer-format
        folder before any backbone is built.
        """
        from dearllava.models.grounding.checkpoint import check_grounding_files, load_grounding_checkpoint

        cfg = check_grounding_files(directory)
        if backbone is None:
            backbone = grounding_backbone(cfg.get("backbone", "tiny"), device)
        cfg = load_grounding_checkpoint(backbone, directory, name)
        adapter = cls(backbone, GroundingAdapterConfig.from_dict(cfg.get("adapter", {})), name, new_adapter=False)
        adapter.info = cfg
        return adapter

    def save_pretrained(self, directory, extra: dict | None = None):
        """Write the adapter and ``config.json`` (its config under ``"adapter"``, plus ``extra`` keys)
        into ``directory`` (created); returns its path."""
        from dearllava.models.grounding.checkpoint import save_grounding_checkpoint

        return save_grounding_checkpoint(self.backbone, directory, {"adapter": self.config.to_dict(), **(extra or {})},
                                         self.name)

    def use(self) -> None:
        """Activate this adapter in the backbone (no-op when active)."""
        if self.backbone.active != self.name:
            self.backbone.use(self.name)
