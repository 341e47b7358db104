"""The VLM planner's configuration and the plain constants it is checked against (light: no torch).

:class:`VLMPlannerConfig` is re-exported by :mod:`dearllava.models.vlm.planner`; it lives here so that
the ``dearllava train --planner vlm`` options (:mod:`dearllava.cli.vlm_options`) can read its
defaults without importing torch or transformers. The heavy modules (``backbone``, ``head``,
``inputs``) import these constants from here, so each is defined once.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import asdict, dataclass, field

from dearllava.errors import ConfigError
from dearllava.models.vlm.prompt import DEFAULT_TEMPLATE, GOAL_ENCODINGS

log = logging.getLogger(__name__)

#: Images the VLM planner reads (``VLMPlannerConfig.modality``).
MODALITIES = ("depth", "rgb")
#: Trajectory-head pooling (``VLMPlannerConfig.pooling``, ``HeadConfig.pooling``).
POOLINGS = ("attention", "mean")
#: What the head's last layer outputs (``VLMPlannerConfig.head_keypoints``, ``HeadConfig.keypoints``).
KEYPOINT_MODES = ("absolute", "straight_residual")
#: Start of the attention-pooling scores (``VLMPlannerConfig.pool_init``).
POOL_INITS = ("goal", "uniform")
#: Backbone weight dtypes by name (``VLMPlannerConfig.dtype``; torch dtypes in ``backbone.resolve_dtype``).
DTYPES = ("float32", "bfloat16", "float16")
#: bitsandbytes quantisations of the frozen base (``VLMPlannerConfig.quantization``; None: none).
QUANTIZATIONS = ("4bit", "8bit")
#: Short names of LoRA target projections -> module names in Llama-style decoders.
LORA_TARGET_NAMES: dict[str, str] = {
    "q": "q_proj",
    "k": "k_proj",
    "v": "v_proj",
    "o": "o_proj",
    "gate": "gate_proj",
    "up": "up_proj",
    "down": "down_proj",
}

#: Short names of vision-tower LoRA targets -> module paths inside a CLIP encoder layer.
VISION_TARGET_NAMES: dict[str, str] = {
    "q": "self_attn.q_proj",
    "k": "self_attn.k_proj",
    "v": "self_attn.v_proj",
    "out": "self_attn.out_proj",
    "fc1": "mlp.fc1",
    "fc2": "mlp.fc2",
}


def _name_list(value) -> tuple[str, ...]:
    """``"q,k,v"`` or a sequence of names -> ``("q", "k", "v")`` (blanks dropped, names stripped)."""
    items = value.split(",") if isinstance(value, str) else value
    return tuple(t.strip() for t in items if t.strip())


def check_dtype(dtype: str) -> None:
    """Raise :class:`ConfigError` unless ``dtype`` names one of :data:`DTYPES`."""
    if dtype not in DTYPES:
        raise ConfigError(f"dtype must be one of {sorted(DTYPES)}, got {dtype!r}")


def check_quantization(quantization: str | None) -> None:
    """Raise :class:`ConfigError` unless ``quantization`` is None or one of :data:`QUANTIZATIONS`."""
    if quantization is not None and quantization not in QUANTIZATIONS:
        raise ConfigError(f"quantization must be None, '4bit' or '8bit', got {quantization!r}")


def check_head_options(pooling: str, keypoints: str, pool_queries: int) -> None:
    """Raise :class:`ConfigError` for a bad head pooling / keypoint mode / query count (used by
    :class:`VLMPlannerConfig` and :class:`~dearllava.models.vlm.head.HeadConfig`)."""
    if pool_queries < 1 or (pool_queries > 1 and pooling != "attention"):
        raise ConfigError(f"pool_queries must be 1, or > 1 with attention pooling; got {pool_queries} "
                          f"with {pooling!r} pooling")
    if keypoints not in KEYPOINT_MODES:
        raise ConfigError(f"keypoints must be one of {KEYPOINT_MODES}, got {keypoints!r}")
    if pooling not in POOLINGS:
        raise ConfigError(f"pooling must be one of {POOLINGS}, got {pooling!r}")


@dataclass
class VLMPlannerConfig:
    """Everything that defines a VLM planner (stored in its checkpoint's ``config.json``).

    Attributes:
        backbone: ``"tiny"``, an alias (``"llava-v1.6-vicuna-7b"``), a HF name or a folder.
        modality: ``"depth"`` (the paper's planner) or ``"rgb"`` (the ablation).
        goal_encoding: ``"text"`` (the paper) or ``"embedding"``.
        pooling: ``"attention"`` (the paper) or ``"mean"``.
        pool_init: start of the attention-pooling scores: ``"goal"`` (default: one forward pass on
            a blank sample at construction sets the score vector so the ``<goal>`` token holds
            ``pool_init_weight`` of the pooled vector, the rest is the sequence mean) or
            ``"uniform"`` (zero scores = the masked mean). Ignored for mean pooling and when
            weights are loaded from a checkpoint.
        pool_init_weight: the ``<goal>`` token's initial pooling weight (0.5).
        pool_queries: attention-pooling queries whose pooled vectors the head concatenates (1: the
            paper; see :class:`~dearllava.models.vlm.head.AttentionPooling`).
        max_depth: metres; depth beyond it is no return (0, cleaned where the query enters) and
            depth/max_depth is the image intensity (10.0, iPlanner's).
        image_size: ``(H, W)`` pixels the input image is resized to before the Any-Resolution split,
            or None to use the batch's size (the dataset and ``ModulePlanner`` already resize).
        grid: ``(rows, cols)`` of the sub-patch grid; sets the grid pinpoint to
            ``[rows * tile, cols * tile]`` on the model and processor ((2, 2): global view + 4 tiles,
            the paper's ``5 x 3 x 336 x 336``). None keeps the backbone's own pinpoints.
        lora_r / lora_alpha / lora_dropout / lora_targets: the planning adapter (16, 32, 0.05,
            ``("q", "k", "v")``; options ``o``, ``gate``, ``up``, ``down``).
        vision_lora_targets: planning LoRA also inside the vision tower, on these projections of the
            encoder layers that feed the features (keys of :data:`VISION_TARGET_NAMES`: ``q``, ``k``,
            ``v``, ``out``, ``fc1``, ``fc2``; same rank). Empty (default): the tower is the frozen base's,
            as in the paper. Beyond the paper: the tower's features may then adapt to planning while the
            shared base, and so the grounding adapter, is untouched (the LoRA is the planning adapter's).
        num_keypoints: K (5). head_widths: (1024, 512). fear_width: 128.
        head_keypoints: ``"absolute"`` (the paper) or ``"straight_residual"`` (the head predicts
            offsets from the straight line to the goal; beyond the paper, see :mod:`.head`).
        head_goal_skip: the head also reads the goal directly (False: the paper; see :mod:`.head`).
        head_hypotheses: candidate plans the head proposes and scores, the best-scored one the plan (1: the
            paper; more is beyond the paper, see :mod:`.head`).
        spline_step: keypoint-index step of the trajectory samples (0.1, iPlanner's).
        dtype: backbone weight dtype (``"float32"``; ``"bfloat16"`` for 7B on GPU). The head is float32.
        quantization: None or ``"4bit"``/``"8bit"`` (bitsandbytes) for the frozen base.
        gradient_checkpointing: activation checkpointing in the backbone (False).
        template: prompt template (``{image}``, ``{goal}``).
    """

    backbone: str = "tiny"
    modality: str = "depth"
    goal_encoding: str = "text"
    pooling: str = "attention"
    pool_init: str = "goal"
    pool_init_weight: float = 0.5
    pool_queries: int = 1
    max_depth: float = 10.0
    image_size: tuple[int, int] | None = None
    grid: tuple[int, int] | None = (2, 2)
    lora_r: int = 16
    lora_alpha: int = 32
    lora_dropout: float = 0.05
    lora_targets: tuple[str, ...] = ("q", "k", "v")
    vision_lora_targets: tuple[str, ...] = ()
    num_keypoints: int = 5
    head_widths: tuple[int, int] = (1024, 512)
    fear_width: int = 128
    head_keypoints: str = "absolute"
    head_goal_skip: bool = False
    head_hypotheses: int = 1
    spline_step: float = 0.1
    dtype: str = "float32"
    quantization: str | None = None
    gradient_checkpointing: bool = False
    template: str = DEFAULT_TEMPLATE
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.modality not in MODALITIES:
            raise ConfigError(f"modality must be one of {MODALITIES}, got {self.modality!r}")
        if self.goal_encoding not in GOAL_ENCODINGS:
            raise ConfigError(f"goal encoding must be one of {GOAL_ENCODINGS}, got {self.goal_encoding!r}")
        if self.max_depth <= 0:
            raise ConfigError(f"max_depth must be positive, got {self.max_depth}")
        self.lora_targets = _name_list(self.lora_targets)
        self.vision_lora_targets = _name_list(self.vision_lora_targets)
        unknown = [t for t in self.vision_lora_targets if t not in VISION_TARGET_NAMES]
        if unknown:
            raise ConfigError(f"vision_lora_targets must be among {', '.join(VISION_TARGET_NAMES)}, got {unknown}")
        self.head_widths = tuple(int(w) for w in self.head_widths)
        if self.image_size is not None:
            self.image_size = (int(self.image_size[0]), int(self.image_size[1]))
        if self.grid is not None:
            self.grid = (int(self.grid[0]), int(self.grid[1]))
            if min(self.grid) < 1:
                raise ConfigError(f"grid must be >= (1, 1), got {self.grid}")
        if self.pool_init not in POOL_INITS:
            raise ConfigError(f"pool_init must be 'goal' or 'uniform', got {self.pool_init!r}")
        if not 0.0 < self.pool_init_weight < 1.0:
            raise ConfigError(f"pool_init_weight must be in (0, 1), got {self.pool_init_weight}")
        check_dtype(self.dtype)
        check_head_options(self.pooling, self.head_keypoints, self.pool_queries)
        if int(self.head_hypotheses) < 1:
            raise ConfigError(f"head_hypotheses must be >= 1, got {self.head_hypotheses}")
        self.head_hypotheses = int(self.head_hypotheses)

    def to_dict(self) -> dict:
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, tuple):
                d[k] = list(v)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> VLMPlannerConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            log.warning("ignoring unknown VLM planner config keys: %s", sorted(unknown))
        kw = {k: v for k, v in d.items() if k in names}
        for k in ("image_size", "grid", "lora_targets", "vision_lora_targets", "head_widths"):
            if kw.get(k) is not None:
                kw[k] = tuple(kw[k])
        return cls(**kw)
