"""Test-time mirroring: ground the query in the view and in its mirror image, and average the two boxes.

Beyond the paper. The adapter's box for one view is one noisy draw: at the tiny scale a target spans a
few image tokens and each coordinate is a two-decimal number token. The mirrored view (left and right
swapped in the image and in the query: "the chair on the left" becomes "the chair on the right") asks
the same question of a view the adapter has not seen, and its box, mirrored back, is a second draw.
Where the two boxes agree (IoU >= ``min_agreement``) their mean is the answer; where they do not, the
first box is kept (the mirror may have found another object). The first view alone decides "found" /
"not found". Measured on the held-out renders (docs/grounding.md, session 13).
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass

import numpy as np

from dearllava.errors import ConfigError
from dearllava.models.grounding.answer import Box, GroundingAnswer, iou

_SIDE = re.compile(r"\b(left|right)(most)?\b", re.IGNORECASE)


@dataclass(frozen=True)
class MirrorConfig:
    """Attributes:
        enabled: also ground the mirrored view.
        min_agreement: the two boxes are averaged only when their IoU is at least this (0.2).
    """

    enabled: bool = True
    min_agreement: float = 0.2

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_agreement <= 1.0:
            raise ConfigError(f"mirror min_agreement must be in [0, 1], got {self.min_agreement}")

    def to_dict(self) -> dict:
        return asdict(self)


#: One look at the view only (the grounding of sessions 1-12).
NO_MIRROR = MirrorConfig(enabled=False)


def mirror_query(query: str) -> str:
    """The query for the mirrored view: "left" and "right" swapped (case kept for the first letter)."""

    def swap(m: re.Match) -> str:
        word = "right" if m.group(1).lower() == "left" else "left"
        if m.group(1)[0].isupper():
            word = word.capitalize()
        return word + (m.group(2) or "")

    return _SIDE.sub(swap, query)


def mirror_view(rgb: np.ndarray) -> np.ndarray:
    """The view mirrored left to right (uint8 ``[H, W, 3]``, a contiguous copy)."""
    return np.ascontiguousarray(np.asarray(rgb)[:, ::-1])


def mirror_box(box: Box) -> Box:
    """A normalised box in the mirrored view -> the same box in the view (and back)."""
    return Box(1.0 - box.x2, box.y1, 1.0 - box.x1, box.y2)


def fuse_mirrored(first: GroundingAnswer, mirrored: GroundingAnswer, config: MirrorConfig) -> GroundingAnswer:
    """The answer from the view's answer and the mirrored view's (its box still in mirrored coordinates)."""
    if not (first.found and mirrored.found):
        return first
    other = mirror_box(mirrored.box)
    if iou(first.box, other) < config.min_agreement:
        return first
    a, b = first.box.as_list(), other.as_list()
    mean = Box(*(0.5 * (u + v) for u, v in zip(a, b)))
    return GroundingAnswer("found", mean, f"{first.raw} | mirrored: {mirrored.raw}")
