"""Options of the tiny vision tower's pretraining (light: no torch, for the CLI's options).

:func:`dearllava.models.vlm.vision_pretrain.pretrain_vision_tower` uses them.
"""

from __future__ import annotations

from dataclasses import dataclass

from dearllava.errors import ConfigError

#: Choices of :attr:`VisionPretrainConfig.class_weighting`.
CLASS_WEIGHTINGS = ("none", "sqrt_inverse")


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
        class_weighting: ``"none"`` (plain cross-entropy: the shipped towers) or ``"sqrt_inverse"``
            (each class weighted by ``1 / sqrt(its share of the training tokens)``, normalised to mean
            1 over the classes present), so that rare classes such as people count. Measured in
            session 17 (``docs/grounding.md``): it raises the mean recall per class on the
            pretraining's own held-out views (0.771), but a sitting person in a world never trained
            on stays near a quarter of its tokens (0.25, ``tiny-sim-depth`` 0.31).
    """

    max_seconds: float = 360.0
    max_steps: int | None = None
    batch_size: int = 32
    lr: float = 2e-3
    weight_decay: float = 1e-3
    val_fraction: float = 0.1
    seed: int = 0
    log_every: int = 200
    class_weighting: str = "none"

    def __post_init__(self) -> None:
        if not (self.max_seconds > 0) or self.batch_size < 1 or not (self.lr > 0) or not (0 < self.val_fraction < 1):
            raise ConfigError(f"invalid VisionPretrainConfig: {self}")
        if self.class_weighting not in CLASS_WEIGHTINGS:
            raise ConfigError(f"class_weighting must be one of {CLASS_WEIGHTINGS}, got {self.class_weighting!r}")
