""":class:`MirroredPlanner`: a planner asked twice, on its view and on the view's mirror image (beyond the paper).

Why: the learned planner's plans are noisy draws, and the grounding adapter's boxes got better when the
box of the mirrored view was averaged in (``docs/grounding.md``, session 13). The world has no preferred
side, so the mirror image of a depth image, with the goal mirrored (``y -> -y``), is as good a question
as the original; its plan, mirrored back, is a second draw of the same answer. Where the two plans agree
(every keypoint within ``agree_m``), they are averaged; where they do not (they pass an obstacle on
different sides), the mean would run into it, so the first plan stands.

Frames and units: depth z-depth metres ``[H, W]`` or ``[B, H, W]`` (the image flipped left-right is the
view of a camera mirrored in the base's x-z plane; the simulator's and iPlanner's principal point lies
within a pixel of the image centre, so the camera is passed on unchanged); goals and plans in the base
frame (x forward, y left, z up; metres), mirrored by ``y -> -y``. ``rgb`` images, when given, are
flipped with the depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dearllava.errors import ConfigError
from dearllava.planning import Plan
from dearllava.refine.inputs import depth_goal_batch

_FLIP_Y = np.array([1.0, -1.0, 1.0], dtype=np.float32)


@dataclass
class MirrorPlanConfig:
    """``agree_m``: metres; the two plans are averaged only where every pair of corresponding keypoints
    lies within this distance. 0 never averages (the first plan always stands). The default, 1.0 m, was
    chosen on the loss gap of frames of three worlds no suite uses (indoor, forest and office 971; the
    shipped adapter: 0.5 m 1.61x, 1.0 m 1.60x, 2.0 m and always 1.59x, plain 1.64x; the smallest within
    0.005 of the best mean loss, since a mean of plans that pass an obstacle on both sides runs into
    it; ``docs/vlm-planner.md``)."""

    agree_m: float = 1.0

    def __post_init__(self) -> None:
        if not np.isfinite(self.agree_m) or self.agree_m < 0:
            raise ConfigError(f"mirror: agree_m must be a finite distance >= 0 (metres), got {self.agree_m}")


class MirroredPlanner:
    """``plan(depth, goal, **kw) -> Plan``: ``inner``'s plan averaged with the mirror-image plan where they
    agree (module doc). ``inner`` must be a batch planner that reads only the images and the goal (the
    checkpoint planners, ``batch_planning``): the view and its mirror go in one batch. A planner that reads
    privileged state (the oracle) would get an unmirrored world, so it is refused.
    ``last_agreed``: which rows of the last call were averaged (for inspection only)."""

    def __init__(self, inner, config: MirrorPlanConfig | None = None, name: str | None = None) -> None:
        self.inner = inner
        self.config = config or MirrorPlanConfig()
        self.name = name or f"mirror:{getattr(inner, 'name', type(inner).__name__)}"
        if not getattr(inner, "batch_planning", False):
            raise ConfigError(f"mirror: {getattr(inner, 'name', type(inner).__name__)} is not a learned planner that "
                              "plans a batch from the images alone (iplanner:DIR, vlm:DIR)")
        self.batch_planning = True
        self.device = getattr(inner, "device", "cpu")
        self.needs_observations = True  # it plans from the images
        self.last_agreed = np.zeros(0, dtype=bool)

    def reset(self) -> None:
        """Start of an episode: resets the wrapped planner (this wrapper keeps no state between calls)."""
        if hasattr(self.inner, "reset"):
            self.inner.reset()

    def plan(self, depth, goal, rgb=None, **kwargs) -> Plan:
        d, g = depth_goal_batch(depth, goal, "mirror")
        b = d.shape[0]
        views = np.concatenate([d, d[:, :, ::-1]])  # the views, then their mirror images
        goals = np.concatenate([g, g * _FLIP_Y])
        images = None
        if rgb is not None:
            images = np.asarray(rgb).reshape(d.shape + (3,))
            images = np.ascontiguousarray(np.concatenate([images, images[:, :, ::-1]]))
        both = self.inner.plan(views, goals, **({} if images is None else {"rgb": images}), **kwargs)
        first = Plan(both.keypoints[:b], both.trajectory[:b], both.fear[:b])
        mirrored = Plan(both.keypoints[b:], both.trajectory[b:], both.fear[b:])
        kp_m, traj_m = mirrored.keypoints * _FLIP_Y, mirrored.trajectory * _FLIP_Y
        # Each row on its own: a row whose plan or mirrored plan is not finite keeps its first plan (an invalid
        # first plan then ends that episode as it would without the mirror); the other rows may still average.
        finite = np.ones(b, dtype=bool)
        for p in (first, mirrored):
            finite &= (np.isfinite(p.keypoints).all(axis=(1, 2)) & np.isfinite(p.trajectory).all(axis=(1, 2))
                       & np.isfinite(p.fear.reshape(b, -1)).all(axis=1))
        with np.errstate(invalid="ignore"):
            gap = np.linalg.norm(first.keypoints - kp_m, axis=-1).max(axis=-1)  # [B] metres
        agreed = finite & (gap <= self.config.agree_m)
        self.last_agreed = agreed
        keypoints, trajectory, fear = first.keypoints.copy(), first.trajectory.copy(), first.fear.copy()
        # The learned planners' trajectory is a spline through the keypoints sampled at fixed parameter
        # values, so the mean of two trajectories is the spline of the mean keypoints.
        keypoints[agreed] = 0.5 * (first.keypoints[agreed] + kp_m[agreed])
        trajectory[agreed] = 0.5 * (first.trajectory[agreed] + traj_m[agreed])
        fear[agreed] = 0.5 * (first.fear[agreed] + mirrored.fear[agreed])
        return Plan(keypoints, trajectory, fear)
