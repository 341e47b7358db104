"""A depth bumper: how far the robot can still drive straight ahead before its footprint meets
something the depth image sees.

The real-robot runtime's last line of defence (``RuntimeConfig.stop_distance_m``): the learned
planner and its fear head decide the route; this only stops the base when a return of the current
depth image lies in the corridor the footprint sweeps straight ahead, closer than the stop distance
to its front edge. The simulator's episodes (the paper's evaluation) do not use it, so their
collision counts stay the planner's own.

Frames and units: depth ``[H, W]`` metres along the optical axis (0 = no return); ``T_base_camera``
camera optical frame -> base frame (x forward, y left, z up, z = 0 the floor); metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dearllava.control.vehicle import DiscFootprint, Footprint, RectangleFootprint
from dearllava.errors import ConfigError


@dataclass(frozen=True)
class BumperConfig:
    """Which depth returns count as being in the way (metres).

    Attributes:
        min_height_m: returns below this height above the floor are floor (stereo noise, a kerb the base
            rolls over) (0.10 m).
        max_height_m: returns above this are overhead (a table top the base passes under is still in
            the way below it) (1.6 m).
        side_margin_m: the corridor is the footprint's width plus this on each side (0.05 m).
        min_points: fewest returns in the corridor that count as an obstacle (a lone noisy pixel does
            not) (5).
    """

    min_height_m: float = 0.10
    max_height_m: float = 1.6
    side_margin_m: float = 0.05
    min_points: int = 5

    def __post_init__(self) -> None:
        if not (0.0 <= self.min_height_m < self.max_height_m):
            raise ConfigError(f"BumperConfig: need 0 <= min_height_m < max_height_m, got "
                              f"{self.min_height_m!r}, {self.max_height_m!r}")
        if self.side_margin_m < 0 or self.min_points < 1:
            raise ConfigError("BumperConfig: side_margin_m must be >= 0 and min_points >= 1")


def front_and_half_width(footprint: Footprint) -> tuple[float, float]:
    """The footprint's front edge x and half width in the base frame (m)."""
    if isinstance(footprint, RectangleFootprint):
        return footprint.center_x + 0.5 * footprint.length, 0.5 * footprint.width
    if isinstance(footprint, DiscFootprint):
        return footprint.radius, footprint.radius
    raise ConfigError(f"bumper: unknown footprint {footprint!r}")


def free_distance_ahead(depth: np.ndarray, camera, T_base_camera: np.ndarray, footprint: Footprint,
                        config: BumperConfig | None = None) -> float | None:
    """Distance (m) from the footprint's front edge to the nearest obstacle return straight ahead, or
    None when the depth image shows nothing in that corridor. ``camera`` is the depth image's
    :class:`~dearllava.geometry.camera.PinholeCamera`."""
    cfg = config or BumperConfig()
    d = np.asarray(depth, dtype=np.float32)
    valid = np.isfinite(d) & (d > 0)
    if not valid.any():
        return None
    v, u = np.nonzero(valid)
    pts_cam = camera.backproject_pixels(u, v, d[v, u])
    T = np.asarray(T_base_camera, dtype=np.float64)
    pts = pts_cam @ T[:3, :3].T + T[:3, 3]
    front, half_w = front_and_half_width(footprint)
    ahead = pts[:, 0] - front
    keep = ((ahead > -0.05) & (np.abs(pts[:, 1]) <= half_w + cfg.side_margin_m)
            & (pts[:, 2] >= cfg.min_height_m) & (pts[:, 2] <= cfg.max_height_m))
    if int(keep.sum()) < cfg.min_points:
        return None
    # the min_points-th nearest return: one stray pixel in front of a clear corridor does not count
    nearest = np.partition(ahead[keep], cfg.min_points - 1)[cfg.min_points - 1]
    return max(0.0, float(nearest))
