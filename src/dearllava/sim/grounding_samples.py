"""Grounding training/evaluation samples from simulator renders (RGB + instance masks).

For a target entity a camera pose is sampled that looks at it (:func:`sample_view`); the render's
instance mask gives the target's box (bounding box of its visible pixels, normalised). Targets that
are tiny or heavily occluded / cut by the image border are skipped (:class:`Visibility`). Each
kept view yields positive samples (queries that name the target and no other entity in view, see
:mod:`dearllava.sim.grounding_queries`, including view-relative level-2 queries such as "the person on
the left") and, with probability ``negative_fraction``, a negative ("not found") sample: a query that
matches nothing in view (half of them *hard*: an entity in view with one fact changed).

Each query is said as its canonical text or, with probability ``paraphrase_prob``, in other words
(:func:`~dearllava.sim.grounding_queries.phrasings`). With a
:class:`~dearllava.sim.grounding_queries.ParaphraseSplit` (``grounding collect --paraphrase-split``),
training samples never use a held-out phrasing, and validation samples use one half of the time
(where the query has one); each sample records ``extra["phrasing"]`` (``seen`` / ``heldout``),
``extra["units"]`` and ``extra["canonical"]``.

Everything is world frame (z up, metres); poses are ``T_world_base``; images are on the camera's
pixel grid. Samples are written through :class:`dearllava.data.grounding.GroundingSampleWriter`
(images + JSONL) so training never re-renders.
"""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass, field

import numpy as np

from dearllava.errors import ConfigError, WorldError
from dearllava.geometry.camera import PinholeCamera
from dearllava.geometry.frames import camera_mount, invert_transform, matrix_to_pose7, se2_to_matrix
from dearllava.sim.grounding_queries import (
    EntityFacts,
    ParaphraseSplit,
    Phrasing,
    ViewEntity,
    hard_negative_queries,
    negative_queries,
    phrasings,
    unique_queries,
    view_relative_queries,
)

log = logging.getLogger(__name__)


@dataclass
class Visibility:
    """How much of an entity a render shows.

    Attributes:
        pixels: visible pixels of the entity's instance mask.
        box_px: ``(x1, y1, x2, y2)`` pixel edges of the visible mask (None if not visible).
        projected_px: pixel-edge box of the entity's projected mesh vertices clipped to the image
            (what would be seen without occluders).
        visible_fraction: area of ``box_px`` / area of ``projected_px`` (1 = unoccluded extent).
        in_image_fraction: clipped / unclipped projected box area (1 = not cut by the image border).
    """

    pixels: int
    box_px: tuple[int, int, int, int] | None
    projected_px: tuple[float, float, float, float] | None
    visible_fraction: float
    in_image_fraction: float

    def normalised_box(self, width: int, height: int) -> list[float] | None:
        if self.box_px is None:
            return None
        x1, y1, x2, y2 = self.box_px
        return [x1 / width, y1 / height, x2 / width, y2 / height]


@dataclass
class VisibilityRule:
    """When a target counts as clearly visible (defaults: a usable grounding label).

    Attributes:
        min_pixels_frac: fewest visible pixels as a fraction of the image (0.003 = 0.3 %).
        min_side_frac: smallest box side as a fraction of the image side (0.03).
        min_visible_fraction: visible / projected box area (0.5: at most half occluded).
        min_in_image_fraction: projected box inside the image (0.7).
    """

    min_pixels_frac: float = 0.003
    min_side_frac: float = 0.03
    min_visible_fraction: float = 0.5
    min_in_image_fraction: float = 0.7

    def ok(self, v: Visibility, camera: PinholeCamera) -> bool:
        if v.box_px is None:
            return False
        x1, y1, x2, y2 = v.box_px
        return (
            v.pixels >= self.min_pixels_frac * camera.width * camera.height
            and (x2 - x1) >= self.min_side_frac * camera.width
            and (y2 - y1) >= self.min_side_frac * camera.height
            and v.visible_fraction >= self.min_visible_fraction
            and v.in_image_fraction >= self.min_in_image_fraction
        )


def mask_box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """Pixel-edge bounding box ``(x1, y1, x2, y2)`` of a boolean mask (x2/y2 = last index + 1)."""
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    return int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1


def entity_visibility(entity, instance: np.ndarray, camera: PinholeCamera, T_world_camera: np.ndarray,
                      time_s: float = 0.0) -> Visibility:
    """:class:`Visibility` of ``entity`` in a render (``instance`` ``[H, W]`` ids) from ``T_world_camera``."""
    mask = instance == entity.id
    pixels = int(mask.sum())
    box = mask_box(mask) if pixels else None
    verts = np.asarray(entity.mesh_at(time_s).vertices, dtype=np.float64)
    T_cw = invert_transform(T_world_camera)
    pc = verts @ T_cw[:3, :3].T + T_cw[:3, 3]
    pc = pc[pc[:, 2] > 0.05]
    if len(pc) == 0:
        return Visibility(pixels, box, None, 0.0, 0.0)
    uv, _ = camera.project(pc)
    # pixel-centre coords -> pixel-edge coords (+0.5)
    ux1, vy1 = uv.min(axis=0) + 0.5
    ux2, vy2 = uv.max(axis=0) + 0.5
    full = max(ux2 - ux1, 1e-6) * max(vy2 - vy1, 1e-6)
    cx1, cy1 = max(ux1, 0.0), max(vy1, 0.0)
    cx2, cy2 = min(ux2, camera.width), min(vy2, camera.height)
    if cx2 <= cx1 or cy2 <= cy1:
        return Visibility(pixels, box, None, 0.0, 0.0)
    clipped = (cx2 - cx1) * (cy2 - cy1)
    vis = 0.0
    if box is not None:
        vis = min(1.0, (box[2] - box[0]) * (box[3] - box[1]) / clipped)
    return Visibility(pixels, box, (cx1, cy1, cx2, cy2), float(vis), float(min(1.0, clipped / full)))


@dataclass
class ViewSampling:
    """How camera poses looking at a target are drawn (metres, radians).

    Attributes:
        min_distance / max_distance: robot-to-target distance range (1.5 .. 7 m).
        yaw_jitter_frac: yaw noise as a fraction of the horizontal half field of view (0.6), so the
            target is not always centred.
        clearance: robot position must be this far from static obstacles (0.55 m: the Hunter SE's
            half diagonal is ~0.6 m, so the robot fits in most directions).
        tries: candidate poses per call.
        camera_height / camera_tilt: camera mount (the episode default: 0.5 m, level).
    """

    min_distance: float = 1.5
    max_distance: float = 7.0
    yaw_jitter_frac: float = 0.6
    clearance: float = 0.55
    tries: int = 30
    camera_height: float = 0.5
    camera_tilt: float = 0.0


class ViewSampler:
    """Samples robot poses that see a given entity clearly (renders to check). ``mesh_colours``: the
    renderer made here draws the meshes' own face colours (:class:`~dearllava.sim.camera.Renderer`)."""

    def __init__(self, world, camera: PinholeCamera, sampling: ViewSampling | None = None,
                 rule: VisibilityRule | None = None, renderer=None, mesh_colours: bool = False):
        sampling = ViewSampling() if sampling is None else sampling
        rule = VisibilityRule() if rule is None else rule
        from dearllava.sim.camera import Renderer
        from dearllava.sim.freespace import navigable_mask

        self.world = world
        self.camera = camera
        self.sampling = sampling
        self.rule = rule
        self.T_base_camera = camera_mount(sampling.camera_height, sampling.camera_tilt)
        self.renderer = renderer or Renderer(world, camera, self.T_base_camera, mesh_colours=mesh_colours)
        self.T_base_camera = self.renderer.T_base_camera
        self.free_mask, self.grid = navigable_mask(world, clearance=sampling.clearance, resolution=0.1)

    def _free(self, xy) -> bool:
        ij = self.grid.world_to_index(np.asarray(xy)[None])[0]
        nx, ny = self.free_mask.shape
        return bool(0 <= ij[0] < nx and 0 <= ij[1] < ny and self.free_mask[ij[0], ij[1]])

    def sample(self, entity, rng: np.random.Generator, time_s: float = 0.0):
        """``(T_world_base, frame, visibility)`` of a view that shows ``entity`` clearly, or None."""
        s = self.sampling
        target = entity.position_at(time_s)[:2]
        hfov = math.atan2(self.camera.width / 2.0, self.camera.fx)
        for _ in range(s.tries):
            d = rng.uniform(s.min_distance, s.max_distance)
            phi = rng.uniform(-math.pi, math.pi)
            xy = target + d * np.array([math.cos(phi), math.sin(phi)])
            if not self._free(xy):
                continue
            yaw = math.atan2(target[1] - xy[1], target[0] - xy[0]) + rng.uniform(-1, 1) * s.yaw_jitter_frac * hfov
            T = se2_to_matrix(float(xy[0]), float(xy[1]), float(yaw))
            frame = self.renderer.render(T, time_s)
            vis = entity_visibility(entity, frame.instance, self.camera, T @ self.T_base_camera, time_s)
            if self.rule.ok(vis, self.camera):
                return T, frame, vis
        return None


@dataclass
class GroundingCollectConfig:
    """Options of :func:`collect_grounding_samples`.

    Attributes:
        views_per_world: kept views per world (60). positives_per_view: queries per view (2).
        negative_fraction: probability that a view also yields a "not found" sample (0.35).
        level2_weight: sampling weight of level-2 queries relative to level-1 (3.0: they are rarer).
        person_weight: how much more often people are chosen as view targets than objects (4.0).
        relation_weight: how much more often entities with a place ("at the lab desk", "next to
            the bench": the people of the use cases) are chosen as view targets, and queries that
            name a place ("person sitting at the desk") are drawn, positives and negatives
            alike, against the other queries of their level (1.0, the earlier views). With 1.0 such
            queries are rare where the place itself is a target: an office has two people at desks
            among ~230 targets, its views held 17 "desk" queries per "person ... at the desk" one,
            and the adapter learned to box the desk.
        width / height: render size (pixels); the intrinsics are the iPlanner simulator camera
            resized to it (default 640 x 360, the episode camera).
        time_range_s: render times are drawn from [0, time_range_s) so walking people move (30 s).
        paraphrase_prob: probability that a sample's query is said in other words (a phrasing other
            than the canonical text, among those its split allows) (0.5).
        heldout_share: validation with a paraphrase split: probability that a sample uses a held-out
            phrasing, where its query has one (0.5).
        hard_negative_share: probability that a negative is a hard one (an in-view entity with one
            fact changed), where the view has one (0.5).
        view_queries: also write view-relative level-2 queries ("the person on the left") (True).
        mesh_colours: render people with skin-coloured heads and forearms, shirt and trousers (the meshes'
            own face colours, :class:`~dearllava.sim.camera.Renderer`) (False: one colour per entity, the
            renders every shipped adapter was trained and measured on).
        sampling / rule: view sampling and visibility rule.
    """

    views_per_world: int = 60
    positives_per_view: int = 2
    negative_fraction: float = 0.35
    level2_weight: float = 3.0
    person_weight: float = 4.0
    relation_weight: float = 1.0
    width: int = 640
    height: int = 360
    time_range_s: float = 30.0
    paraphrase_prob: float = 0.5
    heldout_share: float = 0.5
    hard_negative_share: float = 0.5
    view_queries: bool = True
    mesh_colours: bool = False
    sampling: ViewSampling = field(default_factory=ViewSampling)
    rule: VisibilityRule = field(default_factory=VisibilityRule)

    def __post_init__(self) -> None:
        if self.views_per_world < 1 or self.positives_per_view < 0 or not 0 <= self.negative_fraction <= 1:
            raise ConfigError(f"invalid GroundingCollectConfig: {self}")
        if not (self.level2_weight > 0 and self.person_weight > 0 and self.relation_weight > 0):
            raise ConfigError(f"GroundingCollectConfig weights must be > 0: {self}")
        if not all(0 <= v <= 1 for v in (self.paraphrase_prob, self.heldout_share, self.hard_negative_share)):
            raise ConfigError(f"invalid GroundingCollectConfig probabilities: {self}")

    def camera(self) -> PinholeCamera:
        from dearllava.geometry.camera import IPLANNER_SIM_CAMERA

        cam = IPLANNER_SIM_CAMERA
        return cam if (self.width, self.height) == (cam.width, cam.height) else cam.resized(self.width, self.height)

    def to_dict(self) -> dict:
        return asdict(self)


def _pick(rng, queries, config: GroundingCollectConfig, k):
    """``k`` distinct queries drawn by ``config.level2_weight`` and ``config.relation_weight``."""
    if not queries or k <= 0:
        return []
    w = np.array([(config.level2_weight if q.level == 2 else 1.0)
                  * (config.relation_weight if q.relation is not None else 1.0) for q in queries], dtype=float)
    k = min(k, len(queries))
    idx = rng.choice(len(queries), size=k, replace=False, p=w / w.sum())
    return [queries[i] for i in idx]


ROLES = ("train", "val")


def choose_phrasing(rng: np.random.Generator, text: str, config: GroundingCollectConfig,
                    split: ParaphraseSplit | None = None, role: str = "train") -> tuple[Phrasing, str | None]:
    """How a sample says the canonical query ``text``: ``(phrasing, tag)``.

    Without a split: the canonical text, or with probability ``paraphrase_prob`` a random other
    phrasing; ``tag`` None. With a split, ``role="train"`` never picks a held-out phrasing (tag
    ``seen``); ``role="val"`` picks a held-out one with probability ``heldout_share`` where the text
    has one (tag ``heldout``), else a seen one as in training (tag ``seen``).
    """
    if role not in ROLES:
        raise ConfigError(f"role must be one of {ROLES}, got {role!r}")
    alts = phrasings(text)
    canonical, others = alts[0], alts[1:]
    if split is None:
        if others and rng.random() < config.paraphrase_prob:
            return others[int(rng.integers(len(others)))], None
        return canonical, None
    seen = [a for a in others if not split.is_heldout(a)]
    if role == "val":
        held = [a for a in others if split.is_heldout(a)]
        if held and rng.random() < config.heldout_share:
            return held[int(rng.integers(len(held)))], "heldout"
    if seen and rng.random() < config.paraphrase_prob:
        return seen[int(rng.integers(len(seen)))], "seen"
    return canonical, "seen"


def _view_entities(world, facts, ids, instance, camera, T_wc, t, rule) -> dict[int, ViewEntity]:
    """:class:`ViewEntity` of every targetable entity with pixels in a render."""
    h, w = instance.shape
    cam_xyz = np.asarray(T_wc)[:3, 3]
    out = {}
    for i in ids:
        f = facts.get(i)
        if f is None or not f.targetable:
            continue
        e = world.entity(i)
        v = entity_visibility(e, instance, camera, T_wc, t)
        box = None if v.box_px is None else tuple(v.normalised_box(w, h))
        dist = float(np.linalg.norm(np.asarray(e.position_at(t), dtype=np.float64)[:3] - cam_xyz))
        out[i] = ViewEntity(f, box, dist, bool(rule.ok(v, camera)))
    return out


def collect_world_samples(world, writer, rng: np.random.Generator, config: GroundingCollectConfig,
                          world_name: str | None = None, split: ParaphraseSplit | None = None,
                          role: str = "train") -> dict:
    """Render ``config.views_per_world`` views of ``world`` and add their samples to ``writer``.

    ``split`` / ``role``: the paraphrase split and whether these are training or validation samples
    (:func:`choose_phrasing`). Returns counts ``{"views", "positives", "negatives", "skipped_views",
    "heldout_phrasings", "hard_negatives", "view_relative"}``.
    """
    from dearllava.data.grounding import GroundingSample

    camera = config.camera()
    facts = {e.id: EntityFacts.from_entity(e) for e in world.entities}
    targets = [e for e in world.entities if facts[e.id].targetable]
    if not targets:
        raise WorldError(f"world {world.name!r} has no grounding targets (classes {sorted({e.cls for e in world.entities})})")
    weights = np.array([(config.person_weight if e.cls == "person" else 1.0)
                        * (config.relation_weight if facts[e.id].relation is not None else 1.0) for e in targets])
    sampler = ViewSampler(world, camera, config.sampling, config.rule, mesh_colours=config.mesh_colours)
    name = world_name or world.name
    counts = {"views": 0, "positives": 0, "negatives": 0, "skipped_views": 0, "heldout_phrasings": 0,
              "hard_negatives": 0, "view_relative": 0}
    attempts = 0
    while counts["views"] < config.views_per_world and attempts < 4 * config.views_per_world:
        attempts += 1
        target = targets[rng.choice(len(targets), p=weights / weights.sum())]
        t = float(rng.uniform(0.0, config.time_range_s)) if config.time_range_s > 0 else 0.0
        got = sampler.sample(target, rng, t)
        if got is None:
            counts["skipped_views"] += 1
            continue
        T, frame, _ = got
        ids = [int(i) for i in np.unique(frame.instance) if i > 0]
        in_view = [facts[i] for i in ids if i in facts]
        T_wc = T @ sampler.T_base_camera
        clear = []
        for e in (world.entity(i) for i in ids):
            if facts[e.id].targetable:
                v = entity_visibility(e, frame.instance, camera, T_wc, t)
                if config.rule.ok(v, camera):
                    clear.append((e, v))
        view_ents = _view_entities(world, facts, ids, frame.instance, camera, T_wc, t, config.rule) \
            if config.view_queries else {}
        positives = []
        for e, v in clear:
            for q in unique_queries(facts[e.id], in_view):
                positives.append((q, e, v))
            if e.id in view_ents:
                for q in view_relative_queries(view_ents[e.id], list(view_ents.values())):
                    positives.append((q, e, v))
        chosen_pos = []
        # the view's target first, then any other clearly visible entity with a unique query
        own = [p for p in positives if p[1].id == target.id]
        rest = [p for p in positives if p[1].id != target.id]
        for pool in (own, rest):
            need = config.positives_per_view - len(chosen_pos)
            qs = _pick(rng, [p[0] for p in pool], config, need)
            chosen_pos.extend(p for p in pool if p[0] in qs)
        negs = []
        if rng.random() < config.negative_fraction:
            hard = hard_negative_queries(in_view)
            if hard and rng.random() < config.hard_negative_share:
                negs = [(q, "hard") for q in _pick(rng, hard, config, 1)]
            else:
                negs = [(q, "absent") for q in
                        _pick(rng, negative_queries(list(facts.values()), in_view), config, 1)]
        if not chosen_pos and not negs:
            counts["skipped_views"] += 1
            continue
        image = writer.add_image(frame.rgb)
        odom = [round(float(x), 6) for x in matrix_to_pose7(T)]
        def said(q):
            ph, tag = choose_phrasing(rng, q.text, config, split, role)
            extra = {"canonical": q.text, "units": list(ph.units)}
            if tag is not None:
                extra["phrasing"] = tag
                counts["heldout_phrasings"] += tag == "heldout"
            if q.view is not None:
                extra["view"] = q.view
            if q.relation is not None:
                extra["relation"] = q.relation
            return ph.text, extra

        for q, e, v in chosen_pos[: config.positives_per_view]:
            box = [round(b, 5) for b in v.normalised_box(camera.width, camera.height)]
            text, extra = said(q)
            writer.add(GroundingSample(image, text, box, q.level, e.id, name, odom, t,
                                       {"pixels": v.pixels, "visible_fraction": round(v.visible_fraction, 3), **extra}))
            counts["positives"] += 1
            counts["view_relative"] += q.view is not None
        for q, kind in negs:
            text, extra = said(q)
            writer.add(GroundingSample(image, text, None, q.level, None, name, odom, t, {"negative": kind, **extra}))
            counts["negatives"] += 1
            counts["hard_negatives"] += kind == "hard"
        counts["views"] += 1
    return counts


def collect_grounding_samples(worlds: list[str], out_dir, seed: int = 0,
                              config: GroundingCollectConfig | None = None,
                              split: ParaphraseSplit | None = None, role: str = "train") -> dict:
    """Render samples from built-in worlds (``"office:3"``, ...) into one sample folder ``out_dir``.

    ``split`` / ``role``: see :func:`collect_world_samples`. Returns the folder's meta dict (counts per
    world, config, seed, role, and the paraphrase split's held-out units when there is one).
    """
    config = GroundingCollectConfig() if config is None else config
    from dearllava.data.grounding import GroundingSampleWriter
    from dearllava.sim.generators import build_world

    if not worlds:
        raise ConfigError("collect_grounding_samples: no worlds given")
    rng = np.random.default_rng(seed)
    writer = GroundingSampleWriter(out_dir)
    per_world = {}
    for spec in worlds:
        world = build_world(spec)
        per_world[spec] = collect_world_samples(world, writer, rng, config, spec, split, role)
        log.info("grounding samples from %s: %s", spec, per_world[spec])
    meta = {"seed": seed, "role": role, "worlds": per_world, "config": config.to_dict(),
            "camera": asdict(config.camera()),
            "paraphrase_split": None if split is None else split.to_dict()}
    writer.finish(meta)
    return meta
