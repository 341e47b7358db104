"""Goal projection: a grounded box + the synchronised depth image -> a 3D goal in the world frame.

Two rules, chosen by :attr:`ProjectionConfig.rule`:

* ``"depth_mode"`` (default) — depth from the **target's own pixels** inside the box. A box drawn
  around a person also covers what lies behind (a wall, the sky) and in front (the floor, a desk);
  its centre can fall on the background (a sitting person in profile, a thin target, a loose box).
  The rule takes the valid depths inside the box (optionally shrunk about its centre,
  ``box_shrink``), groups them into depth modes (a histogram in log-depth, so the width of a mode
  scales with the depth), and picks the **nearest dominant mode**: the nearest one that holds at
  least ``min_mode_share`` of the box's pixels (invalid pixels, e.g. sky, count in the total: a box
  that is mostly sky holds no target) and ``min_mode_ratio`` times the pixels of the box's largest
  mode, preferring the nearest such mode whose pixels reach ``min_mode_cover`` of the box's columns
  and rows (the box is drawn around its target, so the target spans it; a bench or a crate in front
  only covers a band of it), a column or row counting where the mode holds ``mode_line_share`` of its
  pixels; when none does, the mode that covers most (``mode_fallback``). It back-projects the **pixel centroid of that mode's pixels** (not the
  box centre) at the median depth of those pixels. Boxes of fewer than ``min_mode_box_px`` pixels
  (too few for modes) fall back to the centre window below.
* ``"centre_window"`` — the earlier rule: the median valid depth in a small window around the box
  centre (clipped to the box), back-projected at the box centre.

Both: ``g_cam = D * K^-1 [u, v, 1]^T`` in the camera optical frame (x right, y down, z forward),
``g_world = T_world_base @ T_base_camera @ g_cam``; pixel convention: integer = pixel centre.

When the depth cannot support a target, :func:`project_box` raises
:class:`dearllava.errors.TargetNotFoundError` (a :class:`~dearllava.errors.GroundingError`) with a
``reason``: ``"no_valid_depth"`` (too few valid depth pixels: the agent re-renders and re-grounds,
then ends with status ``no_valid_depth``) or ``"no_depth_mode"`` (valid depth, but no mode holds
``min_mode_share`` of the box: the agent reports ``not_found``). Never a goal at the origin.

Which rule is better was measured on held-out renders (``dearllava grounding goal-error``,
:mod:`dearllava.eval.goal_error`; figures in docs/grounding.md): the depth mode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from dearllava.errors import ConfigError, GroundingError, TargetNotFoundError
from dearllava.geometry.camera import PinholeCamera
from dearllava.geometry.frames import transform_points
from dearllava.models.grounding.answer import Box

#: Projection rules by name (:attr:`ProjectionConfig.rule`).
PROJECTION_RULES: tuple[str, ...] = ("depth_mode", "centre_window")
ProjectionRule = Literal["depth_mode", "centre_window"]

#: What :func:`box_depth_mode` takes when no mode spans the box (:attr:`ProjectionConfig.mode_fallback`).
MODE_FALLBACKS: tuple[str, ...] = ("nearest", "widest")

#: Log-depth histogram bins per mode width (a mode is a sliding window of this many bins).
_BINS_PER_MODE = 5


@dataclass(frozen=True)
class ProjectionConfig:
    """Options of :func:`project_box` (metres, pixels, fractions).

    Attributes:
        rule: ``"depth_mode"`` (default: nearest dominant depth mode of the box) or ``"centre_window"``
            (the earlier rule: median depth in a window at the box centre). See the module docstring.
        window_half_px: centre window: half size of the square window around the box centre; it is
            ``2 * half + 1`` wide, clipped to the image and to the box. Default 4 (9x9 pixels).
        min_valid_px: fewest valid depth pixels needed (in the window, or in the box for
            ``depth_mode``); fewer raise :class:`TargetNotFoundError` ``"no_valid_depth"``. Default 3.
        min_depth_m / max_depth_m: depth values outside this range count as invalid (metres);
            0 and non-finite values are always invalid. Defaults 0.05 and 50.
        box_shrink: depth mode: fraction of the box's width and height kept, about its centre, before
            the modes are formed (1 = the whole box). Default 1.0.
        mode_width_rel: depth mode: full width of one mode as a fraction of its depth (0.2: a mode at
            4 m spans about 3.6-4.4 m, the depth of a person or a chair plus stereo noise). Default 0.2.
        min_mode_share: depth mode: the fewest pixels a mode must hold, as a fraction of all pixels
            of the (shrunk) box, valid or not. No mode above it raises :class:`TargetNotFoundError`
            ``"no_depth_mode"``. Default 0.15.
        min_mode_ratio: depth mode: the fewest pixels a mode must hold relative to the largest mode
            of the box (0 = the nearest mode above ``min_mode_share``, whatever lies behind it).
            Default 0.3.
        min_mode_cover: depth mode: of the modes passing both, the nearest one whose pixels reach at
            least this fraction of the box's columns and of its rows is the target (a box is drawn
            around its target, so the target spans it; an occluder in front, a bench or a desk
            edge, covers only a band). When none does, the nearest passing mode. 0 = the nearest
            passing mode. Default 0.6.
        min_mode_box_px: depth mode: boxes with fewer pixels than this use the centre window
            (too few pixels for modes). Default 12.
        mode_line_share: depth mode: a column (row) of the box counts towards a mode's cover only where
            the mode holds at least this share of that column's (row's) pixels, so that a desk's thin
            leg down one side does not "span" the box's rows (0: one pixel suffices, the rule of sessions
            2-22). Default 0.05.
        mode_fallback: depth mode: the mode taken when no candidate reaches ``min_mode_cover``:
            ``"nearest"`` (the nearest candidate, sessions 2-22) or ``"widest"`` (the candidate of the
            largest cover, the nearest among equals). Default ``"widest"``.

    The defaults of the last two were chosen in session 23 on the selection set's goal error and kept
    by the agent suites (``realworld`` 17/35 as before, ``realworld-check`` 34/70 against 33;
    docs/grounding.md, "From the box to a goal"); :data:`EARLIER_DEPTH_MODE` is the earlier rule.
    """

    rule: ProjectionRule = "depth_mode"
    window_half_px: int = 4
    min_valid_px: int = 3
    min_depth_m: float = 0.05
    max_depth_m: float = 50.0
    box_shrink: float = 1.0
    mode_width_rel: float = 0.2
    min_mode_share: float = 0.15
    min_mode_ratio: float = 0.3
    min_mode_cover: float = 0.6
    min_mode_box_px: int = 12
    mode_line_share: float = 0.05
    mode_fallback: str = "widest"

    def __post_init__(self) -> None:
        if self.rule not in PROJECTION_RULES:
            raise ConfigError(f"unknown projection rule {self.rule!r} (have {', '.join(PROJECTION_RULES)})")
        if self.window_half_px < 0 or self.min_valid_px < 1 or not (0 <= self.min_depth_m < self.max_depth_m):
            raise ConfigError(f"invalid ProjectionConfig: {self}")
        if not (0 < self.box_shrink <= 1) or not (0 < self.mode_width_rel <= 2) \
                or not (0 < self.min_mode_share <= 1) or not (0 <= self.min_mode_ratio <= 1) \
                or not (0 <= self.min_mode_cover <= 1) \
                or self.min_mode_box_px < 1 or not (0 <= self.mode_line_share <= 1):
            raise ConfigError(f"invalid ProjectionConfig depth-mode options: {self}")
        if self.mode_fallback not in MODE_FALLBACKS:
            raise ConfigError(f"unknown mode_fallback {self.mode_fallback!r} (have {', '.join(MODE_FALLBACKS)})")


#: The depth-mode rule of sessions 2-22 (one pixel per line spans the box; the nearest mode when none does).
EARLIER_DEPTH_MODE = ProjectionConfig(mode_line_share=0.0, mode_fallback="nearest")


@dataclass(frozen=True)
class ProjectedGoal:
    """Result of :func:`project_box`.

    Attributes:
        goal_world: ``[3]`` metres, world frame.
        goal_camera: ``[3]`` metres, camera optical frame at the time of grounding.
        pixel: ``(u, v)`` the pixel back-projected (pixel-centre convention): the box centre for the
            centre window, the centroid of the chosen mode's pixels for the depth mode.
        depth_m: the depth used (metres, z-depth): a median of valid pixels.
        num_valid: number of valid depth pixels behind ``depth_m`` (the window's, or the mode's).
        rule: the rule that produced the goal: ``"depth_mode"``, ``"centre_window"``, or
            ``"centre_window_fallback"`` (depth mode on a box too small for modes).
        mode_share: depth mode: the chosen mode's pixels / all pixels of the (shrunk) box (None otherwise).
        half_width_m: half the box's width in metres at ``depth_m`` (``0.5 * box width px * depth_m / fx``):
            how far to either side of ``pixel`` the target's reference point may lie.
        depth_spread_m: spread of the depth behind the goal (metres): the 10th..90th percentile range of
            the chosen mode's pixels (depth mode), ``mode_width_rel * depth_m`` for the centre window.
        target_world: ``[3]`` metres, world frame: the back-projected point on the target when
            ``goal_world`` was moved off it (:func:`stand_off`); None when ``goal_world`` is that point.
    """

    goal_world: np.ndarray
    goal_camera: np.ndarray
    pixel: tuple[float, float]
    depth_m: float
    num_valid: int
    rule: str = "centre_window"
    mode_share: float | None = None
    half_width_m: float | None = None
    depth_spread_m: float | None = None
    target_world: np.ndarray | None = None

    @property
    def target_point(self) -> np.ndarray:
        """The point on the target (world frame, m): ``target_world``, else ``goal_world``."""
        return self.goal_world if self.target_world is None else self.target_world

    @property
    def uncertainty_m(self) -> float | None:
        """Radius (metres, ground plane) within which the box and its depth place the target:
        ``hypot(half_width_m, depth_spread_m / 2)`` (None when either is unknown). The agent rejects a
        re-grounded goal that jumps farther than this (:class:`dearllava.agent.agent.RegroundConfig`)."""
        if self.half_width_m is None or self.depth_spread_m is None:
            return None
        return float(math.hypot(self.half_width_m, 0.5 * self.depth_spread_m))


def stand_off(goal: ProjectedGoal, from_xy, distance_m: float) -> ProjectedGoal:
    """``goal`` with ``goal_world`` moved ``distance_m`` back towards ``from_xy`` (the robot's world
    position at the image) in the ground plane, height kept, and ``target_world`` the point on the
    target. The back-projected point lies on the target's visible surface, so a goal there is inside
    an obstacle's reach: the robot would touch a desk or a person lying across the approach before its
    base is within the success radius of it. Never past ``from_xy``; ``distance_m`` 0 returns ``goal``."""
    if distance_m < 0 or not math.isfinite(distance_m):
        raise ConfigError(f"stand-off distance must be >= 0, got {distance_m!r}")
    if distance_m == 0:
        return goal
    target = np.asarray(goal.target_point, dtype=np.float64)
    delta = target[:2] - np.asarray(from_xy, dtype=np.float64)[:2]
    dist = float(np.hypot(*delta))
    moved = target.copy()
    if dist > 0:
        moved[:2] = target[:2] - delta / dist * min(distance_m, dist)
    return replace(goal, goal_world=moved, target_world=target)


def _valid(values: np.ndarray, config: ProjectionConfig) -> np.ndarray:
    """Boolean mask of valid depths: finite, > 0, inside ``[min_depth_m, max_depth_m]``."""
    with np.errstate(invalid="ignore"):
        return np.isfinite(values) & (values > 0) & (values >= config.min_depth_m) & (values <= config.max_depth_m)


def _box_pixel_range(box_px, w: int, h: int) -> tuple[int, int, int, int]:
    """Columns ``c0:c1`` and rows ``r0:r1`` of the pixels whose centre ``k + 0.5`` lies in the box edges."""
    bx1, by1, bx2, by2 = box_px
    c0, c1 = int(np.ceil(bx1 - 0.5)), int(np.floor(bx2 - 0.5)) + 1
    r0, r1 = int(np.ceil(by1 - 0.5)), int(np.floor(by2 - 0.5)) + 1
    return max(c0, 0), min(c1, w), max(r0, 0), min(r1, h)


def _check_depth(depth) -> np.ndarray:
    depth = np.asarray(depth)
    if depth.ndim != 2 or depth.size == 0:
        raise GroundingError(f"depth image must be a non-empty [H, W] array, got shape {depth.shape}")
    return depth


def window_median_depth(
    depth: np.ndarray, u: float, v: float, config: ProjectionConfig = ProjectionConfig(),
    clip_box_px: tuple[float, float, float, float] | None = None,
) -> tuple[float, int]:
    """Median of the valid depth (metres) in the window around pixel ``(u, v)`` (the centre-window rule).

    ``clip_box_px`` (pixel edges ``x1, y1, x2, y2``) restricts the window to the box's pixels. Invalid:
    non-finite, ``<= 0``, or outside ``[min_depth_m, max_depth_m]``. Returns ``(median, count)``;
    raises :class:`TargetNotFoundError` (``"no_valid_depth"``) when fewer than ``min_valid_px`` are valid.
    """
    depth = _check_depth(depth)
    h, w = depth.shape
    if not (np.isfinite(u) and np.isfinite(v)):
        raise GroundingError(f"box centroid is not finite: ({u}, {v})")
    cu, cv = round(u), round(v)
    r = config.window_half_px
    c0, c1, r0, r1 = cu - r, cu + r + 1, cv - r, cv + r + 1
    if clip_box_px is not None:
        bc0, bc1, br0, br1 = _box_pixel_range(clip_box_px, w, h)
        c0, c1, r0, r1 = max(c0, bc0), min(c1, bc1), max(r0, br0), min(r1, br1)
    c0, c1, r0, r1 = max(c0, 0), min(c1, w), max(r0, 0), min(r1, h)
    patch = np.asarray(depth[r0:r1, c0:c1], dtype=np.float64) if (c1 > c0 and r1 > r0) else np.empty(0)
    valid = patch[_valid(patch, config)]
    if valid.size < config.min_valid_px:
        raise TargetNotFoundError(
            f"no valid depth at the target: {valid.size} valid pixel(s) in the window around "
            f"(u={u:.1f}, v={v:.1f}), need {config.min_valid_px}", reason="no_valid_depth")
    return float(np.median(valid)), int(valid.size)


@dataclass(frozen=True)
class DepthMode:
    """The chosen depth mode of a box (:func:`box_depth_mode`).

    Attributes:
        u / v: pixel centroid of the mode's pixels (pixel-centre convention).
        depth_m: median depth of the mode's pixels (metres).
        num_pixels: pixels in the mode; share: ``num_pixels`` / all pixels of the (shrunk) box.
        num_valid: valid depth pixels in the box; box_pixels: all pixels of the (shrunk) box.
        depth_lo_m / depth_hi_m: 10th / 90th percentile of the mode's depths (metres).
    """

    u: float
    v: float
    depth_m: float
    num_pixels: int
    share: float
    num_valid: int
    box_pixels: int
    depth_lo_m: float | None = None
    depth_hi_m: float | None = None


def shrink_box_px(box_px, shrink: float) -> tuple[float, float, float, float]:
    """Pixel-edge box scaled by ``shrink`` (0..1] about its centre."""
    x1, y1, x2, y2 = box_px
    cx, cy, hw, hh = 0.5 * (x1 + x2), 0.5 * (y1 + y2), 0.5 * shrink * (x2 - x1), 0.5 * shrink * (y2 - y1)
    return (cx - hw, cy - hh, cx + hw, cy + hh)


def box_depth_mode(depth: np.ndarray, box_px, config: ProjectionConfig = ProjectionConfig()) -> DepthMode:
    """The nearest dominant depth mode of the pixels inside ``box_px`` (pixel edges ``x1, y1, x2, y2``).

    Valid depths of the (``box_shrink``-scaled) box go into a histogram of ``log(depth)`` with
    ``_BINS_PER_MODE`` bins per mode width (``log(1 + mode_width_rel)``); the pixel count of every
    window of one mode width is summed. The candidate modes are the local maxima of that count holding
    at least ``min_mode_share`` of the box's pixels (valid or not) and ``min_mode_ratio`` times the
    largest window's count. From the nearest on, each candidate's pixels are re-centred once on their
    median depth (a window of one mode width about it); the first whose pixels reach
    ``min_mode_cover`` of the box's columns and of its rows is the mode (none: ``mode_fallback``).

    Raises :class:`TargetNotFoundError`: ``"no_valid_depth"`` (fewer than ``min_valid_px`` valid
    pixels) or ``"no_depth_mode"`` (no window holds ``min_mode_share`` of the box).
    """
    depth = _check_depth(depth)
    h, w = depth.shape
    c0, c1, r0, r1 = _box_pixel_range(shrink_box_px(box_px, config.box_shrink), w, h)
    if c1 <= c0 or r1 <= r0:
        raise TargetNotFoundError(f"no valid depth at the target: the box {tuple(round(b, 1) for b in box_px)} "
                                  f"holds no pixel of the {w}x{h} image", reason="no_valid_depth")
    patch = np.asarray(depth[r0:r1, c0:c1], dtype=np.float64)
    total = patch.size
    ok = _valid(patch, config)
    n_valid = int(ok.sum())
    if n_valid < config.min_valid_px:
        raise TargetNotFoundError(
            f"no valid depth at the target: {n_valid} valid pixel(s) of {total} in the box, need "
            f"{config.min_valid_px}", reason="no_valid_depth")
    rows, cols = np.nonzero(ok)
    d = patch[rows, cols]
    z = np.log(d)
    width = math.log1p(config.mode_width_rel)
    bin_w = width / _BINS_PER_MODE
    z0 = float(z.min())
    idx = np.minimum(((z - z0) / bin_w).astype(np.int64), 10**6)
    counts = np.bincount(idx)
    # window sums: window j covers bins j .. j + _BINS_PER_MODE - 1 (nearest depth first)
    win = np.convolve(counts, np.ones(_BINS_PER_MODE, dtype=np.int64), mode="full")[_BINS_PER_MODE - 1:]
    if win.max() < config.min_mode_share * total:
        raise TargetNotFoundError(
            f"the box's depth supports no target: its largest depth mode holds {win.max()} of {total} pixels "
            f"({win.max() / total:.0%}), need {config.min_mode_share:.0%}", reason="no_depth_mode")
    need = max(config.min_mode_share * total, config.min_mode_ratio * win.max())
    bh, bw = patch.shape
    chosen, chosen_cover = None, -1.0
    for j in _mode_peaks(win, need):  # nearest first
        sel = (idx >= j) & (idx < j + _BINS_PER_MODE)
        zc = float(np.median(z[sel]))
        sel = np.abs(z - zc) <= 0.5 * width  # re-centred on the mode's median depth
        cover = _mode_cover(rows[sel], cols[sel], bh, bw, config.mode_line_share)
        if cover >= config.min_mode_cover:
            chosen = sel
            break
        if chosen is None or (config.mode_fallback == "widest" and cover > chosen_cover):
            chosen, chosen_cover = sel, cover  # the fallback, if no mode spans the box
    sel = chosen
    n = int(sel.sum())
    u = float(cols[sel].mean()) + c0
    v = float(rows[sel].mean()) + r0
    lo, hi = np.percentile(d[sel], [10.0, 90.0])
    return DepthMode(u, v, float(np.median(d[sel])), n, n / total, n_valid, total, float(lo), float(hi))


def _mode_cover(rows: np.ndarray, cols: np.ndarray, bh: int, bw: int, line_share: float) -> float:
    """How far a mode's pixels (``rows``, ``cols`` in a ``bh`` x ``bw`` box) span the box: the smaller of
    the shares of the box's columns and of its rows that hold at least ``line_share`` of their pixels in the
    mode (and at least one)."""
    per_col = np.bincount(cols, minlength=bw)
    per_row = np.bincount(rows, minlength=bh)
    cols_in = np.count_nonzero(per_col >= max(line_share * bh, 1))
    rows_in = np.count_nonzero(per_row >= max(line_share * bw, 1))
    return min(cols_in / bw, rows_in / bh)


def _mode_peaks(win: np.ndarray, need: float) -> list[int]:
    """Window starts of the depth modes, nearest first: the local maxima of the window counts
    (first bin of a plateau) that hold at least ``need`` pixels."""
    padded = np.concatenate([[-1], win, [-1]])
    return [j for j in range(win.size)
            if win[j] >= need and padded[j + 1] > padded[j] and padded[j + 1] >= padded[j + 2]]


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
    ``T_world_base`` is the robot pose at the time of the image, ``T_base_camera`` the camera mount;
    ``config.rule`` picks the rule (module docstring). Raises :class:`GroundingError` when the depth
    has the wrong shape, and its subclass :class:`TargetNotFoundError` when the depth in the box
    supports no target (``reason`` ``"no_valid_depth"`` or ``"no_depth_mode"``).
    """
    depth = np.asarray(depth)
    if depth.shape != (camera.height, camera.width):
        raise GroundingError(f"depth shape {depth.shape} does not match the camera ({camera.height}, {camera.width})")
    box_px = box.to_pixels(camera.width, camera.height)
    rule, share, spread = config.rule, None, None
    if rule == "depth_mode":
        c0, c1, r0, r1 = _box_pixel_range(shrink_box_px(box_px, config.box_shrink), camera.width, camera.height)
        if max(c1 - c0, 0) * max(r1 - r0, 0) < config.min_mode_box_px:
            rule = "centre_window_fallback"
    if rule == "depth_mode":
        m = box_depth_mode(depth, box_px, config)
        u, v, d, n, share = m.u, m.v, m.depth_m, m.num_pixels, m.share
        spread = m.depth_hi_m - m.depth_lo_m
    else:
        u, v = box.centroid_pixels(camera.width, camera.height)
        d, n = window_median_depth(depth, u, v, config, clip_box_px=box_px)
        spread = config.mode_width_rel * d
    half_w = 0.5 * (box_px[2] - box_px[0]) * d / camera.fx
    g_cam = camera.backproject_pixels([u], [v], [d])[0]
    T_world_camera = np.asarray(T_world_base, dtype=np.float64) @ np.asarray(T_base_camera, dtype=np.float64)
    g_world = transform_points(T_world_camera, g_cam[None, :])[0]
    return ProjectedGoal(np.asarray(g_world, dtype=np.float64), g_cam, (float(u), float(v)), d, n, rule, share,
                         float(half_w), float(spread))


#: Height band (metres above the floor) of the returns a goal must keep clear of (:func:`clear_goal`):
#: lower than the cost maps' 0.25 m, so a person lying on the floor counts.
CLEARANCE_BAND_M = (0.05, 1.5)


def clear_goal(goal: ProjectedGoal, depth: np.ndarray, camera: PinholeCamera, T_world_base: np.ndarray,
               T_base_camera: np.ndarray, clearance_m: float, step_m: float = 0.05) -> ProjectedGoal:
    """``goal`` moved back towards the robot (ground plane, along the line from the robot to the goal)
    until it lies at least ``clearance_m`` from every return of ``depth`` in :data:`CLEARANCE_BAND_M`.

    Beyond the paper. The projected point lies on the target's visible surface, and a stand-off of a
    fixed distance does not take a long target off the goal: a person lying across the approach, or a
    desk in front of a sitting one, still covers the goal, and the robot touches it before its base is
    within the success radius (``docs/grounding.md``, session 13). With ``clearance_m`` the robot's
    circumscribed radius, a robot whose base reaches the goal touches nothing the camera saw there.
    ``target_world`` keeps the point on the target. A goal that is already clear is returned as it is;
    when no point of the line is clear (the robot stands in clutter), ``goal`` is returned unchanged.
    """
    if not (math.isfinite(clearance_m) and clearance_m >= 0):
        raise ConfigError(f"goal clearance must be >= 0 m, got {clearance_m!r}")
    if clearance_m == 0:
        return goal
    from dearllava.costmap.build import CostMapConfig
    from dearllava.costmap.depth import DepthCostMapConfig, obstacle_points

    band = CostMapConfig(obstacle_z_min=CLEARANCE_BAND_M[0], obstacle_z_max=CLEARANCE_BAND_M[1])
    pts = obstacle_points(depth, camera, T_base_camera, DepthCostMapConfig(costmap=band, surface_thickness_m=0.0))
    if not len(pts):
        return goal
    T = np.asarray(T_world_base, dtype=np.float64)
    obstacles = transform_points(T, pts)[:, :2]
    start, robot = np.asarray(goal.goal_world, dtype=np.float64), T[:2, 3]
    delta = robot - start[:2]
    length = float(np.hypot(*delta))
    for s in np.arange(0.0, length + 1e-9, step_m):
        p = start[:2] + delta / max(length, 1e-12) * s
        if float(np.min(np.hypot(*(obstacles - p).T))) >= clearance_m:
            if s == 0.0:
                return goal
            moved = start.copy()
            moved[:2] = p
            return replace(goal, goal_world=moved, target_world=np.asarray(goal.target_point, dtype=np.float64))
    return goal
