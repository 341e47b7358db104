import math

import numpy as np
import pytest
import torch

from dearllava.costmap import CostMapBank, CostMapConfig, costmap_from_occupancy
from dearllava.errors import ConfigError
from dearllava.geometry.frames import (
    matrix_to_pose7,
    pose7_to_matrix_torch,
    se2_to_matrix,
    transform_points,
    transform_points_torch,
)
from dearllava.geometry.spline import spline_trajectory, straight_reference
from dearllava.losses import (
    ImperativeLossConfig,
    LossOptConfig,
    imperative_loss,
    initial_keypoints,
    optimise_keypoints,
)

RES = 0.1
T_ROBOT = se2_to_matrix(1.0, -2.0, math.radians(60))  # robot in the world: frames must be respected


@pytest.fixture(autouse=True)
def one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _map(occupied_fn, origin=(-8.0, -8.0), size=16.0):
    """Cost map whose occupancy is ``occupied_fn(points in the robot's base frame [n, n, 3])``."""
    n = int(size / RES)
    ii, jj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    world = np.stack([origin[0] + (ii + 0.5) * RES, origin[1] + (jj + 0.5) * RES, np.zeros((n, n))], -1)
    base = transform_points(np.linalg.inv(T_ROBOT), world.reshape(-1, 3)).reshape(n, n, 3)
    return costmap_from_occupancy(occupied_fn(base), origin, RES, CostMapConfig(resolution=RES))


def _wall(x=3.0, half_length=0.5, thickness=0.2):
    """A wall across the straight line to a goal 6 m ahead (base frame), ``2 * half_length`` wide."""
    return _map(lambda p: (np.abs(p[..., 0] - x) < thickness / 2) & (np.abs(p[..., 1]) < half_length))


def _odom(batch=1):
    return torch.tensor(matrix_to_pose7(T_ROBOT), dtype=torch.float32)[None].repeat(batch, 1)


def _max_cost(bank, traj, odom, index=0):
    return bank.cost(transform_points_torch(pose7_to_matrix_torch(odom), traj), index).max(dim=1).values


def test_optimum_goes_round_a_wall_the_straight_line_crosses():
    bank = CostMapBank([_wall()])
    goal, odom = torch.tensor([[6.0, 0.0, 0.0]]), _odom()
    straight = straight_reference(goal, 51)
    s = imperative_loss(straight, torch.zeros(1), goal, odom, bank, 0, reduction="none")
    cfg = ImperativeLossConfig()
    straight_loss = cfg.alpha * s.obstacle + cfg.beta * s.goal + cfg.gamma * s.motion
    assert s.obstacle.item() > 5.0 and _max_cost(bank, straight, odom).item() > 1.0  # through the wall

    r = optimise_keypoints(goal, odom, bank, 0)
    assert r.keypoints.shape == (1, 5, 3) and r.trajectory.shape == (1, 51, 3)
    assert r.start_loss[0, 0].item() == pytest.approx(straight_loss.item(), rel=1e-4)
    assert r.terms.obstacle.item() < 0.3  # ~0: clear of the wall's inflated cost
    assert _max_cost(bank, r.trajectory, odom).item() < 0.1
    assert r.loss.item() < 0.3 * straight_loss.item()
    assert r.trajectory[0, :, 1].abs().max().item() > 1.0  # it went round, not through
    assert r.terms.goal.item() < 0.01  # and still ends at the goal
    assert r.fear.tolist() == [0.0] and r.terms.fear_labels.tolist() == [0.0]
    assert r.start_index.item() != 0
    # the reported trajectory is the spline of the reported keypoints, with z kept on the floor
    assert torch.allclose(r.trajectory, spline_trajectory(r.keypoints))
    assert r.keypoints[..., 2].abs().max().item() == 0.0
    # loss = trajectory part of the total; the total adds only the (clamped) fear BCE at mu = label
    assert r.terms.total.item() == pytest.approx(r.loss.item(), abs=1e-4)


def test_optimum_never_worse_than_straight_line_on_a_mixed_batch():
    rng = np.random.default_rng(0)
    maps = [_wall(), _wall(x=1.5, half_length=1.5)]
    for _ in range(2):
        centres = rng.uniform([0.5, -3.0], [6.0, 3.0], size=(4, 2))
        maps.append(_map(lambda p, c=centres: ((p[..., None, :2] - c) ** 2).sum(-1).min(-1) < 0.5**2))
    bank = CostMapBank(maps)
    B = 12
    goal = torch.tensor(np.column_stack([rng.uniform(0.5, 8.0, B), rng.uniform(-3, 3, B), np.zeros(B)]),
                        dtype=torch.float32)
    index = torch.tensor(rng.integers(0, len(maps), B))
    odom = _odom(B)
    r = optimise_keypoints(goal, odom, bank, index, solver=LossOptConfig(iterations=30))
    straight = spline_trajectory(initial_keypoints(goal)[:, 0])
    s = imperative_loss(straight, torch.zeros(B), goal, odom, bank, index, reduction="none")
    cfg = ImperativeLossConfig()
    straight_loss = cfg.alpha * s.obstacle + cfg.beta * s.goal + cfg.gamma * s.motion
    assert r.loss.shape == (B,) and r.fear.shape == (B,) and r.start_loss.shape == (B, 5)
    assert (r.loss <= straight_loss + 1e-4 * (1 + straight_loss)).all()
    assert (r.loss <= r.start_loss.min(dim=1).values + 1e-4 * (1 + r.start_loss.min(dim=1).values)).all()
    assert (r.loss < 0.9 * straight_loss).sum() >= 3  # some samples needed to avoid something
    # per-sample results equal solving each sample alone (rows are independent)
    one = optimise_keypoints(goal[3:4], odom[3:4], bank, index[3:4], solver=LossOptConfig(iterations=30))
    assert one.loss.item() == pytest.approx(r.loss[3].item(), rel=1e-3, abs=1e-4)


def test_initial_keypoints_straight_and_detours():
    goal = torch.tensor([[4.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    kp = initial_keypoints(goal, LossOptConfig(lateral_offsets=(1.0, 2.0)))
    assert kp.shape == (2, 5, 5, 3)
    assert torch.allclose(kp[0, 0, :, 0], torch.tensor([0.8, 1.6, 2.4, 3.2, 4.0]))
    assert torch.allclose(spline_trajectory(kp[:1, 0]), straight_reference(goal[:1], 51), atol=1e-6)
    assert torch.allclose(kp[:, :, -1], goal[:, None].expand(2, 5, 3))  # every start ends on the goal
    peak = kp[0, 1:, 2, 1]  # lateral offsets at keypoint 3 (sin(0.6 pi) of the peak)
    assert torch.allclose(peak, torch.tensor([1.0, -1.0, 2.0, -2.0]) * math.sin(0.6 * math.pi))
    assert kp[1, 1, 2, 1].item() > 0  # goal at the origin: detours still spread along y
    assert initial_keypoints(goal, LossOptConfig(lateral_offsets=())).shape == (2, 1, 5, 3)


def test_warm_start_and_options():
    bank = CostMapBank([_wall()])
    goal, odom = torch.tensor([[6.0, 0.0, 0.0]]), _odom()
    first = optimise_keypoints(goal, odom, bank, 0)
    # the previous optimum as an extra start: zero iterations keep the best start, i.e. it
    warm = optimise_keypoints(goal, odom, bank, 0, solver=LossOptConfig(iterations=0),
                              extra_starts=first.keypoints)
    assert warm.start_loss.shape == (1, 6) and warm.start_index.item() == 5
    assert warm.loss.item() == pytest.approx(first.loss.item(), rel=1e-5)
    free_z = optimise_keypoints(goal, odom, bank, 0, solver=LossOptConfig(iterations=5, fix_z=False))
    assert free_z.keypoints.shape == (1, 5, 3)
    f64 = optimise_keypoints(goal, odom, bank, 0, solver=LossOptConfig(iterations=5, dtype="float64"))
    assert f64.keypoints.dtype == torch.float64
    # without the straight start: only the given plan is optimised (its own start, column 0)
    own = optimise_keypoints(goal, odom, bank, 0, solver=LossOptConfig(iterations=20, lateral_offsets=(),
                                                                      straight_start=False),
                             extra_starts=first.keypoints + torch.tensor([0.0, 0.3, 0.0]))
    assert own.start_loss.shape == (1, 1) and own.loss.item() <= own.start_loss[0, 0].item()
    assert LossOptConfig(straight_start=False).num_starts == 4
    with pytest.raises(ConfigError, match="no starts"):
        optimise_keypoints(goal, odom, bank, 0, solver=LossOptConfig(lateral_offsets=(), straight_start=False))
    with pytest.raises(ConfigError, match="extra_starts"):
        optimise_keypoints(goal, odom, bank, 0, extra_starts=torch.zeros(1, 4, 3))
    with pytest.raises(ConfigError, match="goal"):
        optimise_keypoints(torch.zeros(1, 2), odom, bank, 0)
    with pytest.raises(ConfigError, match="odom"):
        optimise_keypoints(goal, torch.zeros(2, 7), bank, 0)
    with pytest.raises(ConfigError, match="map_index"):
        optimise_keypoints(goal.repeat(2, 1), odom.repeat(2, 1), bank, [0, 0, 0])


@pytest.mark.parametrize("kwargs", [{"iterations": -1}, {"lr": 0.0}, {"step": float("nan")},
                                    {"lateral_offsets": (-1.0,)}, {"num_keypoints": 0}, {"dtype": "half"}])
def test_bad_solver_config(kwargs):
    with pytest.raises(ConfigError):
        LossOptConfig(**kwargs)
