"""Held-out grounding metrics: accuracy at IoU >= 0.5 and "not found" precision / recall, overall and
split by phrasing (``seen`` / ``heldout`` phrasings of a paraphrase split), by query level and by
world family (``office:900`` -> ``office``)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from dearllava.models.grounding.answer import Box, GroundingAnswer, iou


@dataclass
class GroundingMetrics:
    """Counts and rates over a held-out set.

    Attributes:
        num_samples / num_positive / num_negative: set sizes (negatives = target absent).
        correct_positive: positives answered with a box of IoU >= ``iou_threshold``.
        accuracy_iou50: ``correct_positive / num_positive`` (the paper's grounding accuracy).
        overall_accuracy: (correct positives + negatives answered "not found") / all samples.
        not_found_precision: of the "not found" answers (explicit or malformed), the fraction that
            were negatives; ``not_found_recall``: of the negatives, the fraction answered "not found".
        malformed: generations that were neither a box nor "not found".
        mean_iou: mean IoU over positives (0 for a positive without a box).
        pointing_accuracy: fraction of positives answered with a box whose centre lies inside the true
            box (beyond the paper: the agent projects the goal from the box's pixels, so a box on the
            right object with a wrong size still gives a goal on it).
        by_level: ``{level: accuracy_iou50}`` over positives of each query level.
        by_phrasing: ``{"seen" | "heldout": subset}`` where the samples say which (a folder collected
            with ``--paraphrase-split``): each subset is :func:`subset_metrics` (positives, accuracy,
            accuracy per level, negatives, "not found" precision and recall). None without tags.
        by_family: ``{family: subset}`` per world family (the world name before ``:``).
        by_place: ``{"place" | "other": subset}``: queries that name a place ("person sitting at the
            desk", the delivery query) against the rest, where the samples record it (folders
            collected since session 11 write ``extra["relation"]``); None otherwise.
    """

    num_samples: int = 0
    num_positive: int = 0
    num_negative: int = 0
    correct_positive: int = 0
    accuracy_iou50: float = 0.0
    overall_accuracy: float = 0.0
    not_found_precision: float = 0.0
    not_found_recall: float = 0.0
    malformed: int = 0
    mean_iou: float = 0.0
    pointing_accuracy: float = 0.0
    iou_threshold: float = 0.5
    by_level: dict | None = None
    by_phrasing: dict | None = None
    by_family: dict | None = None
    by_place: dict | None = None

    def to_dict(self) -> dict:
        return asdict(self)

    def summary(self) -> str:
        return (
            f"grounding: acc@IoU>={self.iou_threshold:.1f} {self.accuracy_iou50:.3f} "
            f"({self.correct_positive}/{self.num_positive}), mean IoU {self.mean_iou:.3f}, "
            f"box centre on the target {self.pointing_accuracy:.3f}, "
            f"not-found precision {self.not_found_precision:.3f} recall {self.not_found_recall:.3f} "
            f"({self.num_negative} negatives), malformed {self.malformed}, overall {self.overall_accuracy:.3f}"
        )

    def split_lines(self) -> list[str]:
        """One line per phrasing group and per world family (empty when there are none)."""
        out = []
        for title, groups in (("phrasing", self.by_phrasing), ("family", self.by_family),
                              ("query", self.by_place)):
            for name, d in (groups or {}).items():
                lv = ", ".join(f"L{k} {v:.3f}" for k, v in (d.get("by_level") or {}).items())
                out.append(f"  {title} {name}: acc@IoU>={self.iou_threshold:.1f} {d['accuracy_iou50']:.3f} "
                           f"({d['correct_positive']}/{d['num_positive']}; {lv}), box centre on the target "
                           f"{d.get('pointing_accuracy', 0.0):.3f}, not-found precision "
                           f"{d['not_found_precision']:.3f} recall {d['not_found_recall']:.3f} "
                           f"({d['num_negative']} negatives)")
        return out


def _ratio(a: int, b: int) -> float:
    return float(a) / b if b else 0.0


def world_family(world: str | None) -> str:
    """``"office:900"`` -> ``"office"``; a folder path -> its last part; empty -> ``"unknown"``."""
    w = str(world or "").strip().rstrip("/")
    if not w:
        return "unknown"
    return w.split(":", 1)[0].rsplit("/", 1)[-1] or "unknown"


def centre_inside(box: Box, target) -> bool:
    """Whether the centre of ``box`` lies inside ``target`` ``[x1, y1, x2, y2]`` (edges included)."""
    cx, cy = (box.x1 + box.x2) / 2.0, (box.y1 + box.y2) / 2.0
    return target[0] <= cx <= target[2] and target[1] <= cy <= target[3]


def subset_metrics(answers, targets, levels, iou_threshold: float = 0.5) -> dict:
    """The counts and rates of one subset: ``num_positive``, ``correct_positive``, ``accuracy_iou50``,
    ``pointing_accuracy``, ``by_level``, ``num_negative``, ``not_found_answers``,
    ``not_found_precision`` (of this subset's "not found" answers, the fraction on negatives),
    ``not_found_recall``."""
    pos = neg = good = pointed = nf_pred = nf_true = 0
    per_level: dict = {}
    for ans, tgt, lvl in zip(answers, targets, levels):
        said_nf = not ans.found
        nf_pred += said_nf
        if tgt is None:
            neg += 1
            nf_true += said_nf
            continue
        pos += 1
        ok = ans.found and iou(ans.box, Box(*tgt)) >= iou_threshold
        good += ok
        pointed += ans.found and centre_inside(ans.box, tgt)
        t, g = per_level.get(lvl, (0, 0))
        per_level[lvl] = (t + 1, g + ok)
    return {"num_positive": pos, "correct_positive": good, "accuracy_iou50": _ratio(good, pos),
            "pointing_accuracy": _ratio(pointed, pos),
            "by_level": {str(k): _ratio(g, t) for k, (t, g) in sorted(per_level.items())},
            "num_negative": neg, "not_found_answers": nf_pred, "not_found_precision": _ratio(nf_true, nf_pred),
            "not_found_recall": _ratio(nf_true, neg)}


def _grouped(keys, answers, targets, levels, iou_threshold) -> dict:
    out = {}
    for k in sorted(set(keys)):
        idx = [i for i, kk in enumerate(keys) if kk == k]
        out[k] = subset_metrics([answers[i] for i in idx], [targets[i] for i in idx], [levels[i] for i in idx],
                                iou_threshold)
    return out


def grounding_metrics(answers: list[GroundingAnswer], targets: list[list[float] | None],
                      levels: list[int] | None = None, iou_threshold: float = 0.5,
                      phrasings: list[str | None] | None = None,
                      worlds: list[str | None] | None = None,
                      places: list[bool] | None = None) -> GroundingMetrics:
    """Compare parsed answers with the true boxes (None = target absent).

    ``phrasings``: per sample ``"seen"`` / ``"heldout"`` (None = untagged); when any is tagged,
    ``by_phrasing`` holds the metrics of each tag (untagged samples count as ``seen``). ``worlds``: per
    sample world name; ``by_family`` holds the metrics of each world family. ``places``: per sample
    whether its query names a place; ``by_place`` holds the metrics of both groups.
    """
    if len(answers) != len(targets):
        raise ValueError(f"{len(answers)} answers for {len(targets)} targets")
    for name, col in (("levels", levels), ("phrasings", phrasings), ("worlds", worlds), ("places", places)):
        if col is not None and len(col) != len(targets):
            raise ValueError(f"{len(col)} {name} for {len(targets)} targets")
    levels = levels or [1] * len(targets)
    m = GroundingMetrics(num_samples=len(targets), iou_threshold=iou_threshold)
    ious, nf_pred, nf_true, pointed, per_level = [], 0, 0, 0, {}
    for ans, tgt, lvl in zip(answers, targets, levels):
        m.malformed += ans.status == "malformed"
        said_nf = not ans.found
        nf_pred += said_nf
        if tgt is None:
            m.num_negative += 1
            nf_true += said_nf
            continue
        m.num_positive += 1
        v = iou(ans.box, Box(*tgt)) if ans.found else 0.0
        ious.append(v)
        pointed += ans.found and centre_inside(ans.box, tgt)
        ok = v >= iou_threshold
        m.correct_positive += ok
        tot, good = per_level.get(lvl, (0, 0))
        per_level[lvl] = (tot + 1, good + ok)
    m.accuracy_iou50 = _ratio(m.correct_positive, m.num_positive)
    m.overall_accuracy = _ratio(m.correct_positive + nf_true, m.num_samples)
    m.not_found_precision = _ratio(nf_true, nf_pred)
    m.not_found_recall = _ratio(nf_true, m.num_negative)
    m.mean_iou = float(sum(ious) / len(ious)) if ious else 0.0
    m.pointing_accuracy = _ratio(pointed, m.num_positive)
    m.by_level = {str(k): _ratio(g, t) for k, (t, g) in sorted(per_level.items())}
    if phrasings is not None and any(p is not None for p in phrasings):
        keys = [p if p is not None else "seen" for p in phrasings]
        m.by_phrasing = _grouped(keys, answers, targets, levels, iou_threshold)
    if worlds is not None:
        m.by_family = _grouped([world_family(w) for w in worlds], answers, targets, levels, iou_threshold)
    if places is not None:
        m.by_place = _grouped(["place" if p else "other" for p in places], answers, targets, levels, iou_threshold)
    return m
