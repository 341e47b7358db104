"""Grounding metrics for every "not found" vote count, from one evaluation that grounded every view.

    dearllava grounding eval --checkpoint CKPT --data DIR --mirror --view-shift 8 --shift-mirror \
        --fuse consensus --not-found-votes 6 --predictions PRED.jsonl
    python scripts/not_found_votes.py PRED.jsonl --fuse consensus [--out votes.json]

With ``--not-found-votes K >= 1`` the evaluation grounds all views of every sample and records each
view's own box (``views`` in the predictions). This script fuses those boxes again with
``dearllava.models.grounding.mirror.fuse_answers`` for K = 0 (the first view decides) up to the number
of views, so one pass gives the metrics of every K. They equal a run with that K, except the count of
malformed answers: a first view that was malformed is re-read here as "not found" (the metrics treat
both alike).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from dearllava.models.grounding.answer import Box, GroundingAnswer
from dearllava.models.grounding.metrics import grounding_metrics
from dearllava.models.grounding.mirror import FUSE_RULES, MirrorConfig, fuse_answers


def read_records(path: Path) -> list[dict]:
    records = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    lacking = sum("views" not in r for r in records)
    if lacking:
        raise SystemExit(f"{path}: {lacking} of {len(records)} records have no 'views' (evaluate with "
                         "--not-found-votes K >= 1 and further views)")
    return records


def refuse(record: dict, config: MirrorConfig) -> GroundingAnswer:
    """The answer of one recorded sample under ``config`` (its views' boxes fused again)."""
    views = [Box(*b) if b is not None else None for b in record["views"]]
    first = GroundingAnswer("found", views[0], "") if views[0] is not None else GroundingAnswer("not_found", None, "")
    return fuse_answers(first, views[1:], config)


def metrics_by_votes(records: list[dict], fuse: str, min_agreement: float) -> dict[int, dict]:
    n_views = len(records[0]["views"])
    out = {}
    for k in range(n_views + 1):
        # fusing reads only min_agreement, fuse and not_found_votes; the six-view layout admits every k <= 6
        config = MirrorConfig(min_agreement=min_agreement, fuse=fuse, shift_px=1, shift_mirror=True, not_found_votes=k)
        answers = [refuse(r, config) for r in records]
        places = [bool(r.get("place")) for r in records]
        m = grounding_metrics(answers, [r["target"] for r in records], [int(r.get("level", 1)) for r in records],
                              phrasings=[r.get("phrasing") for r in records], worlds=[r.get("world") for r in records],
                              places=places if any(places) else None)
        out[k] = m.to_dict()
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("predictions", type=Path, help="predictions JSONL of `dearllava grounding eval --not-found-votes K`")
    p.add_argument("--fuse", choices=FUSE_RULES, default="consensus", help="the run's --fuse (consensus)")
    p.add_argument("--min-agreement", type=float, default=MirrorConfig().min_agreement,
                   help="IoU at which two views' boxes agree (the default of MirrorConfig)")
    p.add_argument("--out", type=Path, default=None, help="write {votes: metrics} JSON here")
    args = p.parse_args()
    rows = metrics_by_votes(read_records(args.predictions), args.fuse, args.min_agreement)
    print("votes  acc@0.5  office  not-found P / R")
    for k, m in rows.items():
        office = m.get("by_family", {}).get("office", {}).get("accuracy_iou50", float("nan"))
        print(f"{k:>5}  {m['accuracy_iou50']:.3f}    {office:.3f}   {m['not_found_precision']:.2f} / "
              f"{m['not_found_recall']:.2f}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({str(k): m for k, m in rows.items()}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
