"""Name -> callable registries whose entries may be lazy ``"module:function"`` strings.

Used by the planner checkpoint loaders (:mod:`dearllava.models.registry`) and the trainer's model
builders (:mod:`dearllava.train.factory`), so heavy modules (the VLM) are imported only when used.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, MutableMapping

from dearllava.errors import ConfigError, echo


def resolve_registered(registry: MutableMapping[str, str | Callable], name: str, what: str = "planner") -> Callable:
    """The callable registered as ``name``, importing a ``"module:function"`` entry once (cached back)."""
    if name not in registry:
        raise ConfigError(f"unknown {what} {echo(name)} (known: {', '.join(sorted(registry))})")
    entry = registry[name]
    if isinstance(entry, str):
        module_name, _, func = entry.partition(":")
        try:
            entry = getattr(importlib.import_module(module_name), func)
        except (ImportError, AttributeError) as exc:
            raise ConfigError(f"{what} {name!r}: {registry[name]!r} is not available ({exc})") from None
        registry[name] = entry
    return entry
