"""Training losses: iPlanner's imperative loss with per-sample ESDF cost maps."""

from dearllava.losses.imperative import (
    ImperativeLossConfig,
    LossTerms,
    fear_labels_from_costs,
    imperative_loss,
)

__all__ = ["ImperativeLossConfig", "LossTerms", "fear_labels_from_costs", "imperative_loss"]
