"""The test-time wrappers' inputs as batches: depth ``[B, H, W]`` and goals ``[B, 3]``, checked once."""

from __future__ import annotations

import numpy as np

from dearllava.errors import ConfigError


def depth_goal_batch(depth, goal, what: str) -> tuple[np.ndarray, np.ndarray]:
    """``(depth [B, H, W] float32 metres, goals [B, 3] float64 metres, base frame)`` from one view and goal
    or a batch of them (one goal for a batch of views is repeated). ``what`` names the wrapper in the
    :class:`~dearllava.errors.ConfigError` raised for any other shape."""
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim == 2:
        d = d[None]
    if d.ndim != 3:
        raise ConfigError(f"{what}: depth must be [H, W] or [B, H, W] metres, got shape {list(d.shape)}")
    b = d.shape[0]
    g = np.asarray(goal, dtype=np.float64).reshape(-1, 3)
    if g.shape[0] == 1 and b > 1:
        g = np.repeat(g, b, axis=0)
    if g.shape[0] != b:
        raise ConfigError(f"{what}: {b} depth images, {g.shape[0]} goals")
    return d, g
