"""Training goals beyond the recorded path: free-space goals drawn from a folder's cost map, and goal statistics.

iPlanner's goals are later poses of the recorded path (:func:`dearllava.data.dataset.goals_for_folder`):
a few metres ahead, rarely behind. In use a planner gets goals anywhere around it (far, to the side,
behind). :func:`freespace_goals` draws such goals from the free cells of the folder's cost map around
each frame's pose; the imperative loss scores any goal without a label, so they need no path.

Frames and units: poses are ``T_world_base`` (world frame: z up, metres; base frame: x forward,
y left, z up, origin on the floor under the robot). Sampling happens in the horizontal plane: a goal
at distance ``r`` (metres, planar) and bearing ``b`` (radians, counter-clockwise from the robot's
heading, i.e. the base x axis projected on the world xy plane; 0 = straight ahead, +-pi = behind)
lies at world ``xy = p_i + r (cos(yaw_i + b), sin(yaw_i + b))``. Its world height is the frame's
own height plus the floor rise between the robot's cell and the goal's cell
(``z_i + ground(goal) - ground(robot)``; ``z_i`` when the map has no ground layer), i.e. the goal
is "the robot standing there", exactly what an odometry goal is (a later base pose, whose z is the
floor under it). The world point is then expressed in frame i's base frame with the full
``inverse(T_world_base_i)``, as odometry goals are; on flat floor with a level robot that is
``(r cos b, r sin b, 0)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dearllava.errors import ConfigError

GOAL_SOURCES = ("odometry", "freespace", "mixed")

FAR_GOAL_M = 8.5
"""Distance (metres, planar) above which :func:`goal_statistics` counts a goal as far."""


@dataclass(frozen=True)
class FreeSpaceSampling:
    """Distribution of free-space goals (see :class:`dearllava.data.dataset.DatasetConfig`, whose
    ``goal_*`` fields build it).

    Attributes:
        min_distance / max_distance: planar distance range from the robot, metres. Before the
            free-space test distances are uniform in this range and bearings uniform in
            ``[-max_bearing, max_bearing]``; a draw is kept when its cell is free (and reachable),
            so the kept distribution is that one restricted to the free space around the robot.
        max_bearing: radians, ``pi`` = all around (ahead, sides, behind).
        max_cost: a cell is a goal cell when its cost is <= this (our cost scale: 0.5 = the robot's
            body touches an obstacle, 0.25 = about 0.15 m of clearance left beyond the robot radius).
        reachable: keep only goals in the robot's connected free component (4-connected cells with
            cost < ``passable_cost``), so goals are never behind a closed wall or outside a
            building; the component is the one of the robot's cell, or of the nearest passable cell
            when the robot's own cell is not passable.
        passable_cost: cost below which a cell connects components (0.5: the robot centre fits).
        stratify: split ``[min_distance, max_distance]`` into as many equal distance bands as an
            image has goals and draw goal k of every image in band k, so each image gets near and
            far goals and the kept distances stay close to uniform even where far cells are
            scarce (False: every goal draws from the whole range, which favours near goals indoors).
        tries: draws per goal in the vectorised first pass; goals that find no free cell are then
            drawn from the free cells of their band directly (weights ``1 / r``: the same
            distribution on a grid), or of the whole range when their band has none.
    """

    min_distance: float = 0.5
    max_distance: float = 12.0
    max_bearing: float = math.pi
    max_cost: float = 0.25
    reachable: bool = True
    passable_cost: float = 0.5
    stratify: bool = True
    tries: int = 32

    def __post_init__(self) -> None:
        if not (0.0 <= self.min_distance < self.max_distance and math.isfinite(self.max_distance)):
            raise ConfigError(
                f"need 0 <= goal_min_distance < goal_max_distance (finite), got {self.min_distance}, {self.max_distance}"
            )
        if not 0.0 < self.max_bearing <= math.pi:
            raise ConfigError(f"goal_max_bearing must be in (0, pi] radians, got {self.max_bearing}")
        if not math.isfinite(self.max_cost) or not math.isfinite(self.passable_cost):
            raise ConfigError("goal_max_cost and goal_passable_cost must be finite")
        if self.reachable and not self.max_cost < self.passable_cost:
            raise ConfigError(
                f"goal_max_cost ({self.max_cost}) must be below goal_passable_cost ({self.passable_cost}) "
                "when goals must be reachable"
            )
        if self.tries < 1:
            raise ConfigError(f"tries must be >= 1, got {self.tries}")


def _poses(odom: np.ndarray) -> np.ndarray:
    from dearllava.geometry.frames import pose7_to_matrix

    return np.stack([np.asarray(pose7_to_matrix(o), dtype=np.float64) for o in odom]).reshape(-1, 4, 4)


def _goal_cells(costmap, odom_xy: np.ndarray, sampling: FreeSpaceSampling) -> tuple[np.ndarray, np.ndarray]:
    """``(labels [nx, ny] int, robot_label [N] int)``: a cell is a goal cell of frame i when
    ``labels[cell] == robot_label[i] > 0``."""
    cost = costmap.cost
    goal_mask = cost <= sampling.max_cost
    n = len(odom_xy)
    if not sampling.reachable:
        labels = goal_mask.astype(np.int32)
        return labels, np.ones(n, dtype=np.int32)
    from scipy import ndimage

    comp, _ = ndimage.label(cost < sampling.passable_cost)  # 4-connected
    labels = np.where(goal_mask, comp, 0).astype(np.int32)
    ij = costmap.world_to_index(odom_xy)
    inside = costmap.contains(odom_xy)
    robot = np.zeros(n, dtype=np.int32)
    i = np.clip(ij[:, 0], 0, cost.shape[0] - 1)
    j = np.clip(ij[:, 1], 0, cost.shape[1] - 1)
    robot[inside] = comp[i[inside], j[inside]]
    stuck = inside & (robot == 0)
    if stuck.any() and comp.max() > 0:  # robot cell not passable: take the nearest passable cell's component
        near = ndimage.distance_transform_edt(comp == 0, return_distances=False, return_indices=True)
        robot[stuck] = comp[near[0][i[stuck], j[stuck]], near[1][i[stuck], j[stuck]]]
    return labels, robot


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def freespace_goals(
    odom: np.ndarray,
    costmap,
    num_goals: int,
    rng: np.random.Generator,
    sampling: FreeSpaceSampling | None = None,
    chunk: int = 4096,
) -> tuple[np.ndarray, np.ndarray]:
    """Free-space goals of every frame: ``(goals [N, num_goals, 3], valid [N, num_goals] bool)``.

    Args:
        odom: ``[N, 7]`` T_world_base ``[x, y, z, qx, qy, qz, qw]`` of the frames.
        costmap: the folder's :class:`~dearllava.costmap.CostMap` (world frame).
        num_goals: goals per frame.
        rng: the generator; the result is a pure function of its state (same seed, same goals).
        sampling: :class:`FreeSpaceSampling` (default: its defaults).
        chunk: frames per vectorised batch (memory bound only; does not change the result).

    Goals are metres in each frame's base frame (see module doc for the height). Every valid goal
    lies in a goal cell of the map (cost <= ``max_cost``; in the robot's free component when
    ``reachable``), at a planar distance in ``[min_distance, max_distance]`` and a bearing within
    ``max_bearing``. ``valid`` is False only where no such cell exists around the frame (e.g. the
    pose is outside the map); those entries are zeros and the caller substitutes another goal.
    """
    sampling = sampling or FreeSpaceSampling()
    odom = np.asarray(odom, dtype=np.float64).reshape(-1, 7)
    n, a = len(odom), int(num_goals)
    if a < 1:
        raise ConfigError(f"num_goals must be >= 1, got {num_goals}")
    T = _poses(odom)
    pos = T[:, :3, 3]
    yaw = np.arctan2(T[:, 1, 0], T[:, 0, 0])  # heading of the base x axis in the world xy plane
    labels, robot = _goal_cells(costmap, pos[:, :2], sampling)
    nx, ny = labels.shape
    res = costmap.resolution
    origin = np.asarray(costmap.origin, dtype=np.float64)
    lo, hi, bmax = sampling.min_distance, sampling.max_distance, sampling.max_bearing

    # Distance band of each slot: stratified (slot k: k-th of `a` equal bands) or the whole range.
    if sampling.stratify:
        edges = lo + (hi - lo) * np.arange(a + 1) / a
        band_lo, band_hi = edges[:-1], edges[1:]
    else:
        band_lo, band_hi = np.full(a, lo), np.full(a, hi)

    xy = np.zeros((n, a, 2), dtype=np.float64)
    valid = np.zeros((n, a), dtype=bool)
    tries = sampling.tries
    for s in range(0, n, chunk):
        e = min(s + chunk, n)
        u = rng.random((e - s, a, tries, 2))
        r = band_lo[None, :, None] + u[..., 0] * (band_hi - band_lo)[None, :, None]
        b = (2.0 * u[..., 1] - 1.0) * bmax
        ang = yaw[s:e, None, None] + b
        cand = pos[s:e, None, None, :2] + np.stack([r * np.cos(ang), r * np.sin(ang)], axis=-1)  # [n, a, tries, 2]
        ij = np.floor((cand - origin) / res).astype(np.int64)
        inside = (ij[..., 0] >= 0) & (ij[..., 0] < nx) & (ij[..., 1] >= 0) & (ij[..., 1] < ny)
        lab = labels[np.clip(ij[..., 0], 0, nx - 1), np.clip(ij[..., 1], 0, ny - 1)]
        ok = inside & (lab > 0) & (lab == robot[s:e, None, None])
        first = np.argmax(ok, axis=2)  # first kept draw of each (frame, slot)
        xy[s:e] = np.take_along_axis(cand, first[..., None, None], axis=2)[:, :, 0]
        valid[s:e] = np.take_along_axis(ok, first[..., None], axis=2)[..., 0]

    # Slots the first pass could not fill (little free space in their band): draw cells directly,
    # from the slot's band, else from the whole range.
    reach = math.ceil(hi / res) + 1
    for f in np.flatnonzero(~valid.all(axis=1)):
        if robot[f] == 0:
            continue
        c = np.floor((pos[f, :2] - origin) / res).astype(np.int64)
        i0, i1 = max(c[0] - reach, 0), min(c[0] + reach + 1, nx)
        j0, j1 = max(c[1] - reach, 0), min(c[1] + reach + 1, ny)
        if i0 >= i1 or j0 >= j1:
            continue
        cells = np.argwhere(labels[i0:i1, j0:j1] == robot[f]) + (i0, j0)
        centres = origin + (cells + 0.5) * res
        d = centres - pos[f, :2]
        dist = np.hypot(d[:, 0], d[:, 1])
        bear = _wrap(np.arctan2(d[:, 1], d[:, 0]) - yaw[f])
        around = (dist >= lo) & (dist <= hi) & (np.abs(bear) <= bmax)
        if not around.any():
            continue
        for k in np.flatnonzero(~valid[f]):
            keep = around & (dist >= band_lo[k]) & (dist <= band_hi[k])
            if not keep.any():
                keep = around
            w = 1.0 / np.maximum(dist[keep], res)
            xy[f, k] = centres[keep][rng.choice(int(keep.sum()), p=w / w.sum())]
            valid[f, k] = True

    # Heights: the frame's z plus the floor rise from the robot's cell to the goal's cell.
    z = np.repeat(pos[:, 2:3], a, axis=1)
    if costmap.ground is not None:
        z = z + costmap.value_at(xy, "ground") - costmap.value_at(pos[:, None, :2], "ground")
    world = np.concatenate([xy, z[..., None]], axis=-1)  # [N, A, 3]
    R, t = T[:, :3, :3], T[:, :3, 3]
    goals = np.einsum("nji,naj->nai", R, world - t[:, None, :])  # R^T (p_world - t)
    goals[~valid] = 0.0
    return goals, valid


def goal_statistics(goals, far_m: float = FAR_GOAL_M) -> dict:
    """Summary of goals ``[M, 3]`` in their frames' base frames (metres).

    Distances are planar (``hypot(x, y)``); bearing ``atan2(y, x)``. Keys: ``count``,
    ``median_distance_m``, ``mean_distance_m``, ``p90_distance_m``, ``max_distance_m``, ``far_m``,
    ``share_far`` (distance > ``far_m``), ``share_behind`` (x < 0), ``share_side``
    (45 deg < |bearing| < 135 deg), ``share_near`` (distance < 1 m). Empty input gives count 0
    and NaN values.
    """
    g = np.asarray(goals, dtype=np.float64).reshape(-1, 3)
    out = {"count": len(g), "far_m": float(far_m)}
    keys = ("median_distance_m", "mean_distance_m", "p90_distance_m", "max_distance_m",
            "share_far", "share_behind", "share_side", "share_near")
    if len(g) == 0:
        return out | {k: math.nan for k in keys}
    d = np.hypot(g[:, 0], g[:, 1])
    bear = np.abs(np.arctan2(g[:, 1], g[:, 0]))
    vals = (
        np.median(d), d.mean(), np.quantile(d, 0.9), d.max(),
        (d > far_m).mean(), (g[:, 0] < 0).mean(), ((bear > np.pi / 4) & (bear < 3 * np.pi / 4)).mean(), (d < 1.0).mean(),
    )
    return out | {k: float(v) for k, v in zip(keys, vals)}


def format_goal_statistics(stats: dict) -> str:
    """One line: ``median 3.00 m, p90 .., max .., 3.1% beyond 8.5 m, 10.0% behind, 20.0% to the side``."""
    if stats["count"] == 0:
        return "no goals"
    return (
        f"median {stats['median_distance_m']:.2f} m, p90 {stats['p90_distance_m']:.2f} m, "
        f"max {stats['max_distance_m']:.2f} m; {100 * stats['share_far']:.1f}% beyond {stats['far_m']:g} m, "
        f"{100 * stats['share_behind']:.1f}% behind (x < 0), {100 * stats['share_side']:.1f}% to the side"
    )
