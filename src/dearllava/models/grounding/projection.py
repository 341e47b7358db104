"""Goal projection: a grounded box + the synchronised depth image -> a 3D goal in the world frame.

Steps (paper, Sec. III-A, with the robustness fix the paper's discussion asks for):

1. the box centroid ``(u, v)`` (camera pixel convention, integer = pixel centre);
2. depth ``D``: the **median of the valid depth** in a small window around the centroid (clipped to
   the box), not a single pixel — a single pixel on a thin or distant target often hits the
   background or a hole;
3. ``g_cam = D * K^-1 [u, v, 1]^T`` in the camera optical frame (x right, y down, z forward);
4. ``g_world = T_world_base @ T_base_camera @ g_cam``.

No valid depth in the window raises :class:`dearllava.errors.GroundingError` — never a goal at the
origin. The agent catches it and re-grounds (or reports).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dearllava.errors import ConfigError, GroundingError
from dearllava.geometry.camera import PinholeCamera
from dearllava.geometry.frames import transform_points
from dearllava.models.grounding.answer import Box


@dataclass(frozen=True)
class ProjectionConfig:
    """Options of :func:`project_box`.

    Attributes:
        window_half_px: half size of the square depth window around the centroid (pixels); the window is
            ``2 * half + 1`` wide, clipped to the image and to the box. Default 4 (9x9 pixels).
        min_valid_px: fewest valid depth pixels needed in the window (else GroundingError). Default 3.
        min_depth_m / max_depth_m: depth values outside this range count as invalid (metres);
            0 and non-finite values are always invalid. Defaults 0.05 and 50.
    """

    window_half_px: int = 4
    min_valid_px: int = 3
    min_depth_m: float = 0.05
    max_depth_m: float = 50.0

    def __post_init__(self) -> None:
        if self.window_half_px < 0 or self.min_valid_px < 1 or not (0 <= self.min_depth_m < self.max_depth_m):
            raise ConfigError(f"invalid ProjectionConfig: {self}")


@dataclass(frozen=True)
class ProjectedGoal:
    """Result of :func:`project_box`.

    Attributes:
        goal_world: ``[3]`` metres, world frame.
        goal_camera: ``[3]`` metres, camera optical frame at the time of grounding.
        pixel: ``(u, v)`` the centroid used (pixel-centre convention).
        depth_m: the median depth used (metres, z-depth).
        num_valid: number of valid depth pixels in the window.
    """

    goal_world: np.ndarray
    goal_camera: np.ndarray
    pixel: tuple[float, float]
    depth_m: float
    num_valid: int


def window_median_depth(
    depth: np.ndarray, u: float, v: float, config: ProjectionConfig = ProjectionConfig(),
    clip_box_px: tuple[float, float, float, float] | None = None,
) -> tuple[float, int]:
    """Median of the valid depth (metres) in the window around pixel ``(u, v)``.

    ``clip_box_px`` (pixel edges ``x1, y1, x2, y2``) restricts the window to the box's pixels. Invalid:
    non-finite, ``<= 0``, or outside ``[min_depth_m, max_depth_m]``. Returns ``(median, count)``;
    raises :class:`GroundingError` when fewer than ``min_valid_px`` pixels are valid.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2 or depth.size == 0:
        raise GroundingError(f"depth image must be a non-empty [H, W] array, got shape {depth.shape}")
    h, w = depth.shape
    if not (np.isfinite(u) and np.isfinite(v)):
        raise GroundingError(f"box centroid is not finite: ({u}, {v})")
    cu, cv = int(round(u)), int(round(v))
    r = config.window_half_px
    c0, c1, r0, r1 = cu - r, cu + r + 1, cv - r, cv + r + 1
    if clip_box_px is not None:
        bx1, by1, bx2, by2 = clip_box_px
        # pixel k lies in the box when its centre k + 0.5 is inside the edge interval
        c0, c1 = max(c0, int(np.ceil(bx1 - 0.5))), min(c1, int(np.floor(bx2 - 0.5)) + 1)
        r0, r1 = max(r0, int(np.ceil(by1 - 0.5))), min(r1, int(np.floor(by2 - 0.5)) + 1)
    c0, c1, r0, r1 = max(c0, 0), min(c1, w), max(r0, 0), min(r1, h)
    patch = np.asarray(depth[r0:r1, c0:c1], dtype=np.float64) if (c1 > c0 and r1 > r0) else np.empty(0)
    valid = patch[np.isfinite(patch) & (patch > 0) & (patch >= config.min_depth_m) & (patch <= config.max_depth_m)]
    if valid.size < config.min_valid_px:
        raise GroundingError(
            f"no valid depth at the target: {valid.size} valid pixel(s) in the window around "
            f"(u={u:.1f}, v={v:.1f}), need {config.min_valid_px}"
        )
    return float(np.median(valid)), int(valid.size)


def project_box(
    box: Box,
    depth: np.ndarray,
    camera: PinholeCamera,
    T_world_base: np.ndarray,
    T_base_camera: np.ndarray,
    config: ProjectionConfig = ProjectionConfig(),
) -> ProjectedGoal:
    """Project a normalised box (of an image aligned with ``depth``) to a world-frame goal (metres).

    ``depth`` is z-depth in metres on the ``camera`` grid ``[camera.height, camera.width]``;
    ``T_world_base`` is the robot pose at the time of the image, ``T_base_camera`` the camera mount.
    Raises :class:`GroundingError` when the depth has the wrong shape or no valid value at the target.
    """
    depth = np.asarray(depth)
    if depth.shape != (camera.height, camera.width):
        raise GroundingError(f"depth shape {depth.shape} does not match the camera ({camera.height}, {camera.width})")
    u, v = box.centroid_pixels(camera.width, camera.height)
    d, n = window_median_depth(depth, u, v, config, clip_box_px=box.to_pixels(camera.width, camera.height))
    g_cam = camera.backproject_pixels([u], [v], [d])[0]
    T_world_camera = np.asarray(T_world_base, dtype=np.float64) @ np.asarray(T_base_camera, dtype=np.float64)
    g_world = transform_points(T_world_camera, g_cam[None, :])[0]
    return ProjectedGoal(np.asarray(g_world, dtype=np.float64), g_cam, (float(u), float(v)), d, n)
