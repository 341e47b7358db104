"""Natural-language target grounding: the ``grounding`` LoRA adapter on the shared VLM backbone.

* :mod:`.answer`: the answer text format (``"[x1, y1, x2, y2]"`` or ``"not found"``) and a parser
  that never raises.
* :mod:`.projection`: box + depth -> goal in the world frame (rules ``depth_mode``, the default, and
  ``centre_window``); their goal error on re-rendered held-out views is :mod:`dearllava.eval.goal_error`
  (it renders with the simulator, which models never import).
* :mod:`.prompt`: prompt = the user's query in the LLaVA conversation format; labels on the answer only.
* :mod:`.adapter`: :class:`GroundingAdapterConfig`, :func:`add_grounding_adapter` (peft LoRA next to ``planning``).
* :mod:`.train`: the answer-token loss and the adapter's parameter groups (the loop is the shared trainer's:
  :mod:`dearllava.train.grounding`).
* :mod:`.inference`: :class:`Grounder` (greedy ``generate`` + parse; optional test-time views:
  :mod:`.mirror`, the mirror image and shifted copies, and :mod:`.zoom`, a crop around a small box).
* :mod:`.metrics`: accuracy at IoU >= 0.5, "not found" precision / recall.
* :mod:`.checkpoint`: save / load the adapter with a ``config.json``.

Torch/peft-heavy modules are imported lazily by their users; the names below load their module on first use.
"""

from dearllava.lazy import lazy_exports

# name -> submodule: imported on first use, so that a light module of this package (e.g. :mod:`.prompt_order`,
# read by the CLI) loads without numpy
_EXPORTS = {
    "NOT_FOUND": "answer",
    "Box": "answer",
    "GroundingAnswer": "answer",
    "format_answer": "answer",
    "iou": "answer",
    "parse_answer": "answer",
    "PROJECTION_RULES": "projection",
    "ProjectedGoal": "projection",
    "ProjectionConfig": "projection",
    "project_box": "projection",
}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
__all__ = list(_EXPORTS)
