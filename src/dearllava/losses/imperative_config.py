"""The imperative loss's weights and thresholds (light: no torch, so the CLI builds its options fast)."""

from __future__ import annotations

from dataclasses import dataclass

from dearllava.errors import ConfigError


@dataclass
class ImperativeLossConfig:
    """Weights and thresholds of the imperative loss (defaults: the paper's / iPlanner's values).

    Attributes:
        alpha: obstacle-cost weight (0.5).
        beta: goal weight (5.0).
        gamma: motion-smoothness weight (2.0).
        fear_weight: lambda, weight of the fear BCE (1.0).
        fear_ahead_dist: path length (metres) inspected for the fear label (2.0).
        obstacle_threshold: cost above which a point counts as a collision (0.5).
        height_weight: optional terrain-height term weight (0.0 = off; needs ground layers).
        cost_mode: cost-map interpolation, "bicubic" (iPlanner) or "bilinear".
        fear_eps: mu is clamped to ``[eps, 1 - eps]`` inside the BCE.
    """

    alpha: float = 0.5
    beta: float = 5.0
    gamma: float = 2.0
    fear_weight: float = 1.0
    fear_ahead_dist: float = 2.0
    obstacle_threshold: float = 0.5
    height_weight: float = 0.0
    cost_mode: str = "bicubic"
    fear_eps: float = 1e-6

    def __post_init__(self) -> None:
        if self.cost_mode not in ("bicubic", "bilinear"):
            raise ConfigError(f"cost_mode must be 'bicubic' or 'bilinear', got {self.cost_mode!r}")
        if not 0 < self.fear_eps < 0.5:
            raise ConfigError(f"fear_eps must be in (0, 0.5), got {self.fear_eps}")
