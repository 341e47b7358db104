"""Training losses: iPlanner's imperative loss with per-sample ESDF cost maps, and its own optimum."""

from dearllava.lazy import lazy_exports

# name -> submodule: imported on first use (the torch-based ones stay unimported for light users)
_EXPORTS = {
    "ImperativeLossConfig": "imperative_config",
    "LossOptConfig": "optimum",
    "LossOptResult": "optimum",
    "LossTerms": "imperative",
    "fear_labels_from_costs": "imperative",
    "imperative_loss": "imperative",
    "initial_keypoints": "optimum",
    "optimise_keypoints": "optimum",
}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
__all__ = list(_EXPORTS)
