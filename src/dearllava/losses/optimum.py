"""The imperative loss's own optimum: per-sample keypoints that minimise it (a reference and a labeller).

The learned planners are trained label-free on :func:`dearllava.losses.imperative.imperative_loss`.
:func:`optimise_keypoints` finds, for every sample of a batch, the K keypoints whose spline
trajectory (:func:`dearllava.geometry.spline.spline_trajectory`) minimises that loss directly:

* The fear term depends on the keypoints only through its (non-differentiable) labels, and is
  minimised by predicting the label itself; so the solver minimises the **trajectory part**
  ``alpha * C_obs + beta * C_goal + gamma * C_motion (+ height_weight * C_height)`` and reports the
  fear label of the best trajectory as its collision probability.
* Several starts per sample (:func:`initial_keypoints`): keypoints evenly on the straight line to the
  goal and lateral detours left and right of it (so it can go round a wall the straight line
  crosses), plus any starts the caller adds (e.g. a warm start from the previous plan).
* All samples and starts are one tensor ``[B * S, K, 3]`` optimised together by Adam (step size
  decaying from ``lr`` to ``lr_final`` on a cosine) for a fixed number of iterations (the loss of one row does not depend on the others, so this is B * S
  independent optimisations). Every row keeps the best keypoints it has seen (the starts included),
  and each sample keeps its best row: the result's loss is never above any start's loss.

Frames and units: goals, keypoints and trajectories in the robot **base frame** of each sample
(x forward, y left, z up, metres); ``odom`` is ``T_world_base`` ``[x, y, z, qx, qy, qz, qw]``; cost maps
are world frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from dearllava.costmap.lookup import CostMapBank
from dearllava.errors import ConfigError
from dearllava.geometry.frames import pose7_to_matrix_torch
from dearllava.geometry.spline import spline_trajectory
from dearllava.losses.imperative import ImperativeLossConfig, LossTerms, imperative_loss


@dataclass
class LossOptConfig:
    """Settings of the keypoint optimiser (defaults: 256 samples in about a second on one CPU thread).

    Attributes:
        num_keypoints: K, keypoints per trajectory (5, as the learned planners output).
        step: spline sampling step in keypoint-index units (0.1, the planners' value: M = 10 K + 1 points).
        iterations: Adam steps per start (100: on training-like samples of indoor:1 / forest:1,
            ``benchmarks/bench_lossopt.py``, the mean loss is within 0.5 % of 400 iterations from
            13 starts; 60 iterations: 1.1 %, 40: 2.7 %).
        lr: Adam's initial step size, metres (0.1: a keypoint can move several metres over the run).
        lr_final: step size reached at the last iteration by a cosine decay (0.01 m: fine convergence).
        lateral_offsets: peak sideways offsets (metres, >= 0) of the detour starts; each value gives
            one start to the left and one to the right of the straight line (1 and 2.5 m: round a
            wall or a door frame in the training worlds). Empty: the straight start only.
        straight_start: include the straight line as a start (True; False: the detours and the
            caller's ``extra_starts`` only, e.g. to refine a given plan without replacing it).
        fix_z: hold every keypoint's z at its start value (the straight line's, i.e. flat ground for
            a goal at z = 0) and optimise x, y only (True: the robot drives on the floor; the height
            term is off by default anyway).
        dtype: torch dtype of the optimisation ("float32", what training uses; or "float64").
    """

    num_keypoints: int = 5
    step: float = 0.1
    iterations: int = 100
    lr: float = 0.1
    lr_final: float = 0.01
    lateral_offsets: tuple[float, ...] = (1.0, 2.5)
    straight_start: bool = True
    fix_z: bool = True
    dtype: str = "float32"

    def __post_init__(self) -> None:
        if isinstance(self.lateral_offsets, (int, float)):
            self.lateral_offsets = (float(self.lateral_offsets),)
        self.lateral_offsets = tuple(float(v) for v in self.lateral_offsets)
        if int(self.num_keypoints) != self.num_keypoints or self.num_keypoints < 1:
            raise ConfigError(f"LossOptConfig.num_keypoints must be an integer >= 1, got {self.num_keypoints}")
        if int(self.iterations) != self.iterations or self.iterations < 0:
            raise ConfigError(f"LossOptConfig.iterations must be an integer >= 0, got {self.iterations}")
        self.num_keypoints, self.iterations = int(self.num_keypoints), int(self.iterations)
        for name in ("step", "lr", "lr_final"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"LossOptConfig.{name} must be a positive number, got {v!r}")
        if any(not (math.isfinite(v) and v >= 0) for v in self.lateral_offsets):
            raise ConfigError(f"LossOptConfig.lateral_offsets must be finite and >= 0, got {self.lateral_offsets}")
        if self.dtype not in ("float32", "float64"):
            raise ConfigError(f"LossOptConfig.dtype must be 'float32' or 'float64', got {self.dtype!r}")

    @property
    def num_starts(self) -> int:
        """Starts per sample made by :func:`initial_keypoints` (straight + 2 per lateral offset)."""
        return int(self.straight_start) + 2 * len(self.lateral_offsets)

    @property
    def torch_dtype(self) -> torch.dtype:
        return getattr(torch, self.dtype)


@dataclass
class LossOptResult:
    """Per-sample optimum of the imperative loss (base frame of each sample, metres).

    Attributes:
        keypoints: ``[B, K, 3]`` best keypoints.
        trajectory: ``[B, M, 3]`` their spline trajectory (``spline_trajectory(keypoints, step)``).
        loss: ``[B]`` the minimised trajectory part of the loss,
            ``alpha * obstacle + beta * goal + gamma * motion + height_weight * height``.
        terms: :class:`LossTerms` of the trajectory, per sample (``[B]`` each, ``reduction="none"``),
            evaluated with the fear label as the predicted probability (so ``terms.total`` is the full
            loss at its optimum: ``loss`` plus a fear BCE of about ``fear_eps``).
        fear: ``[B]`` fear label (0/1) of the best trajectory: its collision probability.
        start_loss: ``[B, S]`` trajectory part of the loss at each start (column 0: the straight line, when it is a start).
        start_index: ``[B]`` which start the optimum came from.
    """

    keypoints: torch.Tensor
    trajectory: torch.Tensor
    loss: torch.Tensor
    terms: LossTerms
    fear: torch.Tensor
    start_loss: torch.Tensor
    start_index: torch.Tensor


def trajectory_objective(terms: LossTerms, config: ImperativeLossConfig) -> torch.Tensor:
    """The part of the loss that depends on the trajectory: every term but the fear BCE (weighted)."""
    return (
        config.alpha * terms.obstacle
        + config.beta * terms.goal
        + config.gamma * terms.motion
        + config.height_weight * terms.height
    )


def initial_keypoints(goal: torch.Tensor, solver: LossOptConfig | None = None) -> torch.Tensor:
    """Starting keypoints ``[B, S, K, 3]`` (base frame, metres) for goals ``[B, 3]``.

    Start 0: keypoint k (1..K) at ``k / K * goal`` (the evenly spaced straight line: zero goal and
    motion cost; left out when ``solver.straight_start`` is False). Then for every ``d`` in ``solver.lateral_offsets`` one detour to the left and one to
    the right: the straight keypoints shifted perpendicular to the goal direction (in xy) by
    ``d * sin(pi * k / K)`` (0 at the goal, so the last keypoint stays on it). A goal at the origin
    takes +y as its "left".
    """
    solver = solver or LossOptConfig()
    if goal.dim() != 2 or goal.shape[1] != 3:
        raise ConfigError(f"goal must be [B, 3] (base frame, m), got {tuple(goal.shape)}")
    K = solver.num_keypoints
    frac = torch.arange(1, K + 1, dtype=goal.dtype, device=goal.device) / K  # [K]
    straight = frac[None, :, None] * goal[:, None, :]  # [B, K, 3]
    gxy = goal[:, :2]
    norm = gxy.norm(dim=1, keepdim=True)
    left = torch.stack([-gxy[:, 1], gxy[:, 0]], dim=1) / norm.clamp_min(1e-9)
    left = torch.where(norm > 1e-9, left, torch.tensor([0.0, 1.0], dtype=goal.dtype, device=goal.device))
    left3 = torch.cat([left, torch.zeros_like(left[:, :1])], dim=1)  # [B, 3]
    bump = torch.sin(math.pi * frac)  # [K]
    bump[-1] = 0.0  # exactly on the goal
    starts = [straight] if solver.straight_start else []
    for d in solver.lateral_offsets:
        for sign in (1.0, -1.0):
            starts.append(straight + sign * d * bump[None, :, None] * left3[:, None, :])
    if not starts:
        return straight[:, None][:, :0]  # [B, 0, K, 3]: the caller's extra starts only
    return torch.stack(starts, dim=1)


def _spline_matrix(K: int, step: float, dtype: torch.dtype, device) -> torch.Tensor:
    """``[M, K]`` matrix W with ``spline_trajectory(kp) == W @ kp`` (the spline is linear in its knots)."""
    eye = torch.eye(K, dtype=torch.float64, device=device)[None]  # K keypoints in K dimensions
    return spline_trajectory(eye, step)[0].to(dtype)


def _repeat_index(map_index, B: int, S: int, device):
    """``map_index`` for B samples -> for the B * S rows (sample-major)."""
    if map_index is None or isinstance(map_index, int):
        return map_index
    index = torch.as_tensor(map_index, device=device).long().reshape(-1)
    if index.numel() == 1:
        return int(index.item())
    if index.numel() != B:
        raise ConfigError(f"map_index has {index.numel()} entries for a batch of {B}")
    return index.repeat_interleave(S)


def optimise_keypoints(
    goal: torch.Tensor,
    odom: torch.Tensor,
    bank: CostMapBank,
    map_index=None,
    config: ImperativeLossConfig | None = None,
    solver: LossOptConfig | None = None,
    extra_starts: torch.Tensor | None = None,
) -> LossOptResult:
    """Per-sample keypoints minimising the imperative loss (see the module docstring).

    Args:
        goal: ``[B, 3]`` goals, base frame of each sample, metres.
        odom: ``[B, 7]`` ``T_world_base`` ``[x, y, z, qx, qy, qz, qw]`` (world frame, metres).
        bank: the cost maps (world frame); ``map_index`` (``[B]``, an int, or None = map 0) picks each
            sample's map, as in :func:`imperative_loss`.
        config: the loss weights (default :class:`ImperativeLossConfig`, the training loss).
        solver: optimiser settings (default :class:`LossOptConfig`).
        extra_starts: optional further starts, ``[B, K, 3]`` or ``[B, J, K, 3]`` keypoints (base frame,
            metres; e.g. the previous plan moved into the current frame). With ``fix_z`` their z is kept.

    Returns:
        :class:`LossOptResult` (tensors on the bank's device, dtype ``solver.dtype``, no gradient).
    """
    config = config or ImperativeLossConfig()
    solver = solver or LossOptConfig()
    dtype, device = solver.torch_dtype, bank.device
    goal = torch.as_tensor(goal).to(device=device, dtype=dtype)
    odom = torch.as_tensor(odom).to(device=device, dtype=dtype)
    if goal.dim() != 2 or goal.shape[1] != 3:
        raise ConfigError(f"goal must be [B, 3] (base frame, m), got {tuple(goal.shape)}")
    B, K = goal.shape[0], solver.num_keypoints
    if tuple(odom.shape) != (B, 7):
        raise ConfigError(f"odom must be [B, 7] (x, y, z, qx, qy, qz, qw), got {tuple(odom.shape)}")
    if not (torch.isfinite(goal).all() and torch.isfinite(odom).all()):
        raise ConfigError("optimise_keypoints: goal and odom must be finite")

    starts = initial_keypoints(goal, solver)  # [B, S0, K, 3]
    if extra_starts is not None:
        extra = torch.as_tensor(extra_starts).to(device=device, dtype=dtype)
        if extra.dim() == 3:
            extra = extra[:, None]
        if extra.dim() != 4 or tuple(extra.shape[0:1] + extra.shape[2:]) != (B, K, 3):
            raise ConfigError(f"extra_starts must be [B, K, 3] or [B, J, K, 3] with B={B}, K={K}, "
                              f"got {tuple(extra.shape)}")
        if not torch.isfinite(extra).all():
            raise ConfigError("optimise_keypoints: extra_starts must be finite")
        starts = torch.cat([starts, extra], dim=1)
    S = starts.shape[1]
    if S == 0:
        raise ConfigError("optimise_keypoints: no starts (straight_start off, no lateral offsets, no extra starts)")
    R = B * S
    rows_goal = goal.repeat_interleave(S, dim=0)
    rows_T = pose7_to_matrix_torch(odom).repeat_interleave(S, dim=0)  # [R, 4, 4], converted once
    rows_index = _repeat_index(map_index, B, S, device)
    no_fear = torch.zeros(R, dtype=dtype, device=device)
    W = _spline_matrix(K, solver.step, dtype, device)  # [M, K]

    kp0 = starts.reshape(R, K, 3)
    dims = 2 if solver.fix_z else 3
    free = kp0[..., :dims].clone().requires_grad_(True)
    fixed = kp0[..., dims:]

    def objective() -> tuple[torch.Tensor, torch.Tensor]:
        kp = torch.cat([free, fixed], dim=-1) if dims < 3 else free
        traj = torch.matmul(W, kp)  # [R, M, 3]
        terms = imperative_loss(traj, no_fear, rows_goal, rows_T, bank, rows_index, config, reduction="none")
        return kp, trajectory_objective(terms, config)

    best = torch.full((R,), math.inf, dtype=dtype, device=device)
    best_kp = kp0.clone()
    start_loss = None
    # Adam (Kingma & Ba), written out: torch.optim's per-step overhead is a third of an iteration at B = 1.
    beta1, beta2, eps = 0.9, 0.999, 1e-8
    m = torch.zeros_like(free)
    v = torch.zeros_like(free)
    n = solver.iterations
    for it in range(n + 1):
        kp, obj = objective()
        with torch.no_grad():
            if it == 0:
                start_loss = obj.detach().reshape(B, S).clone()
            better = obj < best  # NaN never wins
            best = torch.where(better, obj, best)
            best_kp = torch.where(better[:, None, None], kp, best_kp)
        if it == n:
            break
        (grad,) = torch.autograd.grad(obj.sum(), free)
        with torch.no_grad():
            lr = solver.lr_final + 0.5 * (solver.lr - solver.lr_final) * (1 + math.cos(math.pi * it / n))
            m.mul_(beta1).add_(grad, alpha=1 - beta1)
            v.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
            step = lr / (1 - beta1 ** (it + 1))
            denom = (v / (1 - beta2 ** (it + 1))).sqrt_().add_(eps)
            free.addcdiv_(m, denom, value=-step)

    with torch.no_grad():
        start_index = best.reshape(B, S).argmin(dim=1)
        keypoints = best_kp.reshape(B, S, K, 3)[torch.arange(B, device=device), start_index]
        trajectory = spline_trajectory(keypoints, solver.step)
        probe = imperative_loss(trajectory, torch.zeros(B, dtype=dtype, device=device), goal, odom, bank,
                                map_index, config, reduction="none")
        fear = probe.fear_labels
        terms = imperative_loss(trajectory, fear, goal, odom, bank, map_index, config, reduction="none")
        loss = trajectory_objective(terms, config)
    return LossOptResult(keypoints, trajectory, loss, terms, fear, start_loss, start_index)
