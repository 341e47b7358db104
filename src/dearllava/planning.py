"""The one door every planner goes through: ``plan(depth, goal) -> Plan``.

Frames and units
----------------
* ``depth``: float32 metres, shape ``[H, W]`` or ``[B, H, W]``, camera optical frame image grid;
  0 (or non-finite) means "no return".
* ``goal``: metres, **robot base frame** of the current pose (x forward, y left, z up),
  shape ``[3]`` or ``[B, 3]``.
* ``Plan.keypoints`` / ``Plan.trajectory``: metres, robot base frame at the time of planning.

The evaluator, the agent and the benchmarks only rely on this protocol, so iPlanner, the VLM
planner, the oracle and the straight-line planner are interchangeable.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass
class Plan:
    """Output of one planning call (batched: leading dimension B).

    Attributes:
        keypoints: ``[B, K, 3]`` metres, robot base frame (K = 5 for the learned planners).
        trajectory: ``[B, M, 3]`` metres, robot base frame; the spline through origin + keypoints.
        fear: ``[B]`` collision probability mu in [0, 1].
    """

    keypoints: np.ndarray
    trajectory: np.ndarray
    fear: np.ndarray

    def __post_init__(self) -> None:
        self.keypoints = np.asarray(self.keypoints, dtype=np.float32)
        self.trajectory = np.asarray(self.trajectory, dtype=np.float32)
        self.fear = np.asarray(self.fear, dtype=np.float32).reshape(-1)

    @property
    def is_finite(self) -> bool:
        """False when any output is NaN/inf (the evaluator then ends the episode as 'invalid plan')."""
        return bool(
            np.isfinite(self.keypoints).all() and np.isfinite(self.trajectory).all() and np.isfinite(self.fear).all()
        )

    def __getitem__(self, i: int) -> Plan:
        return Plan(self.keypoints[i : i + 1], self.trajectory[i : i + 1], self.fear[i : i + 1])


@runtime_checkable
class Planner(Protocol):
    """Anything that plans from a depth image and a robot-frame goal.

    Optional keyword arguments a planner may use: ``rgb`` (uint8 ``[H, W, 3]`` or ``[B, H, W, 3]``),
    ``camera`` (:class:`dearllava.geometry.camera.PinholeCamera`), ``state`` (simulator-only
    privileged info, used by the oracle). Planners must ignore keywords they do not need.
    """

    name: str

    def plan(self, depth: np.ndarray, goal: np.ndarray, **kwargs) -> Plan: ...


def check_plan(plan) -> str | None:
    """Why ``plan`` cannot be followed (a one-line reason), or None when it can.

    Unusable: not a :class:`Plan`, NaN/inf anywhere, a trajectory that is not ``[B, M, >=2]`` with
    B, M >= 1, or no fear value. The simulator's episodes and the robot runtime both stop on it.
    """
    if not isinstance(plan, Plan):
        return f"planner returned {type(plan).__name__}, not a Plan"
    if not plan.is_finite:
        return "plan contains NaN or inf"
    t = plan.trajectory
    if t.ndim != 3 or t.shape[0] < 1 or t.shape[1] < 1 or t.shape[2] < 2:
        return f"trajectory must be [B, M, 3], got shape {list(t.shape)}"
    if plan.fear.size < 1:
        return "plan has no fear value"
    return None
