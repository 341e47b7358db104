"""Where do the grounding adapter's wrong boxes go wrong: the centre (which object) or the extent?

Reads the per-sample answers of ``dearllava grounding eval --predictions P.jsonl`` on a sample folder and
reports, per world family, the share of positives answered with IoU >= 0.5:

* ``predicted``: the adapter's box as answered;
* ``true_size_at_predicted_centre``: the true box's width and height placed at the predicted centre (what a
  perfect extent would give; the rest of the errors are the centre, i.e. the wrong object);
* ``depth_refined``: the predicted box replaced by the bounding box of the depth-connected pixels of its
  target's depth mode (:func:`box_depth_mode`) inside the box grown 1.5x, floor pixels removed (the view's
  depth is re-rendered as ``dearllava grounding goal-error`` does); ``depth_refined_mix``: the mean of that
  box and the answered one; ``true_depth_refined``: the same refinement applied to the true box (its ceiling).

    python scripts/grounding_box_diagnostics.py P.jsonl runs/cpu/grounding_data2/val --out report.json

Session 9 (docs/grounding.md, "Is it the extent?"): the refinement lowered the accuracy, so it is not in the agent.
"""

from __future__ import annotations

import argparse
import json
import math
from collections import defaultdict

import numpy as np
from scipy import ndimage

from dearllava.data.grounding import read_samples
from dearllava.errors import TargetNotFoundError
from dearllava.eval.goal_error import ViewRenderer
from dearllava.geometry.frames import transform_points
from dearllava.models.grounding.answer import Box, iou
from dearllava.models.grounding.projection import box_depth_mode


def _heights_m(depth: np.ndarray, camera, T_base_camera: np.ndarray) -> np.ndarray:
    """Height above the base's floor plane (metres) of every pixel's back-projected point."""
    points = camera.backproject(depth).reshape(-1, 3)
    return transform_points(T_base_camera, points)[:, 2].reshape(depth.shape)


def depth_refined_box(box: list[float], depth: np.ndarray, camera, heights_m: np.ndarray, grow: float = 1.5,
                      floor_m: float = 0.05, mode_width_rel: float = 0.2) -> list[float]:
    """The bounding box of the target's depth-connected pixels (see the module docstring); the box itself
    when its depth holds no mode. ``heights_m``: :func:`_heights_m` of the view."""
    W, H = camera.width, camera.height
    px = Box(*box).to_pixels(W, H)
    try:
        mode = box_depth_mode(depth, px)
    except TargetNotFoundError:
        return box
    cx, cy = 0.5 * (px[0] + px[2]), 0.5 * (px[1] + px[3])
    hw, hh = 0.5 * grow * (px[2] - px[0]), 0.5 * grow * (px[3] - px[1])
    c0, c1 = max(0, math.floor(cx - hw)), min(W, math.ceil(cx + hw))
    r0, r1 = max(0, math.floor(cy - hh)), min(H, math.ceil(cy + hh))
    d = np.asarray(depth[r0:r1, c0:c1], dtype=np.float64)
    ok = np.isfinite(d) & (d > 0.05)
    near = np.abs(np.log(np.where(ok, d, 1.0)) - math.log(mode.depth_m)) <= 0.5 * math.log1p(mode_width_rel)
    mask = ok & near & (heights_m[r0:r1, c0:c1] > floor_m)
    labels, n = ndimage.label(mask, structure=np.ones((3, 3)))
    inside = np.zeros_like(mask)
    inside[max(0, math.ceil(px[1] - 0.5) - r0):math.floor(px[3] - 0.5) + 1 - r0,
           max(0, math.ceil(px[0] - 0.5) - c0):math.floor(px[2] - 0.5) + 1 - c0] = True
    counts = np.bincount(labels[inside & mask], minlength=n + 1)
    counts[0] = 0
    if n == 0 or counts.max() == 0:
        return box
    rows, cols = np.nonzero(labels == int(np.argmax(counts)))
    return Box.from_pixels(cols.min() + c0, rows.min() + r0, cols.max() + 1 + c0, rows.max() + 1 + r0, W, H).as_list()


def diagnose(predictions: list[dict], folder) -> dict:
    samples = read_samples(folder)
    views = ViewRenderer(folder)
    hits: dict = defaultdict(lambda: defaultdict(list))
    for r in predictions:
        if r["target"] is None or r["box"] is None:
            continue
        s = samples[r["index"]]
        family = (s.world or "?").split(":")[0]
        pred, true = r["box"], r["target"]
        pcx, pcy = 0.5 * (pred[0] + pred[2]), 0.5 * (pred[1] + pred[3])
        tw, th = true[2] - true[0], true[3] - true[1]
        _, _, frame = views.render(s)
        heights = _heights_m(frame.depth, views.camera, views.T_base_camera)
        refined = depth_refined_box(pred, frame.depth, views.camera, heights)
        boxes = {
            "predicted": pred,
            "true_size_at_predicted_centre": [pcx - tw / 2, pcy - th / 2, pcx + tw / 2, pcy + th / 2],
            "depth_refined": refined,
            "depth_refined_mix": [0.5 * (a + b) for a, b in zip(refined, pred)],
            "true_depth_refined": depth_refined_box(true, frame.depth, views.camera, heights),
        }
        for name, b in boxes.items():
            hit = iou(Box(*b), Box(*true)) >= 0.5
            hits[name][family].append(hit)
            hits[name]["all"].append(hit)
    return {name: {fam: {"acc": round(float(np.mean(v)), 3), "n": len(v)} for fam, v in sorted(per.items())}
            for name, per in hits.items()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("predictions", help="JSONL from `dearllava grounding eval --predictions`")
    p.add_argument("folder", help="the sample folder those predictions are of")
    p.add_argument("--out", default=None, help="write the report JSON here")
    args = p.parse_args()
    with open(args.predictions) as f:
        report = diagnose([json.loads(line) for line in f if line.strip()], args.folder)
    for name, per in report.items():
        print(f"{name:32s} " + "  ".join(f"{fam} {v['acc']:.3f}" for fam, v in per.items()))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(report, f, indent=2)


if __name__ == "__main__":
    main()
