"""World-seed conventions of the evaluation suites (re-exported by :mod:`dearllava.eval.suites`).

**World seeds >= 1000 are reserved for evaluation**; training data collection uses seeds below
1000, so no evaluation world is ever seen in training. Seeds 950-999 are reserved for closed-loop
model selection (the ``val`` suite): never collected for training, never used by an evaluation suite.
"""

from __future__ import annotations

EVAL_SEED_MIN = 1000
"""World seeds from here on are reserved for evaluation (training collection uses seeds below it)."""

SELECTION_SEEDS = range(950, 1000)
"""World seeds reserved for the closed-loop model-selection suite ``val`` (never collected for training,
never used by an evaluation suite)."""
