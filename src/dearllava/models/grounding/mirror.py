"""Test-time views: ground the query in the view, its mirror image and shifted copies, and average the boxes.

Beyond the paper. The adapter's box for one view is one noisy draw: at the tiny scale a target spans a
few image tokens and each coordinate is a two-decimal number token. The mirrored view (left and right
swapped in the image and in the query: "the chair on the left" becomes "the chair on the right") asks
the same question of a view the adapter has not seen, and its box, mirrored back, is a second draw; the
view shifted ``shift_px`` left and right (:attr:`MirrorConfig.shift_px`) gives two more. Every further box
that agrees with the first (IoU >= ``min_agreement``) is averaged with it; one that does not is left out
(that view may have found another object). With ``fuse="consensus"`` the first view's box has no
precedence: the box that the most views agree with is the one averaged (the first view only breaks
ties), so one view that boxed the wrong object is outvoted. By default the first view alone decides
"found" / "not found" (the further views are grounded only where it found something); with
``not_found_votes=k`` every view is grounded and the answer is "not found" where at least k of them found
nothing (session 22). Measured on the held-out renders and the agent suites (docs/grounding.md, sessions
13-14, 21-22).
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass, replace

import numpy as np

from dearllava.errors import ConfigError
from dearllava.models.grounding.answer import Box, GroundingAnswer, iou

_SIDE = re.compile(r"\b(left|right)(most)?\b", re.IGNORECASE)

#: How the views' boxes are fused (:attr:`MirrorConfig.fuse`).
FUSE_RULES = ("first", "consensus")


@dataclass(frozen=True)
class MirrorConfig:
    """Attributes:
        enabled: also ground the mirrored view.
        min_agreement: a second box is averaged in only when its IoU with the first is at least this (0.2).
        shift_px: also ground the view shifted this many pixels left and right (the edge column repeated),
            two more draws averaged the same way (0: none; with the mirror off, the shifts alone).
        fuse: ``"first"`` (the first view's box, averaged with the boxes that agree with it) or
            ``"consensus"`` (the box most views agree with, averaged with those; see the module doc).
        shift_mirror: shift the mirrored view too (with ``enabled`` and ``shift_px``: six views, the
            view and its mirror each at 0 and +-``shift_px``).
        not_found_votes: 0 (the default): the first view alone decides "not found", and the further views
            are grounded only where it found something. k >= 1: every view is grounded, the answer is
            "not found" where at least k views found nothing (a box shifted out of the view counts as
            nothing), and otherwise the boxes found are fused by ``fuse``, the first one found in the
            first view's place. At most the number of views.
    """

    enabled: bool = True
    min_agreement: float = 0.2
    shift_px: int = 0
    fuse: str = "first"
    shift_mirror: bool = False
    not_found_votes: int = 0

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_agreement <= 1.0:
            raise ConfigError(f"mirror min_agreement must be in [0, 1], got {self.min_agreement}")
        if int(self.shift_px) != self.shift_px or self.shift_px < 0:
            raise ConfigError(f"mirror shift_px must be an integer >= 0, got {self.shift_px!r}")
        if self.fuse not in FUSE_RULES:
            raise ConfigError(f"mirror fuse must be one of {', '.join(FUSE_RULES)}, got {self.fuse!r}")
        views = 1 + len(self.looks())
        if int(self.not_found_votes) != self.not_found_votes or not 0 <= self.not_found_votes <= views:
            raise ConfigError(f"mirror not_found_votes must be an integer from 0 to the number of views ({views}), "
                              f"got {self.not_found_votes!r}")

    @property
    def extra_views(self) -> bool:
        """Whether any view beside the first is grounded."""
        return self.enabled or self.shift_px > 0

    def grounds_further(self, first: GroundingAnswer) -> bool:
        """Whether the further views are grounded after the first view answered ``first``."""
        return self.extra_views and (first.found or self.not_found_votes > 0)

    def looks(self) -> list[tuple[bool, int]]:
        """The further views, each ``(mirrored, shift in px)``, in the order they are grounded."""
        shifts = (self.shift_px, -self.shift_px) if self.shift_px else ()
        out = [(True, 0)] if self.enabled else []
        out += [(False, k) for k in shifts]
        if self.enabled and self.shift_mirror:
            out += [(True, k) for k in shifts]
        return out

    def to_dict(self) -> dict:
        return asdict(self)


#: One look at the view only (the grounding of sessions 1-12).
NO_MIRROR = MirrorConfig(enabled=False)

#: The agent's view shift (pixels of its 320 x 180 view; ``AgentConfig.mirror``: the mirror and these shifts).
AGENT_VIEW_SHIFT_PX = 8
#: How the agent fuses its views' boxes (``AgentConfig.mirror``; :data:`FUSE_RULES`). Since session 21 the box
#: most views agree with: with the session-21 adapter and six views it drove ``realworld`` 17/35 (the same as four
#: views, "first") and ``realworld-check`` 33/70 against 31 (docs/grounding.md, "Measured (session 21)").
AGENT_FUSE = "consensus"
#: Whether the agent shifts its mirrored view too (``AgentConfig.mirror``): six views in all, since session 21.
AGENT_SHIFT_MIRROR = True
#: The agent's ``MirrorConfig.not_found_votes``: 0, the first view alone decides "not found".
AGENT_NOT_FOUND_VOTES = 0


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


def fuse_views(first: GroundingAnswer, boxes: list[Box], config: MirrorConfig, note: str = "") -> GroundingAnswer:
    """The first answer fused with the further views' ``boxes`` (view coordinates), by ``config.fuse``:
    ``"first"``: its box averaged with the boxes that overlap it by at least ``config.min_agreement``;
    ``"consensus"``: the box (the first's or a further one) that the most boxes overlap so, averaged
    with them (the earlier box wins a tie). The first answer as it is when it found nothing or no box
    agrees with the chosen one."""
    if not first.found:
        return first
    every = [first.box] + list(boxes)
    centre = first.box
    if config.fuse == "consensus":
        support = [sum(iou(b, c) >= config.min_agreement for c in every) for b in every]
        centre = every[int(np.argmax(support))]  # argmax takes the first of equals: the first view's
    agree = [b for b in every if iou(centre, b) >= config.min_agreement]
    if len(agree) < 2:
        return first
    mean = Box(*np.mean([b.as_list() for b in agree], axis=0).tolist())
    return GroundingAnswer("found", mean, f"{first.raw} | {note}" if note else first.raw)


def fuse_answers(first: GroundingAnswer, further: list[Box | None], config: MirrorConfig,
                 note: str = "further views") -> GroundingAnswer:
    """The answer of every view: ``first`` (the view's own) and ``further`` (each further view's box in the
    view's coordinates, None where it found nothing), by ``config.not_found_votes`` (see
    :class:`MirrorConfig`) and then :func:`fuse_views`; the result records every view's box (``views``)."""
    views = (first.box if first.found else None, *further)
    found = [b for b in views if b is not None]
    if not config.not_found_votes:
        out = fuse_views(first, found[1:] if first.found else [], config, note)
    elif len(views) - len(found) >= config.not_found_votes:
        out = first if not first.found else GroundingAnswer(
            "not_found", None, f"{first.raw} | not found in {len(views) - len(found)} of {len(views)} views")
    else:
        lead = first if first.found else GroundingAnswer("found", found[0], f"{first.raw} | found by {note}")
        out = fuse_views(lead, found[1:], config, note)
    return replace(out, views=views)


def shift_view(rgb: np.ndarray, k: int) -> np.ndarray:
    """The view's content moved ``k`` px right (left for k < 0), the edge column repeated."""
    rgb = np.asarray(rgb)
    out = np.empty_like(rgb)
    if k > 0:
        out[:, k:], out[:, :k] = rgb[:, :-k], rgb[:, :1]
    elif k < 0:
        out[:, :k], out[:, k:] = rgb[:, -k:], rgb[:, -1:]
    else:
        out[:] = rgb
    return out


def unshift_box(box: Box, k: int, width: int) -> Box | None:
    """A box answered in the view shifted ``k`` px, in the view's coordinates (None: shifted out of it)."""
    s = k / width
    x1, x2 = min(max(box.x1 - s, 0.0), 1.0), min(max(box.x2 - s, 0.0), 1.0)
    return Box(x1, box.y1, x2, box.y2) if x2 > x1 else None
