"""Mirror augmentation of a planner batch (``TrainConfig.mirror_probability``; beyond the paper).

The world has no preferred side: the depth image flipped left-right, with the goal mirrored in the base's
x-z plane (``y -> -y``), is a view the robot could have had, and the plan the network makes for it,
mirrored back, must pass the *original* cost map as well as a plan made from the original view. So the
imperative loss scores a mirrored sample without any mirrored cost map: the network sees the mirrored
inputs, its keypoints and trajectory are mirrored back, and the loss runs on the sample's own map, odometry
and goal. The spline through the keypoints is linear in them, so mirroring the trajectory equals the
spline of the mirrored keypoints. This doubles the views a pass over the data shows, at no cost in labels;
``dearllava.refine.mirror`` asks a trained planner the same mirrored question at test time.

Frames and units: images ``[B, C, H, W]`` (width last; the camera's principal point is taken to lie on the
image centre, as in the simulator and iPlanner's data); goals, keypoints and trajectories in the base frame
(x forward, y left, z up; metres).
"""

from __future__ import annotations

import dataclasses

import torch

#: Batch keys holding images (flipped along their last axis, the width).
IMAGE_KEYS = ("depth", "rgb")


def mirror_mask(batch_size: int, probability: float, device=None, generator: torch.Generator | None = None
                ) -> torch.Tensor:
    """``[B]`` bool: which samples are mirrored, each with ``probability`` (torch's global RNG unless
    ``generator``, so the trainer's seeding and its saved RNG state make it reproducible across resumes)."""
    if probability <= 0:
        return torch.zeros(batch_size, dtype=torch.bool, device=device)
    draw = torch.rand(batch_size, generator=generator)
    return (draw < probability).to(device)


def _flip_y(points: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
    """``points [B, ..., 3]`` with ``y`` negated in the rows where ``rows`` ``[B]`` is True (a new tensor)."""
    sign = torch.ones(points.shape[0], *([1] * (points.dim() - 2)), 3, dtype=points.dtype, device=points.device)
    sign[rows.to(points.device), ..., 1] = -1.0
    return points * sign


def mirror_inputs(batch: dict, rows: torch.Tensor) -> dict:
    """A shallow copy of ``batch`` whose rows ``rows`` ``[B]`` (bool) have their images flipped left-right
    and their goal mirrored (``y -> -y``); every other key (odometry, map index, targets) is the original."""
    if not bool(rows.any()):
        return batch
    out = dict(batch)
    for key in IMAGE_KEYS:
        if key in batch and batch[key] is not None:
            image = batch[key]
            sel = rows.to(image.device).view(-1, *([1] * (image.dim() - 1)))
            out[key] = torch.where(sel, image.flip(-1), image)
    out["goal"] = _flip_y(batch["goal"], rows)
    return out


def unmirror_output(output, rows: torch.Tensor):
    """The :class:`~dearllava.models.outputs.PlannerOutput` of :func:`mirror_inputs`'s batch, with the plans
    of the mirrored rows mirrored back into the original view's base frame (fear and scores unchanged)."""
    if not bool(rows.any()):
        return output
    changes = {"keypoints": _flip_y(output.keypoints, rows), "trajectory": _flip_y(output.trajectory, rows)}
    for name in ("candidates", "candidate_trajectories"):
        value = getattr(output, name)
        if value is not None:
            changes[name] = _flip_y(value, rows)
    return dataclasses.replace(output, **changes)
