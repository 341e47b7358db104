"""The two-phase closed-loop agent: grounding (RGB LoRA) -> world goal -> planning (depth LoRA + head).

* :class:`Agent` / :class:`AgentConfig` / :class:`AgentResult` (:mod:`.agent`);
* :data:`DEFAULT_CHECKPOINT_ROOT`, :func:`resolve_checkpoints` (:mod:`.checkpoints`);
* :func:`trial_indicators` (I, R, S, SR of the paper's real-world table; :mod:`.indicators`);
* :func:`write_trace` (camera frames with the box, top view, indicators JSON; :mod:`.trace`).
* :func:`run_realworld` (the agent on the ``realworld`` suite's trials, the I/R/S/SR table; :mod:`.realworld`).
"""

from dearllava.agent.checkpoints import DEFAULT_CHECKPOINT_ROOT, resolve_checkpoints

__all__ = ["DEFAULT_CHECKPOINT_ROOT", "resolve_checkpoints"]
