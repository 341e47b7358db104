"""Seeded procedural world generators, registered by family name; ``build_world("indoor:3")``.

Every generator is ``fn(seed: int) -> World`` (world frame, z up, metres, floor at z = 0), deterministic
per seed. Families: indoor, forest, office, campus, warehouse, maze.
"""

from __future__ import annotations

from dearllava.errors import WorldError, echo
from dearllava.sim.generators.registry import GENERATORS, register  # noqa: F401 - register re-exported
from dearllava.sim.world import World


def list_worlds() -> list[str]:
    _load()
    return sorted(GENERATORS)


def parse_spec(spec: str, seed: int | None = None) -> tuple[str, int]:
    """``"indoor:3"`` -> ("indoor", 3); ``"indoor"`` + seed -> ("indoor", seed or 0)."""
    name, _, s = str(spec).partition(":")
    if s:
        try:
            seed_from_spec = int(s)
        except ValueError:
            raise WorldError(f"bad world spec {echo(spec)}: seed must be an integer (NAME:SEED)") from None
        if seed is not None and seed != seed_from_spec:
            raise WorldError(f"world spec {echo(spec)} conflicts with seed {seed}")
        seed = seed_from_spec
    return name, int(seed or 0)


def build_world(spec: str, seed: int | None = None) -> World:
    """Build a built-in world from ``"NAME:SEED"`` (or ``NAME`` plus ``seed``)."""
    _load()
    name, seed = parse_spec(spec, seed)
    if name not in GENERATORS:
        raise WorldError(f"unknown world family {echo(name)}; known: {', '.join(sorted(GENERATORS))}")
    world = GENERATORS[name](seed)
    world.name = f"{name}:{seed}"
    world.meta.update({"family": name, "seed": seed})
    return world


def _load() -> None:
    from dearllava.sim.generators import indoor, maze, office, outdoor, warehouse  # noqa: F401
