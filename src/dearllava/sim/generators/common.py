"""Shared helpers of the generators: a footprint mask for non-overlapping placement (world xy, metres)."""

from __future__ import annotations

import numpy as np


class Placer:
    """Coarse xy mask (``res`` m cells) of used floor: rectangles are tested and marked before placing.

    ``reserve`` marks areas that must stay free (corridors, doors) without counting them as obstacles.
    """

    def __init__(self, bounds, res: float = 0.1):
        self.origin = np.asarray(bounds[0], float)
        size = np.asarray(bounds[1], float) - self.origin
        self.res = res
        self.shape = tuple(int(np.ceil(v / res)) for v in size)
        self.used = np.zeros(self.shape, bool)
        self.reserved = np.zeros(self.shape, bool)

    def _cells(self, center, size, yaw=0.0, margin=0.0):
        cx, cy = center
        hx, hy = size[0] / 2 + margin, size[1] / 2 + margin
        r = float(np.hypot(hx, hy))
        i0 = max(int((cx - r - self.origin[0]) / self.res), 0)
        i1 = min(int((cx + r - self.origin[0]) / self.res) + 1, self.shape[0])
        j0 = max(int((cy - r - self.origin[1]) / self.res), 0)
        j1 = min(int((cy + r - self.origin[1]) / self.res) + 1, self.shape[1])
        if i0 >= i1 or j0 >= j1:
            return None, None
        ii, jj = np.mgrid[i0:i1, j0:j1]
        x = self.origin[0] + (ii + 0.5) * self.res - cx
        y = self.origin[1] + (jj + 0.5) * self.res - cy
        c, s = np.cos(yaw), np.sin(yaw)
        lx, ly = c * x + s * y, -s * x + c * y
        inside = (np.abs(lx) <= hx) & (np.abs(ly) <= hy)
        return (slice(i0, i1), slice(j0, j1)), inside

    def in_bounds(self, center, size, yaw=0.0, margin=0.0) -> bool:
        r = float(np.hypot(size[0], size[1])) / 2 + margin
        lo = self.origin + r
        hi = self.origin + np.array(self.shape) * self.res - r
        return bool((np.asarray(center) >= lo).all() and (np.asarray(center) <= hi).all())

    def free(self, center, size, yaw=0.0, margin=0.0) -> bool:
        if not self.in_bounds(center, size, yaw):
            return False
        sl, inside = self._cells(center, size, yaw, margin)
        if sl is None:
            return False
        return not (inside & (self.used[sl] | self.reserved[sl])).any()

    def mark(self, center, size, yaw=0.0, reserve=False) -> None:
        sl, inside = self._cells(center, size, yaw)
        if sl is not None:
            target = self.reserved if reserve else self.used
            target[sl] |= inside

    def try_place(self, center, size, yaw=0.0, margin=0.0) -> bool:
        if self.free(center, size, yaw, margin):
            self.mark(center, size, yaw)
            return True
        return False

    def density(self) -> float:
        return float(self.used.mean())


def pick(rng: np.random.Generator, options):
    return options[int(rng.integers(0, len(options)))]


OBJECT_COLORS = ("red", "green", "blue", "yellow", "orange", "purple", "white", "black", "pink", "cyan")
CLOTHES = ("blue", "red", "green", "yellow", "orange", "purple", "black", "white")
