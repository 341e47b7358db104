"""Held-out grounding metrics: accuracy at IoU >= 0.5 and "not found" precision / recall."""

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
        by_level: ``{level: accuracy_iou50}`` over positives of each query level.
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
    iou_threshold: float = 0.5
    by_level: dict | None = None

    def to_dict(self) -> dict:
        return asdict(self)

    def summary(self) -> str:
        return (
            f"grounding: acc@IoU>={self.iou_threshold:.1f} {self.accuracy_iou50:.3f} "
            f"({self.correct_positive}/{self.num_positive}), mean IoU {self.mean_iou:.3f}, "
            f"not-found precision {self.not_found_precision:.3f} recall {self.not_found_recall:.3f} "
            f"({self.num_negative} negatives), malformed {self.malformed}, overall {self.overall_accuracy:.3f}"
        )


def _ratio(a: int, b: int) -> float:
    return float(a) / b if b else 0.0


def grounding_metrics(answers: list[GroundingAnswer], targets: list[list[float] | None],
                      levels: list[int] | None = None, iou_threshold: float = 0.5) -> GroundingMetrics:
    """Compare parsed answers with the true boxes (None = target absent)."""
    if len(answers) != len(targets):
        raise ValueError(f"{len(answers)} answers for {len(targets)} targets")
    levels = levels or [1] * len(targets)
    m = GroundingMetrics(num_samples=len(targets), iou_threshold=iou_threshold)
    ious, nf_pred, nf_true, per_level = [], 0, 0, {}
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
        ok = v >= iou_threshold
        m.correct_positive += ok
        tot, good = per_level.get(lvl, (0, 0))
        per_level[lvl] = (tot + 1, good + ok)
    m.accuracy_iou50 = _ratio(m.correct_positive, m.num_positive)
    m.overall_accuracy = _ratio(m.correct_positive + nf_true, m.num_samples)
    m.not_found_precision = _ratio(nf_true, nf_pred)
    m.not_found_recall = _ratio(nf_true, m.num_negative)
    m.mean_iou = float(sum(ious) / len(ious)) if ious else 0.0
    m.by_level = {str(k): _ratio(g, t) for k, (t, g) in sorted(per_level.items())}
    return m
