"""Differentiable cubic trajectory through the robot origin and K keypoints (robot base frame, metres).

Convention (iPlanner's ``TrajGeneratorFromPFreeRot``): the origin ``(0, 0, 0)`` is prepended to the K
keypoints, the curve parameter is the keypoint index (origin at ``t = 0``, keypoint k at ``t = k``)
and the curve is sampled every ``step`` of that index (default 0.1, so 5 keypoints give 51 points).

Interpolant: a piecewise cubic **Hermite** spline with Catmull-Rom tangents (for unit knot spacing the
tangent at an inner knot is the mean of the two neighbouring chords; the end tangents are the end
chords). This is the tangent rule iPlanner uses, so the same keypoints give the same trajectory as
iPlanner's code. It passes exactly through every keypoint, is C1, and each sample depends only on the
four neighbouring knots. Written by hand because torch has no batched spline.
"""

from __future__ import annotations

import math

import torch

from dearllava.errors import ConfigError


def sample_parameters(num_keypoints: int, step: float, device=None, dtype=torch.float32) -> torch.Tensor:
    """Curve parameters ``t`` in ``[0, num_keypoints]``: ``0, step, 2*step, ...`` ending exactly at K.

    When K is not a multiple of ``step`` the end ``t = K`` is appended so the last keypoint is hit.
    """
    if step <= 0 or not math.isfinite(step):
        raise ConfigError(f"spline step must be a positive finite number, got {step}")
    n = math.floor(num_keypoints / step + 1e-6)
    t = torch.arange(n + 1, device=device, dtype=torch.float64) * step
    if num_keypoints - float(t[-1]) > 1e-6:
        t = torch.cat([t, torch.tensor([float(num_keypoints)], dtype=torch.float64, device=device)])
    else:
        t[-1] = float(num_keypoints)  # remove rounding error so the last keypoint is hit exactly
    return t.to(dtype)


def hermite_interpolate(knots: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Evaluate the Catmull-Rom Hermite spline through ``knots [B, P, D]`` (knot k at parameter k).

    ``t``: ``[M]`` parameters in ``[0, P-1]``. Returns ``[B, M, D]``; differentiable w.r.t. ``knots``.
    """
    P = knots.shape[1]
    if P < 2:
        raise ConfigError("spline needs at least 2 knots")
    chords = knots[:, 1:] - knots[:, :-1]  # [B, P-1, D]
    tangents = torch.cat([chords[:, :1], 0.5 * (chords[:, 1:] + chords[:, :-1]), chords[:, -1:]], dim=1)
    seg = t.floor().long().clamp(0, P - 2)  # [M]
    u = (t - seg.to(t.dtype)).to(knots.dtype)[None, :, None]  # [1, M, 1]
    u2, u3 = u * u, u * u * u
    h00 = 2 * u3 - 3 * u2 + 1
    h10 = u3 - 2 * u2 + u
    h01 = -2 * u3 + 3 * u2
    h11 = u3 - u2
    return h00 * knots[:, seg] + h10 * tangents[:, seg] + h01 * knots[:, seg + 1] + h11 * tangents[:, seg + 1]


def spline_trajectory(keypoints: torch.Tensor, step: float = 0.1) -> torch.Tensor:
    """Trajectory ``[B, M, 3]`` (base frame, metres) through the origin and ``keypoints [B, K, D]``.

    ``M = K / step + 1`` (51 for K = 5, step 0.1); sample 0 is the origin and sample
    ``round(k / step)`` is keypoint k exactly. Differentiable w.r.t. ``keypoints``.
    """
    if keypoints.dim() != 3 or keypoints.shape[1] < 1:
        raise ConfigError(
            f"spline_trajectory: keypoints must be [B, K, D] with K >= 1, got {tuple(keypoints.shape)}"
        )
    B, K, D = keypoints.shape
    origin = torch.zeros(B, 1, D, dtype=keypoints.dtype, device=keypoints.device)
    knots = torch.cat([origin, keypoints], dim=1)
    t = sample_parameters(K, step, device=keypoints.device, dtype=torch.float64)
    return hermite_interpolate(knots, t)


def straight_reference(goal: torch.Tensor, num_points: int) -> torch.Tensor:
    """Evenly spaced straight path from the origin to ``goal [B, D]``: ``[B, num_points, D]``.

    Point 0 is the origin, the last point is the goal (base frame, metres). Used as the motion
    reference (iPlanner builds it as a spline through origin and goal, which is this straight line).
    """
    if num_points < 2:
        raise ConfigError(f"straight_reference needs num_points >= 2, got {num_points}")
    s = torch.linspace(0.0, 1.0, num_points, dtype=goal.dtype, device=goal.device)
    return s[None, :, None] * goal[:, None, :]
