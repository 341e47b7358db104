"""A second look at a small box: ground the query again in a crop around it, enlarged to the view's size.

Beyond the paper. At the tiny backbone's scale a person sitting behind a desk covers a few percent of
a 320 x 180 view, a handful of image tokens, and the answer's two-decimal coordinates are 3 px steps
there: the first answer often lands on the target but does not fit it (docs/grounding.md, session 11:
55 of 89 delivery boxes overlap the person, 21 reach IoU 0.5). The crop keeps the view's aspect ratio,
so the enlarged crop looks like a nearer view of the same scene, which the adapter was trained on.

:func:`zoom_window` picks the crop for a found box (None: no zoom, the box is already large);
:func:`box_from_window` maps the second answer's box back to the whole view's coordinates. The
:class:`~dearllava.models.grounding.inference.Grounder` runs both passes (``ZoomConfig`` there).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from dearllava.errors import ConfigError
from dearllava.models.grounding.answer import Box

#: What to do when the second look says "not found" (or gives no usable box).
ON_LOST = ("keep", "not_found")


@dataclass(frozen=True)
class ZoomConfig:
    """When and how far to zoom (all sizes are fractions of the view's width / height).

    Attributes:
        enabled: run the second look at all.
        context: the crop is this many times the box's larger relative side (the box's width over the
            view's width, or its height over the view's height), centred on the box: the desk and
            floor around a person stay in view.
        min_window: the crop is never smaller than this fraction of the view (zoom at most 1 / this).
        min_zoom: no second look when the crop would enlarge by less than this (a large box).
        on_lost: the second look found nothing: ``"keep"`` the first box, or report ``"not_found"``.
    """

    enabled: bool = True
    context: float = 2.5
    min_window: float = 0.25
    min_zoom: float = 1.5
    on_lost: str = "keep"

    def __post_init__(self) -> None:
        if self.context < 1.0:
            raise ConfigError(f"zoom context must be >= 1 (the crop holds the box), got {self.context}")
        if not 0.0 < self.min_window <= 1.0:
            raise ConfigError(f"zoom min_window must be in (0, 1], got {self.min_window}")
        if self.min_zoom < 1.0:
            raise ConfigError(f"zoom min_zoom must be >= 1, got {self.min_zoom}")
        if self.on_lost not in ON_LOST:
            raise ConfigError(f"zoom on_lost must be one of {ON_LOST}, got {self.on_lost!r}")

    def to_dict(self) -> dict:
        return asdict(self)


#: No second look (the grounding of sessions 1-12).
NO_ZOOM = ZoomConfig(enabled=False)


def zoom_window(box: Box, config: ZoomConfig) -> Box | None:
    """The crop (normalised, the view's aspect ratio) for a second look at ``box``; None: do not zoom.

    The crop's relative side ``s`` is ``context`` x the box's larger relative side, clipped to
    ``[min_window, 1]``; it is centred on the box and shifted, not shrunk, to stay inside the view.
    """
    if not config.enabled:
        return None
    side = max(box.x2 - box.x1, box.y2 - box.y1) * config.context
    side = min(max(side, config.min_window), 1.0)
    if 1.0 / side < config.min_zoom:
        return None
    cx, cy = 0.5 * (box.x1 + box.x2), 0.5 * (box.y1 + box.y2)
    x0 = min(max(cx - 0.5 * side, 0.0), 1.0 - side)
    y0 = min(max(cy - 0.5 * side, 0.0), 1.0 - side)
    return Box(x0, y0, x0 + side, y0 + side)


def crop_view(rgb: np.ndarray, window: Box) -> np.ndarray:
    """The window of a uint8 ``[H, W, 3]`` view, resized (bilinear, PIL) back to ``H x W``."""
    from PIL import Image

    h, w = rgb.shape[:2]
    x1, y1, x2, y2 = window.to_pixels(w, h)
    img = Image.fromarray(np.ascontiguousarray(rgb))
    return np.asarray(img.resize((w, h), Image.BILINEAR, box=(x1, y1, x2, y2)))


def box_from_window(box: Box, window: Box) -> Box:
    """A box answered in the enlarged window, in the whole view's normalised coordinates."""
    sx, sy = window.x2 - window.x1, window.y2 - window.y1
    return Box(window.x1 + box.x1 * sx, window.y1 + box.y1 * sy, window.x1 + box.x2 * sx, window.y1 + box.y2 * sy)
