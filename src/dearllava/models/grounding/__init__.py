"""Natural-language target grounding: the ``grounding`` LoRA adapter on the shared VLM backbone.

* :mod:`.answer`: the answer text format (``"[x1, y1, x2, y2]"`` or ``"not found"``) and a parser
  that never raises.
* :mod:`.projection`: box centroid + median window depth -> goal in the world frame.
"""

from dearllava.models.grounding.answer import NOT_FOUND, Box, GroundingAnswer, format_answer, iou, parse_answer
from dearllava.models.grounding.projection import ProjectedGoal, ProjectionConfig, project_box

__all__ = [
    "NOT_FOUND",
    "Box",
    "GroundingAnswer",
    "ProjectedGoal",
    "ProjectionConfig",
    "format_answer",
    "iou",
    "parse_answer",
    "project_box",
]
