"""Training losses: iPlanner's imperative loss with per-sample ESDF cost maps, and its own optimum."""

from dearllava.losses.imperative import (
    ImperativeLossConfig,
    LossTerms,
    fear_labels_from_costs,
    imperative_loss,
)
from dearllava.losses.optimum import LossOptConfig, LossOptResult, initial_keypoints, optimise_keypoints

__all__ = [
    "ImperativeLossConfig",
    "LossOptConfig",
    "LossOptResult",
    "LossTerms",
    "fear_labels_from_costs",
    "imperative_loss",
    "initial_keypoints",
    "optimise_keypoints",
]
