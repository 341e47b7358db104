"""Training options shared by every planner (defaults: iPlanner's ``training_config.json``)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from dearllava.errors import ConfigError

MIXED_PRECISION = ("no", "fp16", "bf16")
LR_SCHEDULES = ("plateau", "cosine", "constant")
#: How a multi-candidate head's score learns its pick (``TrainConfig.candidate_choice``).
CANDIDATE_CHOICES = ("cross_entropy", "regret")


@dataclass
class TrainConfig:
    """Trainer options.

    Attributes:
        epochs: total epochs (a resumed run continues up to this number) (50).
        batch_size: samples per step per process (128).
        lr: AdamW learning rate (1e-4).
        weight_decay: AdamW weight decay (1e-3).
        lr_schedule: ``"plateau"`` (iPlanner's: ReduceLROnPlateau on the validation loss) or
            ``"cosine"`` (per optimizer step from ``lr`` down to ``min_lr`` over all ``epochs``,
            torch's ``CosineAnnealingLR``; no plateau early stop, ``early_stop_patience`` still applies)
            or ``"constant"`` (``lr`` throughout; only ``early_stop_patience`` stops early).
        lr_factor: ReduceLROnPlateau factor (0.1).
        min_lr: ReduceLROnPlateau / cosine floor (1e-6).
        patience: epochs without validation improvement before the learning rate drops (4). Early
            stopping follows iPlanner's rule: a plateau while the learning rate is already at
            ``min_lr`` ends training.
        early_stop_patience: optional hard limit: stop after this many epochs without improvement
            (None: only iPlanner's rule above).
        num_workers: DataLoader worker processes (2).
        max_steps_per_epoch: cut each training epoch after this many steps (None: full epoch).
        max_val_steps: cut validation after this many batches (None: full validation split).
        max_steps: stop training after this many optimizer steps in total, resumes included (None:
            no limit); the epoch in progress ends there and is validated and saved.
        max_seconds: wall-clock box of one ``fit`` call, in seconds (None: no limit); the epoch in
            progress ends at the first step past it and is validated and saved, then training stops.
        grad_accum_steps: gradient accumulation steps (1).
        grad_clip: max gradient norm, or None for no clipping (iPlanner does not clip).
        mixed_precision: ``"no"``, ``"fp16"`` or ``"bf16"`` (accelerate's autocast around the model).
        seed: seeds model init, data order and dropout (0).
        log_every: steps between TensorBoard step logs (10).
        progress: show the tqdm progress bar (main process only).
        cpu: force CPU even where a GPU exists.
        resume: continue from ``out/last`` if it exists.
        keep_epochs: also keep every epoch's weights in ``out/epochs/epoch_NNN`` (no trainer state, so
            not resumable; a few MB each at tiny scale), to check or average epochs after training
            (``dearllava model average``). Off by default: ``last/`` and ``best/`` only.
        optimum_weight: weight of the optional distillation term (0.0: the paper's label-free loss
            only): a Huber loss, summed over keypoints and coordinates, between the predicted
            keypoints and the imperative loss's own per-sample optimum (items need
            ``optimum_keypoints``, see :mod:`dearllava.train.optimum_targets`). Beyond the paper.
        hard_fraction: worst-plan weighting (0.0: off, the paper's mean loss): the obstacle costs of
            the ``ceil(hard_fraction * B)`` samples of each batch whose plans cost most are added
            again, their mean times ``alpha * hard_weight`` (a CVaR of the obstacle term), so the
            rare plan through an obstacle, which ends a closed-loop episode, weighs more than its
            share of the mean. Logged as the ``hard`` term; the validation loss stays the imperative
            loss alone. Beyond the paper.
        hard_weight: weight of that term relative to the obstacle term's alpha (1.0).
        candidate_spread / candidate_score_weight / candidate_choice: a head with several candidate
            plans (``--head-hypotheses``; beyond the paper): each sample trains its cheapest candidate on
            the imperative loss, every candidate also with ``candidate_spread`` (0.05) times its own loss
            (so none is left untrained), and the score learns its pick, weighted
            ``candidate_score_weight`` (1.0): ``"cross_entropy"`` (default) treats the cheapest as the class
            to predict; ``"regret"`` minimises the expected extra loss of the pick, ``sum_h softmax(score)_h
            (loss_h - min loss)``, so samples where the pick matters teach most (it picked worse plans the
            longer it trained in session 16's run, ``docs/vlm-planner.md``). The logged
            ``total`` is the best-scored candidate's (the plan that drives), ``best`` the cheapest one's
            and ``choice`` the score's term.
        mirror_probability: mirror augmentation (0.0: off, as in the paper): each training sample is, with
            this probability, shown flipped left-right with its goal mirrored (``y -> -y``), and the plan is
            mirrored back before the imperative loss scores it on the sample's own cost map
            (:mod:`dearllava.train.augment`). Validation never mirrors. Beyond the paper.
    """

    epochs: int = 50
    batch_size: int = 128
    lr: float = 1e-4
    weight_decay: float = 1e-3
    lr_schedule: str = "plateau"
    lr_factor: float = 0.1
    min_lr: float = 1e-6
    patience: int = 4
    early_stop_patience: int | None = None
    num_workers: int = 2
    max_steps_per_epoch: int | None = None
    max_val_steps: int | None = None
    max_steps: int | None = None
    max_seconds: float | None = None
    grad_accum_steps: int = 1
    grad_clip: float | None = None
    mixed_precision: str = "no"
    seed: int = 0
    log_every: int = 10
    progress: bool = True
    cpu: bool = False
    resume: bool = False
    keep_epochs: bool = False
    optimum_weight: float = 0.0
    hard_fraction: float = 0.0
    hard_weight: float = 1.0
    candidate_spread: float = 0.05
    candidate_score_weight: float = 1.0
    candidate_choice: str = "cross_entropy"
    mirror_probability: float = 0.0

    def __post_init__(self) -> None:
        if not 0 <= self.mirror_probability <= 1:
            raise ConfigError(f"mirror_probability must be in [0, 1], got {self.mirror_probability}")
        if self.candidate_choice not in CANDIDATE_CHOICES:
            raise ConfigError(f"candidate_choice must be one of {CANDIDATE_CHOICES}, got {self.candidate_choice!r}")
        for name in ("candidate_spread", "candidate_score_weight"):
            if not 0 <= getattr(self, name) < float("inf"):
                raise ConfigError(f"{name} must be a finite number >= 0, got {getattr(self, name)}")
        if not 0 <= self.hard_fraction <= 1 or not (0 <= self.hard_weight < float("inf")):
            raise ConfigError(f"hard_fraction must be in [0, 1] and hard_weight finite >= 0, got "
                              f"{self.hard_fraction}, {self.hard_weight}")
        if not (self.optimum_weight >= 0 and self.optimum_weight < float("inf")):
            raise ConfigError(f"optimum_weight must be a finite number >= 0, got {self.optimum_weight}")
        if self.epochs < 1 or self.batch_size < 1 or self.grad_accum_steps < 1:
            raise ConfigError("epochs, batch_size and grad_accum_steps must be >= 1")
        if not self.lr > 0 or self.min_lr < 0 or not 0 < self.lr_factor < 1:
            raise ConfigError(f"bad learning-rate settings: lr={self.lr}, min_lr={self.min_lr}, factor={self.lr_factor}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ConfigError(f"lr_schedule must be one of {LR_SCHEDULES}, got {self.lr_schedule!r}")
        if self.mixed_precision not in MIXED_PRECISION:
            raise ConfigError(f"mixed_precision must be one of {MIXED_PRECISION}, got {self.mixed_precision!r}")
        if self.max_seconds is not None and not self.max_seconds >= 0:
            raise ConfigError(f"max_seconds must be >= 0 or None, got {self.max_seconds}")
        for name in ("max_steps_per_epoch", "max_val_steps", "max_steps", "early_stop_patience"):
            v = getattr(self, name)
            if v is not None and v < 1:
                raise ConfigError(f"{name} must be >= 1 or None, got {v}")

    def to_dict(self) -> dict:
        return asdict(self)
