"""Names of the LoRA adapters on the one shared VLM backbone, defined here once.

Both adapters live on the same :class:`~dearllava.models.vlm.backbone.VLMBackbone` and are switched
with ``backbone.use(name)``; every module that names one imports it from here (the planner and its
checkpoints, the grounding adapter, the agent). Checkpoint folders store the name they were saved
under (``config.json``), so these strings are part of the on-disk format: do not rename them.
"""

from __future__ import annotations

#: The planning adapter: depth + goal -> trajectory (``VLMPlanner``).
PLANNING_ADAPTER = "planning"
#: The grounding adapter: RGB + query -> box (``models.grounding``).
GROUNDING_ADAPTER = "grounding"
#: Every adapter name the package uses.
ADAPTER_NAMES: tuple[str, ...] = (GROUNDING_ADAPTER, PLANNING_ADAPTER)
