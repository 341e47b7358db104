"""Text format of the grounding adapter's answer, and a parser that never raises.

The answer is either the target's bounding box as four normalised image coordinates with two
decimals, ``"[x1, y1, x2, y2]"`` (``x`` = column / image width, ``y`` = row / image height, origin at
the top-left corner of the RGB image, ``x1 <= x2``, ``y1 <= y2``), or the literal :data:`NOT_FOUND`.
Two decimals match the backbone tokenizer's number tokens ``"0.00"`` .. ``"0.99"`` (see
``dearllava.models.vlm``), so each coordinate is one token; 1.00 is written as ``0.99`` (a 1 %
border error, far below the IoU >= 0.5 threshold).

:func:`parse_answer` accepts whatever the model generates: a well-formed box, an explicit "not
found", or garbage. It never raises: a generation that is not a usable box is reported as
``status="malformed"`` (treated as "not found" by the agent) together with the raw text.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Literal

#: The explicit answer for "the named target is not in the image".
NOT_FOUND = "not found"

#: Largest coordinate written (see module docstring: keeps every value a single number token).
MAX_COORD = 0.99

#: Tolerance for parsed coordinates slightly outside [0, 1] (rounding of a generated number).
RANGE_TOLERANCE = 0.02

#: Boxes narrower or shorter than this (normalised) are rejected as degenerate.
MIN_SIDE = 0.01

_NUMBER = r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)"
_BOX_RE = re.compile(
    r"\[\s*(" + _NUMBER + r")\s*,\s*(" + _NUMBER + r")\s*,\s*(" + _NUMBER + r")\s*,\s*(" + _NUMBER + r")\s*\]"
)
_NOT_FOUND_RE = re.compile(r"\bnot\s+found\b", re.IGNORECASE)

Status = Literal["found", "not_found", "malformed"]


@dataclass(frozen=True)
class Box:
    """Axis-aligned box in normalised image coordinates (``0..1``, origin top-left, x right, y down)."""

    x1: float
    y1: float
    x2: float
    y2: float

    def __post_init__(self) -> None:
        vals = (self.x1, self.y1, self.x2, self.y2)
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"Box coordinates must be finite, got {vals}")
        if not (self.x1 <= self.x2 and self.y1 <= self.y2):
            raise ValueError(f"Box corners must satisfy x1<=x2, y1<=y2, got {vals}")

    @classmethod
    def from_pixels(cls, x1: float, y1: float, x2: float, y2: float, width: int, height: int) -> Box:
        """Box from pixel edges: pixel ``k`` spans ``[k, k+1]``, so ``x2 = last column + 1``."""
        return cls(x1 / width, y1 / height, x2 / width, y2 / height)

    def to_pixels(self, width: int, height: int) -> tuple[float, float, float, float]:
        """Pixel edges ``(x1, y1, x2, y2)`` in an image of ``width`` x ``height`` pixels."""
        return (self.x1 * width, self.y1 * height, self.x2 * width, self.y2 * height)

    def centroid_pixels(self, width: int, height: int) -> tuple[float, float]:
        """Box centre ``(u, v)`` in the camera's pixel convention (integer = pixel centre, u = column).

        Normalised coordinates measure pixel *edges* (pixel ``k`` spans ``[k, k+1] / size``), so the
        centre in pixel-centre coordinates is the edge-space midpoint minus 0.5.
        """
        x1, y1, x2, y2 = self.to_pixels(width, height)
        return (0.5 * (x1 + x2) - 0.5, 0.5 * (y1 + y2) - 0.5)

    @property
    def area(self) -> float:
        return (self.x2 - self.x1) * (self.y2 - self.y1)

    def as_list(self) -> list[float]:
        return [self.x1, self.y1, self.x2, self.y2]


def iou(a: Box, b: Box) -> float:
    """Intersection over union of two normalised boxes (0 when either has zero area)."""
    ix = max(0.0, min(a.x2, b.x2) - max(a.x1, b.x1))
    iy = max(0.0, min(a.y2, b.y2) - max(a.y1, b.y1))
    inter = ix * iy
    union = a.area + b.area - inter
    return float(inter / union) if union > 0 else 0.0


def _coord_text(v: float) -> str:
    return f"{min(max(v, 0.0), MAX_COORD):.2f}"


def format_answer(box: Box | None) -> str:
    """The training target text: ``"[0.12, 0.30, 0.45, 0.88]"`` or :data:`NOT_FOUND` when ``box`` is None."""
    if box is None:
        return NOT_FOUND
    return "[" + ", ".join(_coord_text(v) for v in box.as_list()) + "]"


@dataclass(frozen=True)
class GroundingAnswer:
    """Parsed generation.

    Attributes:
        status: ``"found"`` (``box`` is set), ``"not_found"`` (the model said so) or ``"malformed"``
            (no usable box; ``reason`` says why). Only ``"found"`` carries a box.
        box: normalised box or None.
        raw: the generated text as given.
        reason: empty for ``found``/``not_found``; a short explanation for ``malformed``.
        window: the crop of the view whose enlarged second look gave ``box`` (``models.grounding.zoom``;
            ``box`` is in the whole view's coordinates all the same); None: the whole view.
        views: where test-time views were grounded (``models.grounding.mirror``), each view's own box in the
            view's coordinates, the view itself first, None where that view found nothing; empty otherwise.
    """

    status: Status
    box: Box | None
    raw: str
    reason: str = ""
    window: Box | None = None
    views: tuple[Box | None, ...] = ()

    @property
    def found(self) -> bool:
        return self.status == "found"


def parse_answer(text: object) -> GroundingAnswer:
    """Parse a generated answer; never raises.

    Rules: the first ``[a, b, c, d]`` group in the text is the box (anything around it is ignored);
    swapped corners are reordered; coordinates within :data:`RANGE_TOLERANCE` outside ``[0, 1]`` are
    clipped, larger excursions make the answer malformed; degenerate boxes (a side below
    :data:`MIN_SIDE`) are malformed. Without a box, a "not found" phrase gives ``not_found``,
    anything else ``malformed``.
    """
    raw = text if isinstance(text, str) else repr(text)
    match = _BOX_RE.search(raw) if isinstance(text, str) else None
    if match is None:
        if isinstance(text, str) and _NOT_FOUND_RE.search(raw):
            return GroundingAnswer("not_found", None, raw)
        return GroundingAnswer("malformed", None, raw, "no '[x1, y1, x2, y2]' box and no 'not found' in the text")
    try:
        vals = [float(g) for g in match.groups()]
    except ValueError:  # pragma: no cover - the regex only matches numbers
        return GroundingAnswer("malformed", None, raw, "box values are not numbers")
    if not all(math.isfinite(v) for v in vals):
        return GroundingAnswer("malformed", None, raw, "box values are not finite")
    lo, hi = -RANGE_TOLERANCE, 1.0 + RANGE_TOLERANCE
    if any(v < lo or v > hi for v in vals):
        return GroundingAnswer("malformed", None, raw, f"box values {vals} outside [0, 1]")
    vals = [min(max(v, 0.0), 1.0) for v in vals]
    x1, x2 = sorted((vals[0], vals[2]))
    y1, y2 = sorted((vals[1], vals[3]))
    if x2 - x1 < MIN_SIDE or y2 - y1 < MIN_SIDE:
        return GroundingAnswer("malformed", None, raw, f"degenerate box {vals}")
    return GroundingAnswer("found", Box(x1, y1, x2, y2), raw)
