"""Where the agent's trained adapters live, and how a ``--checkpoint DIR`` is resolved.

A checkpoint root holds two folders::

    <root>/planning/    VLM planner checkpoint (planning LoRA + trajectory head + <goal> encoder)
    <root>/grounding/   grounding adapter checkpoint (see dearllava.models.grounding.checkpoint)

The shipped root is :data:`DEFAULT_CHECKPOINT_ROOT` (package data ``dearllava/assets/checkpoints``).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from dearllava.errors import CheckpointError

PLANNING_DIR = "planning"
GROUNDING_DIR = "grounding"


def default_checkpoint_root() -> Path:
    """``dearllava/assets/checkpoints`` inside the installed package."""
    return Path(str(resources.files("dearllava") / "assets" / "checkpoints"))


#: The shipped checkpoints (both adapters trained on the `tiny-sim` backbone).
DEFAULT_CHECKPOINT_ROOT = default_checkpoint_root()


def resolve_checkpoints(root=None, planning=None, grounding=None) -> tuple[Path, Path]:
    """``(planning_dir, grounding_dir)`` from a root (default: shipped) or explicit folders.

    Raises :class:`CheckpointError` naming the missing adapter and how to make it.
    """
    base = Path(root) if root is not None else DEFAULT_CHECKPOINT_ROOT
    p = Path(planning) if planning is not None else base / PLANNING_DIR
    g = Path(grounding) if grounding is not None else base / GROUNDING_DIR
    if not (p / "config.json").is_file():
        raise CheckpointError(
            f"adapter 'planning' missing: no VLM planner checkpoint at {p} "
            f"(train one with `dearllava train --planner vlm ... --out DIR` and pass --checkpoint)"
        )
    if not (g / "config.json").is_file():
        raise CheckpointError(
            f"adapter 'grounding' missing: no grounding checkpoint at {g} "
            f"(train one with `dearllava train --planner grounding ... --out DIR` and pass --checkpoint)"
        )
    return p, g
