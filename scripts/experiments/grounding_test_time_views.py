"""Side experiment (session 13, docs/grounding.md): more test-time views for the grounding adapter.

Grounds every sample of a folder in four views (the view, its mirror image with left/right swapped in the
query, and the view shifted 8 px left and right with the edge column repeated), maps each box back, and
reports acc@IoU>=0.5 when the first box is averaged with the views that overlap it (IoU >= 0.2 or 0.3).
Not part of the package (the agent uses the mirror only: models/grounding/mirror.py).

    OMP_NUM_THREADS=1 python scripts/experiments/grounding_test_time_views.py \
        src/dearllava/assets/checkpoints/grounding runs/cpu/grounding_data2/val
"""

from __future__ import annotations

import sys

import numpy as np

from dearllava.data.grounding import GroundingDataset
from dearllava.models.grounding.answer import Box, iou
from dearllava.models.grounding.mirror import mirror_box, mirror_query, mirror_view
from dearllava.models.grounding.pipeline import load_grounder

SHIFT_PX = 8


def shifted(rgb: np.ndarray, k: int) -> np.ndarray:
    """The view with its content moved ``k`` px right (left for k < 0), the edge column repeated."""
    out = np.empty_like(rgb)
    if k > 0:
        out[:, k:], out[:, :k] = rgb[:, :-k], rgb[:, :1]
    else:
        out[:, :k], out[:, k:] = rgb[:, -k:], rgb[:, -1:]
    return out


def unshift(box: Box, k: int, width: int) -> Box | None:
    s = k / width
    x1, x2 = min(max(box.x1 - s, 0.0), 1.0), min(max(box.x2 - s, 0.0), 1.0)
    return Box(x1, box.y1, x2, box.y2) if x2 > x1 else None


def main(ckpt: str, folder: str) -> None:
    g = load_grounder(ckpt)
    data = GroundingDataset([folder])
    rows = []
    for i in range(len(data)):
        item = data[i]
        rgb, q = item["rgb"], item["query"]
        first = g.ground(rgb, q)
        views = [first.box if first.found else None]
        m = g.ground(mirror_view(rgb), mirror_query(q))
        views.append(mirror_box(m.box) if m.found else None)
        for k in (SHIFT_PX, -SHIFT_PX):
            a = g.ground(shifted(rgb, k), q)
            views.append(unshift(a.box, k, rgb.shape[1]) if a.found else None)
        rows.append((Box(*item["box"]) if item["box"] is not None else None, views))

    def accuracy(which, agreement):
        hits = n = 0
        for target, views in rows:
            if target is None:
                continue
            n += 1
            if views[0] is None:
                continue
            agree = [views[0]] + [views[j] for j in which if views[j] is not None and iou(views[j], views[0]) >= agreement]
            box = Box(*np.mean([b.as_list() for b in agree], axis=0))
            hits += iou(box, target) >= 0.5
        return hits / max(n, 1)

    print(f"{len(rows)} samples; one view {accuracy([], 1.0):.3f}")
    for agreement in (0.2, 0.3):
        print(f"agreement {agreement}: + mirror {accuracy([1], agreement):.3f}, + shifts {accuracy([2, 3], agreement):.3f}, "
              f"all four {accuracy([1, 2, 3], agreement):.3f}")


if __name__ == "__main__":
    main(*sys.argv[1:3])
