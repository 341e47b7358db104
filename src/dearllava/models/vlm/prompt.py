"""The planning prompt, the reserved ``<goal>`` token and the two goal encodings.

* ``text`` (the paper): the goal's robot-frame coordinates are written in the prompt next to
  ``<goal>``: ``"x=3.20 y=-1.05 z=0.00 <goal>"`` (metres, two decimals). ``<goal>`` closes the
  coordinates so that, in a causal language model, its hidden state can summarise them (the
  trajectory head's pooling starts on that token, see ``VLMPlannerConfig.pool_init``).
* ``embedding``: only ``<goal>`` appears in the prompt; its input embedding is replaced by a learned
  vector plus a learned linear projection of ``(x, y, z)`` (:class:`dearllava.models.vlm.goal.GoalEncoder`).

In both encodings the ``<goal>`` token's input embedding is a trained vector (saved with the
checkpoint); the base embedding matrix stays frozen.
"""

from __future__ import annotations

import numpy as np

from dearllava.errors import ConfigError

GOAL_TOKEN = "<goal>"
IMAGE_PLACEHOLDER = "<image>"
GOAL_ENCODINGS = ("text", "embedding")

#: Vicuna v1.x / LLaVA-v1.6-vicuna conversation format with the planning instruction.
#: ``{image}`` becomes the processor's image token(s), ``{goal}`` the goal text.
DEFAULT_TEMPLATE = (
    "A chat between a curious human and an artificial intelligence assistant. The assistant gives "
    "helpful, detailed, and polite answers to the human's questions. USER: {image}\n"
    "You are the planner of a ground robot looking at this depth image. Plan a smooth, collision-free "
    "path to the goal {goal} given in the robot frame (x forward, y left, z up, metres). ASSISTANT:"
)


#: A short planning prompt (13 text tokens on the tiny tokenizer against 87 for the default): the
#: system preamble and instruction dominate the sequence at tiny scale, where the image has ~100-230
#: tokens; beyond the paper, measured in ``docs/vlm-planner.md``.
SHORT_TEMPLATE = "USER: {image}\nPlan a path to the goal {goal}. ASSISTANT:"

#: The short prompt with the goal before the image (beyond the paper): in a causal language model an
#: image token can then attend to ``<goal>``, so the depth features can depend on where the goal is;
#: with the image first only the tokens after it can relate the two (measured in ``docs/vlm-planner.md``).
SHORT_GOAL_FIRST_TEMPLATE = "USER: Plan a path to the goal {goal}.\n{image} ASSISTANT:"

#: The name of :data:`DEFAULT_TEMPLATE` (the paper's prompt) in :data:`PROMPT_TEMPLATES`.
DEFAULT_PROMPT = "paper"
#: Named prompt templates (``dearllava train --planner vlm --prompt NAME``).
PROMPT_TEMPLATES = {DEFAULT_PROMPT: DEFAULT_TEMPLATE, "short": SHORT_TEMPLATE, "short_goal_first": SHORT_GOAL_FIRST_TEMPLATE}


def format_goal(goal_xyz, encoding: str) -> str:
    """Goal text for one goal ``[3]`` (robot base frame, metres) in ``encoding``."""
    if encoding not in GOAL_ENCODINGS:
        raise ConfigError(f"goal encoding must be one of {GOAL_ENCODINGS}, got {encoding!r}")
    if encoding == "embedding":
        return GOAL_TOKEN
    x, y, z = (float(v) for v in np.asarray(goal_xyz, dtype=np.float64).reshape(3))
    # "+0.00" style would add a token; write "-0.00" as "0.00".
    fx, fy, fz = (f"{v:.2f}" if round(v, 2) != 0 else "0.00" for v in (x, y, z))
    return f"x={fx} y={fy} z={fz} {GOAL_TOKEN}"


def build_prompt(goal_text: str, image_text: str, template: str = DEFAULT_TEMPLATE) -> str:
    """The full prompt string (``image_text`` = the image token repeated as the processor requires)."""
    if "{goal}" not in template or "{image}" not in template:
        raise ConfigError("a planning prompt template needs both '{image}' and '{goal}'")
    return template.replace("{image}", image_text).replace("{goal}", goal_text)


def ensure_goal_token(tokenizer, model) -> int:
    """Add ``<goal>`` to ``tokenizer`` as one special token (if absent) and make the embedding fit.

    The input/output embeddings are resized only when the new id does not fit
    (llava-hf's 7B vocab is already padded to 32064 rows, the tiny one is exact and grows by one).
    The new row's initial value does not matter: the planner overwrites ``<goal>``'s input
    embedding with its trained vector. Returns the token id.
    """
    from tokenizers import AddedToken

    if GOAL_TOKEN not in tokenizer.get_vocab():
        tokenizer.add_tokens([AddedToken(GOAL_TOKEN, special=True, normalized=False)], special_tokens=True)
    goal_id = tokenizer.convert_tokens_to_ids(GOAL_TOKEN)
    ids = tokenizer(f"a {GOAL_TOKEN} b", add_special_tokens=False)["input_ids"]
    if ids.count(goal_id) != 1:
        raise ConfigError(f"{GOAL_TOKEN} is not a single token of this tokenizer (got ids {ids})")
    rows = model.get_input_embeddings().num_embeddings
    if goal_id >= rows:
        model.resize_token_embeddings(len(tokenizer), mean_resizing=False)
    return goal_id
