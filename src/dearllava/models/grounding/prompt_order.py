"""Where the grounding prompt puts the user's query: the user-turn templates, without torch or numpy
(the CLI reads the choices for ``--prompt-order`` and :class:`~.adapter.GroundingAdapterConfig` its
default from here).

``image_first`` is LLaVA-1.6's own order, ``"USER: <image>\\n{query} ASSISTANT:"`` (the paper's).
``query_first`` puts the query before the image. In a causal language model only the tokens after the
query can read it: with the image first, the few tokens after the query must match it against every
image token; with the query first, every image token can attend to the query and tell whether it is
what the query names.
"""

from __future__ import annotations

from dearllava.errors import ConfigError

#: The user turn by where the query stands (one ``<image>`` placeholder the processor expands).
PROMPT_TEMPLATES = {
    "image_first": "USER: <image>\n{query} ASSISTANT:",
    "query_first": "USER: {query}\n<image> ASSISTANT:",
}
PROMPT_ORDERS = tuple(PROMPT_TEMPLATES)
DEFAULT_PROMPT_ORDER = "image_first"


def check_prompt_order(order: str) -> str:
    """``order`` when it is one of :data:`PROMPT_ORDERS`; raises :class:`ConfigError` otherwise."""
    if order not in PROMPT_TEMPLATES:
        raise ConfigError(f"prompt order must be one of {', '.join(PROMPT_ORDERS)}, got {order!r}")
    return order
