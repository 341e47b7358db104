"""The data's configuration dataclasses, light (no torch): what the CLI builds its options from.

* :class:`ProcessorConfig` (and :data:`MODALITIES`): what a planner's images are turned into
  (used by :class:`dearllava.data.processor.Processor`);
* :class:`DatasetConfig` (and :data:`GOAL_CONFIG_FIELDS`): how image-goal pairs are made (used by
  :class:`dearllava.data.dataset.PlannerDataset`).

Both are re-exported by the modules that use them.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass, fields

import numpy as np

from dearllava.data.goals import GOAL_SOURCES, FreeSpaceSampling
from dearllava.errors import ConfigError

MODALITIES = ("depth", "rgb", "both")
"""Which images a processor handles: ``depth``, ``rgb`` or ``both`` (a dataset item with both)."""


@dataclass(frozen=True)
class ProcessorConfig:
    """What a planner's images are turned into.

    Attributes:
        max_depth_m: metres; depth beyond it is no return (0). The backbone image is depth divided
            by it (10.0, iPlanner's). ``math.inf`` keeps every finite non-negative depth.
        image_size: ``(H, W)`` pixels the images are resized to, or None to keep their size.
        modality: ``"depth"``, ``"rgb"`` or ``"both"``: which images are used (the backbone image
            takes one: ``depth`` or ``rgb``).
    """

    max_depth_m: float = 10.0
    image_size: tuple[int, int] | None = None
    modality: str = "depth"

    def __post_init__(self) -> None:
        if not (isinstance(self.max_depth_m, numbers.Real) and not isinstance(self.max_depth_m, (bool, np.bool_))
                and self.max_depth_m > 0):
            raise ConfigError(f"max_depth_m must be a positive number of metres, got {self.max_depth_m!r}")
        object.__setattr__(self, "max_depth_m", float(self.max_depth_m))
        if self.image_size is not None:
            size = tuple(self.image_size)
            if len(size) != 2 or not all(_is_int(v) and int(v) >= 1 for v in size):
                raise ConfigError(f"image_size must be (H, W) positive pixel counts, got {self.image_size!r}")
            object.__setattr__(self, "image_size", (int(size[0]), int(size[1])))
        if self.modality not in MODALITIES:
            raise ConfigError(f"modality must be one of {MODALITIES}, got {self.modality!r}")

    @property
    def uses_depth(self) -> bool:
        return self.modality in ("depth", "both")

    @property
    def uses_rgb(self) -> bool:
        return self.modality in ("rgb", "both")


def _is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))



@dataclass
class DatasetConfig:
    """How image-goal pairs are made (defaults: iPlanner's training config).

    Attributes:
        max_episode: furthest goal, in frames ahead (25).
        goal_step: frames between successive goals of one image (5).
        max_depth: metres; depth beyond it (and non-finite or negative depth) becomes 0 = no return
            (10.0; :mod:`dearllava.data.processor` does it).
        val_fraction: share of images in the validation split (0.1).
        seed: seed of the split (0); the split file is ``split_seed<seed>.json``.
        image_size: ``(H, W)`` pixels to resize images to, or None to keep the stored size.
            Images are resized bilinearly with anti-aliasing, as iPlanner's PIL/torchvision resize.
        modality: ``"depth"``, ``"rgb"`` or ``"both"``: which images an item carries.
        persist_split: write the split file into the folder (False: draw it in memory only).
        goal_source: ``"odometry"`` (iPlanner: later poses of the path), ``"freespace"`` (goals drawn
            from the cost map's free space around each frame) or ``"mixed"`` (see module doc).
        freespace_fraction: ``"mixed"`` only: probability that a pair takes the free-space goal (0.5).
        goal_min_distance / goal_max_distance: planar distance range of free-space goals from the
            robot, metres (0.5, 12.0); distances are drawn uniformly in it before the free-space test.
        goal_max_bearing: free-space goals lie within +- this bearing of the robot's heading,
            radians (pi: all around -- ahead, sides and behind).
        goal_max_cost: a free-space goal lies in a cell of cost <= this (0.25; on our cost scale 0.5
            means the robot touches an obstacle, so 0.25 leaves about 0.15 m of clearance).
        goal_reachable: free-space goals must lie in the robot's connected free component
            (4-connected cells of cost < ``goal_passable_cost``), i.e. the robot could drive there;
            this keeps goals out of closed rooms and off the outside of a building (True).
        goal_passable_cost: cost below which cells connect for ``goal_reachable`` (0.5).
        goal_stratify: goal k of each image is drawn in the k-th of ``len(aheads)`` equal distance
            bands of ``[goal_min_distance, goal_max_distance]`` (near and far goals for every image,
            distances close to uniform); False: each goal from the whole range (True).
        goal_seed: seed of the free-space goals (None: ``seed``).
    """

    max_episode: int = 25
    goal_step: int = 5
    max_depth: float = 10.0
    val_fraction: float = 0.1
    seed: int = 0
    image_size: tuple[int, int] | None = None
    modality: str = "depth"
    persist_split: bool = True
    goal_source: str = "odometry"
    freespace_fraction: float = 0.5
    goal_min_distance: float = 0.5
    goal_max_distance: float = 12.0
    goal_max_bearing: float = math.pi
    goal_max_cost: float = 0.25
    goal_reachable: bool = True
    goal_passable_cost: float = 0.5
    goal_stratify: bool = True
    goal_seed: int | None = None

    def __post_init__(self) -> None:
        if self.max_episode < 1 or self.goal_step < 1:
            raise ConfigError(f"max_episode and goal_step must be >= 1, got {self.max_episode}, {self.goal_step}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ConfigError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.modality not in MODALITIES:
            raise ConfigError(f"modality must be one of {MODALITIES}, got {self.modality!r}")
        if self.max_depth <= 0:
            raise ConfigError(f"max_depth must be positive, got {self.max_depth}")
        if self.image_size is not None:
            self.image_size = (int(self.image_size[0]), int(self.image_size[1]))
        if self.goal_source not in GOAL_SOURCES:
            raise ConfigError(f"goal_source must be one of {GOAL_SOURCES}, got {self.goal_source!r}")
        if not 0.0 <= self.freespace_fraction <= 1.0:
            raise ConfigError(f"freespace_fraction must be in [0, 1], got {self.freespace_fraction}")
        _ = self.freespace_sampling  # validates the goal_* fields

    @property
    def freespace_sampling(self) -> FreeSpaceSampling:
        """The ``goal_*`` fields as a :class:`~dearllava.data.goals.FreeSpaceSampling`."""
        return FreeSpaceSampling(
            min_distance=float(self.goal_min_distance),
            max_distance=float(self.goal_max_distance),
            max_bearing=float(self.goal_max_bearing),
            max_cost=float(self.goal_max_cost),
            reachable=bool(self.goal_reachable),
            passable_cost=float(self.goal_passable_cost),
            stratify=bool(self.goal_stratify),
        )

    def to_dict(self) -> dict:
        """JSON-ready fields (``image_size`` as a list or None)."""
        d = asdict(self)
        if d["image_size"] is not None:
            d["image_size"] = list(d["image_size"])
        return d

    @classmethod
    def from_dict(cls, data: dict) -> DatasetConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ConfigError."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError(f"unknown DatasetConfig fields {unknown}")
        return cls(**data)

    @property
    def processor_config(self) -> ProcessorConfig:
        """The :class:`~dearllava.data.processor.ProcessorConfig` of the items' images."""
        return ProcessorConfig(max_depth_m=self.max_depth, image_size=self.image_size, modality=self.modality)

    @property
    def aheads(self) -> list[int]:
        """Frame offsets of the goals of one image: ``range(1, max_episode + 1, goal_step)``."""
        return list(range(1, self.max_episode + 1, self.goal_step))


GOAL_CONFIG_FIELDS = (
    "goal_source", "freespace_fraction", "goal_min_distance", "goal_max_distance", "goal_max_bearing",
    "goal_max_cost", "goal_reachable", "goal_passable_cost", "goal_stratify", "goal_seed",
)
"""The :class:`DatasetConfig` fields of free-space goal sampling (saved with a run, kept by ``--resume``)."""
