"""Import heavy modules only when used.

* :func:`resolve_registered`: name -> callable registries whose entries may be lazy
  ``"module:function"`` strings (the planner checkpoint loaders, :mod:`dearllava.models.registry`, and
  the trainer's model builders, :mod:`dearllava.train.factory`), so the VLM is imported only when used.
* :func:`lazy_exports`: a package's public names resolved from their submodules on first access, so
  that importing a light submodule (a config dataclass) does not import torch through the package.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping, MutableMapping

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


def lazy_exports(package: str, exports: Mapping[str, str]) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for a package whose public names live in submodules (PEP 562).

    ``exports`` maps each name to the submodule (relative to ``package``) that defines it; the
    submodule is imported on the first access of one of its names, and the value is cached in the
    package. So ``import dearllava.costmap.grid`` does not import the torch-based lookup beside it,
    while ``from dearllava.costmap import CostMapBank`` still works.
    """
    exports = dict(exports)

    def __getattr__(name: str) -> object:
        if name not in exports:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{exports[name]}"), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(exports))

    return __getattr__, __dir__
