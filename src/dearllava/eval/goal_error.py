"""Goal error of the box -> goal projection rules on held-out renders (``dearllava grounding goal-error``).

For every positive sample of a grounding sample folder (``dearllava grounding collect``), the view is
rendered again from the sample's world, pose (``odom``) and time, with the camera and mount the
folder was collected with (``meta.json``): that gives the depth image the agent would have had, and
the instance image (the re-render is checked against the stored box). Each projection rule then
turns a box into a world goal, and the goal error is the 3D distance (metres) to the true entity's
reference point (``Entity.position_at(time_s)``, the mesh bounding-box centre, as the I indicator uses).

Boxes:

* ``true``: the sample's ground-truth box, so the projection rule alone is measured;
* ``predicted``: the grounding adapter's answer for the sample's image and query (when a checkpoint
  is given); an answer of "not found" counts as not found for every rule;
* ``correct``: the predicted boxes that are correct (IoU >= :data:`CORRECT_IOU` with the true box), the
  samples issue 11's goal-error target is stated on, so the rule's error on a right box.

Per rule and box source the report gives the number of samples, of goals, of "not found" results
(by reason), the median and 90th percentile goal error over the goals, and the share of *all*
samples whose goal lies within ``match_radius`` (1.0 m, the I indicator's radius) of the target.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dearllava.errors import DataFormatError, GroundingError, TargetNotFoundError
from dearllava.models.grounding.answer import Box
from dearllava.models.grounding.projection import ProjectionConfig, project_box

log = logging.getLogger(__name__)

#: IoU with the true box from which a predicted box counts as correct (acc@IoU>=0.5's threshold).
CORRECT_IOU = 0.5

#: The rules compared by default: the default configuration of each named rule.
DEFAULT_RULES: dict[str, ProjectionConfig] = {
    "depth_mode": ProjectionConfig(rule="depth_mode"),
    "centre_window": ProjectionConfig(rule="centre_window"),
}


@dataclass
class RuleStats:
    """Goal errors of one rule on one box source (metres)."""

    samples: int = 0
    errors: list[float] = field(default_factory=list)
    not_found: dict = field(default_factory=dict)

    def add(self, error: float | None, reason: str | None = None) -> None:
        self.samples += 1
        if error is None:
            self.not_found[reason or "not_found"] = self.not_found.get(reason or "not_found", 0) + 1
        else:
            self.errors.append(float(error))

    def summary(self, match_radius: float = 1.0) -> dict:
        e = np.asarray(self.errors, dtype=float)
        return {
            "samples": self.samples,
            "goals": int(e.size),
            "not_found": dict(sorted(self.not_found.items())),
            "median_m": float(np.median(e)) if e.size else None,
            "p90_m": float(np.percentile(e, 90)) if e.size else None,
            "mean_m": float(e.mean()) if e.size else None,
            "within_match_radius": float((e <= match_radius).sum() / self.samples) if self.samples else 0.0,
        }


def _folder_meta(folder: Path) -> dict:
    path = folder / "meta.json"
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError:
        raise DataFormatError(f"{path}: meta.json not found (the goal error needs the collection's camera)") from None
    except json.JSONDecodeError as exc:
        raise DataFormatError(f"{path}: invalid JSON ({exc.msg})") from None
    if "camera" not in meta:
        raise DataFormatError(f"{path}: no 'camera' entry (written by dearllava grounding collect)")
    return meta


class ViewRenderer:
    """Re-renders the views of a sample folder (depth + instance), one :class:`Renderer` per world."""

    def __init__(self, folder, noise=None):
        from dearllava.geometry.camera import PinholeCamera
        from dearllava.geometry.frames import camera_mount

        self.folder = Path(folder)
        meta = _folder_meta(self.folder)
        self.camera = PinholeCamera(**meta["camera"])
        samp = (meta.get("config") or {}).get("sampling") or {}
        self.T_base_camera = camera_mount(float(samp.get("camera_height", 0.5)), float(samp.get("camera_tilt", 0.0)))
        self.noise = noise
        self._worlds: dict = {}

    def world_and_renderer(self, spec: str):
        if spec not in self._worlds:
            from dearllava.sim.camera import Renderer
            from dearllava.sim.generators import build_world

            world = build_world(spec)
            self._worlds[spec] = (world, Renderer(world, self.camera, self.T_base_camera, noise=self.noise))
        return self._worlds[spec]

    def render(self, sample):
        """``(world, T_world_base, frame)`` of a sample's view."""
        from dearllava.geometry.frames import pose7_to_matrix

        if not sample.world or len(sample.odom) != 7:
            raise DataFormatError(f"{self.folder}: sample {sample.image!r} has no world / odom to re-render it from")
        world, renderer = self.world_and_renderer(sample.world)
        T = pose7_to_matrix(sample.odom)
        return world, T, renderer.render(T, float(sample.time_s), rgb=False)


def _project_error(box: Box, frame, camera, T, T_base_camera, config, target_xyz):
    try:
        g = project_box(box, frame.depth, camera, T, T_base_camera, config)
    except TargetNotFoundError as exc:
        return None, exc.reason
    except GroundingError as exc:  # pragma: no cover - depth shape is the renderer's own
        return None, f"error: {exc}"
    return float(np.linalg.norm(g.goal_world - target_xyz)), None


def goal_error_eval(data_dirs, rules: dict[str, ProjectionConfig] | None = None, grounder=None,
                    limit: int | None = None, noise=None, match_radius: float = 1.0,
                    records: list | None = None) -> dict:
    """Goal error per rule on the positive samples of ``data_dirs`` (see the module docstring).

    Args:
        rules: name -> :class:`ProjectionConfig` (default :data:`DEFAULT_RULES`).
        grounder: a :class:`~dearllava.models.grounding.inference.Grounder` for the predicted boxes
            (None: true boxes only).
        limit: at most this many evenly spaced positives per folder (None: all).
        noise: optional :class:`dearllava.sim.camera.StereoNoise` on the re-rendered depth (None: clean
            depth, as the agent's episodes render).
        records: if a list, one dict per sample is appended (errors per rule and source).

    Returns ``{"true": {rule: summary}, "predicted": {...}, "correct": {...} (these two with a grounder;
    ``correct`` counts only the samples whose predicted box is correct), "per_world": {world: {source:
    {rule: summary}}}, "per_class": {entity class: ...}, "samples": N, "box_mismatch": M}``;
    ``box_mismatch`` counts re-renders whose instance box is not the stored box (they are still
    evaluated, against the stored box).
    """
    from dearllava.data.grounding import load_rgb, read_samples
    from dearllava.models.grounding.answer import iou
    from dearllava.models.grounding.pipeline import eval_indices
    from dearllava.sim.grounding_samples import mask_box

    rules = dict(rules or DEFAULT_RULES)
    sources = ["true"] + (["predicted", "correct"] if grounder is not None else [])
    stats = {s: {r: RuleStats() for r in rules} for s in sources}
    per_world: dict = {}
    per_class: dict = {}
    n, mismatch = 0, 0
    for folder in (Path(f) for f in data_dirs):
        views = ViewRenderer(folder, noise)
        cam = views.camera
        positives = [s for s in read_samples(folder) if s.box is not None and s.entity_id is not None]
        for i in eval_indices(len(positives), limit):
            s = positives[i]
            world, T, frame = views.render(s)
            entity = world.entity(int(s.entity_id))
            target = entity.position_at(float(s.time_s))
            tb = Box(*s.box)
            got = mask_box(frame.instance == int(s.entity_id))
            if got is None or not np.allclose(Box.from_pixels(*got, cam.width, cam.height).as_list(), s.box, atol=1e-3):
                mismatch += 1
            boxes = {"true": tb}
            rec = {"folder": str(folder), "image": s.image, "query": s.query, "world": s.world,
                   "entity_id": s.entity_id, "cls": entity.cls, "true_box": s.box}
            if grounder is not None:
                ans = grounder.ground(load_rgb(folder / s.image), s.query)
                boxes["predicted"] = ans.box if ans.found else None
                rec["predicted_box"] = ans.box.as_list() if ans.found else None
                rec["iou"] = iou(ans.box, tb) if ans.found else 0.0
                boxes["correct"] = boxes["predicted"] if rec["iou"] >= CORRECT_IOU else None
            pw = per_world.setdefault(s.world, {src: {r: RuleStats() for r in rules} for src in sources})
            pc = per_class.setdefault(entity.cls, {src: {r: RuleStats() for r in rules} for src in sources})
            for src in sources:
                if src == "correct" and boxes[src] is None:
                    continue  # only the correct boxes are this source's samples
                for name, cfg in rules.items():
                    box = boxes[src]
                    if box is None:
                        err, why = None, "answer_not_found"
                    else:
                        err, why = _project_error(box, frame, cam, T, views.T_base_camera, cfg, target)
                    stats[src][name].add(err, why)
                    pw[src][name].add(err, why)
                    pc[src][name].add(err, why)
                    rec[f"{src}:{name}"] = err if err is not None else why
            if records is not None:
                records.append(rec)
            n += 1
    return {
        "samples": n,
        "box_mismatch": mismatch,
        "match_radius_m": match_radius,
        "rules": {k: v.__dict__ for k, v in rules.items()},
        **{src: {r: st.summary(match_radius) for r, st in stats[src].items()} for src in sources},
        **{key: {k: {src: {r: st.summary(match_radius) for r, st in d[src].items()} for src in sources}
                 for k, d in sorted(groups.items())}
           for key, groups in (("per_world", per_world), ("per_class", per_class))},
    }


def goal_error_markdown(report: dict) -> str:
    """A Markdown table of :func:`goal_error_eval`'s report (one row per box source and rule)."""
    header = ("| boxes | rule | samples | goals | not found | median (m) | p90 (m) | within "
              f"{report['match_radius_m']:g} m |")
    lines = [header, "|---|---|---:|---:|---:|---:|---:|---:|"]

    def fmt(v):
        return "-" if v is None else f"{v:.2f}"

    for src in ("true", "predicted", "correct"):
        for rule, s in (report.get(src) or {}).items():
            nf = sum(s["not_found"].values())
            lines.append(f"| {src} | {rule} | {s['samples']} | {s['goals']} | {nf} | {fmt(s['median_m'])} | "
                         f"{fmt(s['p90_m'])} | {s['within_match_radius']:.3f} |")
    return "\n".join(lines) + "\n"
