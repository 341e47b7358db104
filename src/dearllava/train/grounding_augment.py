"""Mirror and shift augmentation of grounding samples (``GroundingTrainConfig.mirror_probability`` /
``max_shift_px``; beyond the paper).

A view flipped left-right, with "left" and "right" swapped in its query and its box mirrored, is a view the
robot could have had with the same answer; so is the view moved a few pixels sideways with its box moved
alike. The test-time views of :mod:`dearllava.models.grounding.mirror` ask the trained adapter exactly these
questions; here the training samples are drawn so, each time a sample is read, which shows the adapter more
views per pass than the folders hold, at no cost in labels.

* Mirror: with probability ``mirror_probability`` the image is flipped (:func:`mirror_view`), the query's sides
  swapped (:func:`mirror_query`: "the chair on the left" -> "the chair on the right") and the box mirrored
  (:func:`mirror_box`). A "not found" sample stays "not found".
* Shift: an integer shift ``k`` drawn uniformly from ``[-max_shift_px, max_shift_px]``; the content moves ``k`` px
  right, the edge column repeated (:func:`shift_view`), and the box with it. Where the shifted box would lose
  more than a quarter of its width at the image's edge, the sample is not shifted: a target half out of view
  is another question ("on the left" may no longer hold), so no label is made up for it.

Draws use torch's global RNG: the trainer seeds it and saves its state, so a resumed run draws as an
uninterrupted one would (with ``num_workers > 0`` each worker's RNG is seeded from it by the DataLoader).
Images are uint8 ``[H, W, 3]``; boxes normalised ``[x1, y1, x2, y2]`` (x to the right, y down).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch

from dearllava.errors import ConfigError
from dearllava.models.grounding.answer import Box
from dearllava.models.grounding.mirror import mirror_box, mirror_query, mirror_view, shift_view

#: The share of a box's width a shift may push out of the image before the sample is left unshifted.
MAX_CUT_FRACTION = 0.25


def check_augmentation(mirror_probability: float, max_shift_px: int) -> None:
    """Raise :class:`ConfigError` unless ``mirror_probability`` is in [0, 1] and ``max_shift_px`` an integer >= 0."""
    if not 0.0 <= mirror_probability <= 1.0:
        raise ConfigError(f"mirror_probability must be in [0, 1], got {mirror_probability}")
    if int(max_shift_px) != max_shift_px or max_shift_px < 0:
        raise ConfigError(f"max_shift_px must be an integer >= 0, got {max_shift_px!r}")


def shifted_box(box: Sequence[float], k: int, width: int) -> list[float] | None:
    """``box`` (normalised) in the view moved ``k`` px right, clipped to the image; None where the move would
    cut more than :data:`MAX_CUT_FRACTION` of its width. A box touching the edge the content moves away from
    keeps that edge: :func:`shift_view` repeats the edge column there, which is the target's own colour."""
    x1, y1, x2, y2 = (float(v) for v in box)
    s = k / width
    n1, n2 = min(max(x1 + s, 0.0), 1.0), min(max(x2 + s, 0.0), 1.0)
    if k > 0 and x1 * width < 1.0:
        n1 = 0.0
    if k < 0 and x2 * width > width - 1.0:
        n2 = 1.0
    if n2 - n1 < (1.0 - MAX_CUT_FRACTION) * (x2 - x1) or n2 <= n1:
        return None
    return [n1, y1, n2, y2]


class AugmentedGroundingDataset:
    """``dataset`` (items ``{rgb, query, box, ...}``) with each item mirrored / shifted as drawn (module doc).

    Attributes other than ``__getitem__`` / ``__len__`` are the wrapped dataset's (``items`` for the
    curriculum's levels), so the trainer and the task read it as they read the dataset itself.
    """

    def __init__(self, dataset, mirror_probability: float = 0.0, max_shift_px: int = 0):
        check_augmentation(mirror_probability, max_shift_px)
        self.dataset = dataset
        self.mirror_probability = float(mirror_probability)
        self.max_shift_px = int(max_shift_px)

    def __len__(self) -> int:
        return len(self.dataset)

    def __getattr__(self, name: str):
        if name == "dataset":  # not set yet (e.g. while unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.dataset, name)

    def __getitem__(self, i: int) -> dict:
        return augment_item(self.dataset[i], self.mirror_probability, self.max_shift_px)


def augment_item(item: Mapping, mirror_probability: float, max_shift_px: int) -> dict:
    """One draw of the augmentation for ``item`` (a new dict; the item itself is not changed). Only ``rgb``,
    ``query`` and ``box`` change; other keys (``level``, ``sample``) are the original's."""
    out = dict(item)
    rgb, box = np.asarray(item["rgb"]), item["box"]
    if mirror_probability > 0 and float(torch.rand(())) < mirror_probability:
        rgb, out["query"] = mirror_view(rgb), mirror_query(str(item["query"]))
        if box is not None:
            box = mirror_box(Box(*box)).as_list()
    if max_shift_px > 0:
        k = int(torch.randint(-max_shift_px, max_shift_px + 1, ()))
        moved = None if box is None else shifted_box(box, k, rgb.shape[1])
        if k != 0 and (box is None or moved is not None):
            rgb, box = shift_view(rgb, k), moved
    out["rgb"], out["box"] = rgb, None if box is None else list(box)
    return out
