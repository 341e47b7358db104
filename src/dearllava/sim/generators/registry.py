"""The generator registry: family name -> ``fn(seed) -> World``; the family modules register here.

Kept apart from the package's ``__init__`` (which imports the family modules on first use) so that
the family modules import this module, never the package that imports them.
"""

from __future__ import annotations

from collections.abc import Callable

from dearllava.sim.world import World

GENERATORS: dict[str, Callable[[int], World]] = {}


def register(name: str):
    """Decorator registering a generator ``fn(seed) -> World`` under ``name``."""

    def deco(fn):
        GENERATORS[name] = fn
        return fn

    return deco
