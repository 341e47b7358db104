"""Which test-time views, fused how? Ground every look once, then replay the fusion rules offline.

``dump``: for every sample of a grounding sample folder, the grounder's answer for each look (the view,
its mirror, and each of them shifted by the given pixels), its box mapped back to the view's coordinates,
one JSON line per sample. ``replay``: acc@IoU>=0.5 (all, office, seen / held-out phrasings) of view sets
fused by :func:`dearllava.models.grounding.mirror.fuse_views` itself, both rules, from one dump: a set of
views costs one generation per look in the agent, nothing here.

    python scripts/grounding_looks.py dump runs/cpu/grounding_data2/val looks.jsonl [--shifts 4 8 12 16]
    python scripts/grounding_looks.py replay looks.jsonl

Session 14 (docs/grounding.md): the replay chose the six views (the view and its mirror, each at 0 and
+-8 px) fused by consensus; ``dearllava grounding eval`` then measured that set the product's way.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from dearllava.models.grounding.answer import Box, GroundingAnswer, iou
from dearllava.models.grounding.mirror import (
    FUSE_RULES,
    MirrorConfig,
    fuse_views,
    mirror_box,
    mirror_query,
    mirror_view,
    shift_view,
    unshift_box,
)


def _look_name(mirrored: bool, k: int) -> str:
    return f"{'m' if mirrored else 'v'}{k:+d}"


def dump(args) -> None:
    from dearllava.data.grounding import GroundingDataset
    from dearllava.models.grounding.pipeline import load_grounder

    grounder = load_grounder(args.checkpoint)  # one look per call: no further views of its own
    data = GroundingDataset([args.data])
    looks = [(m, k) for m in (False, True) for k in [0] + [s for v in args.shifts for s in (v, -v)]]
    with open(args.out, "w") as f:
        for i in range(len(data) if args.limit is None else min(args.limit, len(data))):
            item = data[i]
            rgb, query = np.asarray(item["rgb"]), item["query"]
            extra = dict(getattr(item.get("sample"), "extra", None) or {})
            rec = {"index": i, "target": item["box"], "world": getattr(item.get("sample"), "world", "") or "",
                   "phrasing": extra.get("phrasing"), "looks": {}}
            for mirrored, k in looks:
                view = mirror_view(rgb) if mirrored else rgb
                a = grounder.ground(shift_view(view, k) if k else view, mirror_query(query) if mirrored else query)
                box = (unshift_box(a.box, k, rgb.shape[1]) if k else a.box) if a.found else None
                box = mirror_box(box) if (box is not None and mirrored) else box
                rec["looks"][_look_name(mirrored, k)] = box.as_list() if box is not None else None
            f.write(json.dumps(rec) + "\n")


#: View sets replayed: the first look decides "found", as in the grounder.
VIEW_SETS = {
    "one view": ["v+0"],
    "+ mirror": ["v+0", "m+0"],
    "+ mirror, shifts 8 (the four views)": ["v+0", "m+0", "v+8", "v-8"],
    "+ mirror, shifts 4 and 8": ["v+0", "m+0", "v+8", "v-8", "v+4", "v-4"],
    "+ mirror, shifts 8 and 12": ["v+0", "m+0", "v+8", "v-8", "v+12", "v-12"],
    "view and mirror, each shifted 8 (six views)": ["v+0", "m+0", "v+8", "v-8", "m+8", "m-8"],
    "view and mirror, each shifted 4 and 8": ["v+0", "m+0", "v+8", "v-8", "m+8", "m-8", "v+4", "v-4", "m+4", "m-4"],
}


def _fused(rec: dict, looks: list[str], config: MirrorConfig) -> Box | None:
    first = rec["looks"][looks[0]]
    if first is None:
        return None
    others = [Box(*rec["looks"][k]) for k in looks[1:] if rec["looks"].get(k) is not None]
    return fuse_views(GroundingAnswer("found", Box(*first), ""), others, config).box


def replay(args) -> None:
    with open(args.looks) as f:
        recs = [json.loads(line) for line in f]
    groups = {"all": lambda r: True, "office": lambda r: r["world"].startswith("office"),
              "seen": lambda r: r["phrasing"] != "heldout", "held-out phrasing": lambda r: r["phrasing"] == "heldout"}
    print(f"{len(recs)} samples; acc@IoU>=0.5 of the positives: " + " / ".join(groups))
    for name, looks in VIEW_SETS.items():
        if any(k not in recs[0]["looks"] for k in looks):
            continue
        for rule in FUSE_RULES:
            config = MirrorConfig(fuse=rule, min_agreement=args.min_agreement)
            accs = []
            for sel in groups.values():
                pos = [r for r in recs if r["target"] is not None and sel(r)]
                ok = sum(b is not None and iou(b, Box(*r["target"])) >= 0.5 for r in pos
                         for b in [_fused(r, looks, config)])
                accs.append(ok / max(len(pos), 1))
            print(f"{name:46s} {rule:9s} " + " / ".join(f"{a:.3f}" for a in accs))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("dump")
    d.add_argument("data")
    d.add_argument("out")
    d.add_argument("--checkpoint", default="src/dearllava/assets/checkpoints/grounding")
    d.add_argument("--shifts", type=int, nargs="*", default=[4, 8])
    d.add_argument("--limit", type=int, default=None, help="the first N samples only")
    r = sub.add_parser("replay")
    r.add_argument("looks")
    r.add_argument("--min-agreement", type=float, default=0.2)
    args = p.parse_args()
    dump(args) if args.cmd == "dump" else replay(args)


if __name__ == "__main__":
    main()
