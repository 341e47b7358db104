"""One checkpoint API for every trainable model: ``Model.from_pretrained(dir, ...)`` and
``model.save_pretrained(dir)``.

=================================  ==========================================================
``PlannerNet``                     ``from_pretrained(dir, device="cpu")``
``VLMPlanner``                     ``from_pretrained(dir, device="cpu", backbone=None)``
``GroundingAdapter``               ``from_pretrained(dir, backbone=None, device="cpu")`` (attaches
                                   the adapter to ``backbone``, or to a new one named by the folder)
=================================  ==========================================================

``save_pretrained(dir)`` writes the folder (created) and returns its path. The older names stay as
thin aliases: ``save_checkpoint`` (the trainer's), ``PlannerNet.load_checkpoint``,
``load_plannernet``, ``load_vlm_planner``, ``save_grounding_checkpoint`` /
``load_grounding_checkpoint``; ``load_weights(dir)`` still loads a folder into an existing instance.

Every checkpoint's ``config.json`` names its model and the version of its folder layout::

    {"planner": "iplanner" | "vlm" | "grounding", "format_version": 1, ...}

``format_version`` (:data:`FORMAT_KEY`) is a positive integer counted per model (each model's
module holds its ``FORMAT_VERSION``; all are 1 today). It goes up by one when a model's folder
layout changes so that an older dearllava could not read it; a loader reads every version up to
its own and refuses a newer one with :class:`~dearllava.errors.CheckpointError`. Folders written
before the key existed still load: VLM planner folders wrote ``"format": 1`` (read as that
version), grounding folders wrote no version (read as 1); PlannerNet folders already wrote
``format_version``.
"""

from __future__ import annotations

from pathlib import Path

from dearllava.errors import CheckpointError, echo

#: The config.json key holding the folder layout's version.
FORMAT_KEY = "format_version"


def format_version(cfg: dict, path: str | Path, supported: int, legacy_key: str | None = None) -> int:
    """The checkpoint format version of ``cfg`` (read from ``path``), checked against ``supported``.

    ``cfg[FORMAT_KEY]``, else ``cfg[legacy_key]`` (a model's key before :data:`FORMAT_KEY`), else 1
    (folders from before versions were recorded). Raises :class:`CheckpointError` for a value that is
    not a positive integer or is newer than ``supported``.
    """
    key = FORMAT_KEY if FORMAT_KEY in cfg else legacy_key if legacy_key in cfg else None
    if key is None:
        return 1
    value = cfg[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise CheckpointError(f"{path}: {key} must be a positive integer, got {echo(value)}")
    if value > supported:
        raise CheckpointError(
            f"{path}: checkpoint {key} {value} is newer than this dearllava reads (up to {supported}); "
            "upgrade dearllava to load it"
        )
    return value
