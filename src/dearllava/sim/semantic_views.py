"""Renders with per-pixel semantic labels (class with pose, colour) for pretraining a vision tower.

A real VLM's vision encoder arrives pretrained: its patch features already say *what* is where.
The shipped tiny backbone is random, so its patch features say almost nothing; this module gives
the simulator's answer to that: views of a world with, for every pixel, the index of the object's
class (people split by pose: standing, sitting, lying, walking) and of its named colour.
:class:`SemanticViewSet` is the labelled view set of some built-in worlds that
:mod:`dearllava.models.vlm.vision_pretrain` samples at the vision tokens' centres.

Views are drawn like the grounding samples' (:class:`dearllava.sim.grounding_samples.ViewSampler`:
a robot pose in free space that sees a chosen entity clearly, people weighted up), so the label
statistics match what the grounding adapter sees. Label maps are on the camera's pixel grid; poses
are ``T_world_base`` (world frame, metres).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from dearllava.errors import WorldError
from dearllava.sim.world import CLASS_NAMES, COLORS

#: People are labelled by pose: these classes replace ``person`` in the label vocabulary.
PERSON_POSES: tuple[str, ...] = ("standing", "sitting", "lying", "walking")

#: Class label vocabulary (index 0 ``none``: no entity, e.g. the sky).
SEMANTIC_CLASSES: tuple[str, ...] = ("none",) + tuple(CLASS_NAMES) + tuple(f"person_{p}" for p in PERSON_POSES)
#: Colour label vocabulary (index 0 ``none``: no named colour).
SEMANTIC_COLOURS: tuple[str, ...] = ("none",) + tuple(COLORS)


def entity_class_label(entity) -> int:
    """Index in :data:`SEMANTIC_CLASSES` of an entity (a person by its pose; walkers are ``person_walking``)."""
    name = str(entity.cls)
    if name == "person":
        pose = "walking" if entity.dynamic else str((entity.attributes or {}).get("pose") or "standing")
        name = f"person_{pose}" if pose in PERSON_POSES else "person"
    return SEMANTIC_CLASSES.index(name) if name in SEMANTIC_CLASSES else 0


def entity_colour_label(entity) -> int:
    """Index in :data:`SEMANTIC_COLOURS` of the entity's named colour (``attributes["color"]``), else 0."""
    colour = (entity.attributes or {}).get("color")
    return SEMANTIC_COLOURS.index(colour) if isinstance(colour, str) and colour in SEMANTIC_COLOURS else 0


def label_tables(world) -> tuple[np.ndarray, np.ndarray]:
    """Lookup arrays ``instance id -> class label`` and ``-> colour label`` (id 0 -> 0), uint8."""
    n = max((int(e.id) for e in world.entities), default=0) + 1
    cls, col = np.zeros(n, np.uint8), np.zeros(n, np.uint8)
    for e in world.entities:
        cls[e.id] = entity_class_label(e)
        col[e.id] = entity_colour_label(e)
    return cls, col


@dataclass
class SemanticView:
    """One view: ``rgb`` uint8 ``[H, W, 3]``, ``class_map`` / ``colour_map`` uint8 ``[H, W]`` (label
    indices), ``T_world_base`` 4x4 (world frame), ``time_s`` (s)."""

    rgb: np.ndarray
    class_map: np.ndarray
    colour_map: np.ndarray
    T_world_base: np.ndarray
    time_s: float


def semantic_views(world, camera, n_views: int, rng: np.random.Generator, person_weight: float = 3.0,
                   time_range_s: float = 30.0, mesh_colours: bool = False) -> Iterator[SemanticView]:
    """Yield ``n_views`` labelled views of ``world`` (each looking at a randomly chosen targetable
    entity, people ``person_weight`` times as likely; ``mesh_colours``: drawn with the meshes' own face
    colours, people's skin and clothes, see :class:`~dearllava.sim.camera.Renderer`). Raises
    :class:`WorldError` when the world has no targetable entity or no clear view can be found."""
    from dearllava.sim.grounding_queries import EntityFacts
    from dearllava.sim.grounding_samples import ViewSampler

    targets = [e for e in world.entities if EntityFacts.from_entity(e).targetable]
    if not targets:
        raise WorldError(f"world {world.name!r} has nothing to look at (no targetable entity)")
    weights = np.array([person_weight if e.cls == "person" else 1.0 for e in targets])
    weights = weights / weights.sum()
    sampler = ViewSampler(world, camera, mesh_colours=mesh_colours)
    cls_of, col_of = label_tables(world)
    made, attempts = 0, 0
    while made < n_views:
        attempts += 1
        if attempts > 20 * n_views + 20:
            raise WorldError(f"world {world.name!r}: only {made} clear views in {attempts - 1} attempts")
        entity = targets[rng.choice(len(targets), p=weights)]
        t = float(rng.uniform(0.0, time_range_s)) if time_range_s > 0 else 0.0
        got = sampler.sample(entity, rng, t)
        if got is None:
            continue
        T, frame, _ = got
        inst = frame.instance
        if inst.min() < 0 or inst.max() >= len(cls_of):  # an id no entity of the world has: never guess a label
            raise WorldError(f"world {world.name!r}: rendered instance ids {inst.min()}..{inst.max()} outside "
                             f"the entity ids 0..{len(cls_of) - 1}")
        yield SemanticView(frame.rgb.copy(), cls_of[inst], col_of[inst], T, t)
        made += 1


@dataclass
class SemanticViewSet:
    """``views_per_world`` labelled views (:func:`semantic_views`) of each built-in world in ``worlds``
    (``"office:1"``, ...), rendered with the grounding samples' camera at ``image_hw`` (H, W) and drawn
    with ``np.random.default_rng(seed)`` (one generator across the worlds, in order). Rendered anew
    at every iteration (deterministic); ``len()`` views; labels index :data:`SEMANTIC_CLASSES` /
    :data:`SEMANTIC_COLOURS` (``.classes`` / ``.colours``). ``mesh_colours``: people drawn with skin, shirt
    and trousers (:func:`semantic_views`; off: one colour per entity, as the shipped towers saw)."""

    worlds: list[str]
    views_per_world: int = 200
    image_hw: tuple[int, int] = (180, 320)
    seed: int = 0
    mesh_colours: bool = False
    classes: tuple[str, ...] = field(default=SEMANTIC_CLASSES, repr=False)
    colours: tuple[str, ...] = field(default=SEMANTIC_COLOURS, repr=False)

    def __len__(self) -> int:
        return len(self.worlds) * self.views_per_world

    def __iter__(self) -> Iterator[SemanticView]:
        from dearllava.sim.generators import build_world
        from dearllava.sim.grounding_samples import GroundingCollectConfig

        h, w = self.image_hw
        camera = GroundingCollectConfig(width=w, height=h).camera()
        rng = np.random.default_rng(self.seed)
        for spec in self.worlds:
            yield from semantic_views(build_world(spec), camera, self.views_per_world, rng,
                                      mesh_colours=self.mesh_colours)

    def describe(self) -> dict:
        """``worlds``, ``views_per_world``, ``image_hw``, ``mesh_colours`` (for the pretraining record)."""
        return {"worlds": list(self.worlds), "views_per_world": self.views_per_world, "image_hw": list(self.image_hw),
                "mesh_colours": self.mesh_colours}
