import math

import numpy as np
import pytest
import torch

from dearllava.costmap import CostMap, CostMapBank, CostMapConfig, costmap_from_occupancy
from dearllava.errors import ConfigError
from dearllava.geometry.frames import matrix_to_pose7, se2_to_matrix, transform_points
from dearllava.geometry.spline import spline_trajectory, straight_reference
from dearllava.losses import ImperativeLossConfig, imperative_loss

RES = 0.05
CFG = CostMapConfig(resolution=RES, robot_radius=0.3, safety_margin=0.5, smoothing_sigma=0.1)


def _disc_map(centres, radius, origin=(-2.0, -6.0), size=(12.0, 12.0)):
    nx, ny = int(size[0] / RES), int(size[1] / RES)
    ii, jj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    x, y = origin[0] + (ii + 0.5) * RES, origin[1] + (jj + 0.5) * RES
    occ = np.zeros((nx, ny), dtype=bool)
    for cx, cy in centres:
        occ |= (x - cx) ** 2 + (y - cy) ** 2 < radius**2
    return costmap_from_occupancy(occ, origin, RES, CFG)


def test_terms_on_a_free_straight_path_are_zero():
    bank = CostMapBank([_disc_map([(20.0, 20.0)], 0.1)])  # no obstacle nearby
    goal = torch.tensor([[5.0, 0.0, 0.0]])
    traj = straight_reference(goal, 51)
    terms = imperative_loss(
        traj, torch.tensor([0.5]), goal, torch.tensor([[0, 0, 0, 0, 0, 0, 1.0]]), bank, [0]
    )
    assert terms.obstacle.item() == pytest.approx(0.0, abs=1e-6)
    assert terms.goal.item() == pytest.approx(0.0, abs=1e-6)
    assert terms.motion.item() == pytest.approx(0.0, abs=1e-5)
    assert terms.fear.item() == pytest.approx(math.log(2.0), abs=1e-6)  # BCE(0.5, 0)
    assert terms.fear_labels.tolist() == [0.0]
    assert terms.total.item() == pytest.approx(math.log(2.0), abs=1e-4)


def test_goal_and_motion_values():
    bank = CostMapBank([_disc_map([(20.0, 20.0)], 0.1)])
    goal = torch.tensor([[4.0, 0.0, 0.0]])
    traj = straight_reference(torch.tensor([[2.0, 0.0, 0.0]]), 11)  # half as long, 11 points
    terms = imperative_loss(traj, torch.tensor([0.1]), goal, torch.tensor([[0, 0, 0, 0, 0, 0, 1.0]]), bank, 0)
    assert terms.goal.item() == pytest.approx(math.log(3.0), rel=1e-6)
    assert terms.motion.item() == pytest.approx(10 * (0.4 - 0.2), rel=1e-5)
    cfg = ImperativeLossConfig()
    expected = (
        cfg.alpha * terms.obstacle
        + cfg.beta * terms.goal
        + cfg.gamma * terms.motion
        + cfg.fear_weight * terms.fear
    )
    assert terms.total.item() == pytest.approx(expected.item(), rel=1e-6)


def test_fear_labels_only_look_ahead_and_use_per_sample_maps():
    near = _disc_map([(1.5, 0.0)], 0.4)  # obstacle 1.5 m ahead
    far = _disc_map([(3.5, 0.0)], 0.4)  # obstacle 3.5 m ahead: beyond fear_ahead_dist
    empty = CostMap(np.zeros((10, 10), np.float32), 1.0, (-5.0, -5.0))  # different shape, all free
    bank = CostMapBank([near, far, empty])
    goal = torch.tensor([[5.0, 0.0, 0.0]]).repeat(3, 1)
    traj = straight_reference(goal, 51)
    odom = torch.tensor([[0, 0, 0, 0, 0, 0, 1.0]]).repeat(3, 1)
    terms = imperative_loss(traj, torch.tensor([0.9, 0.9, 0.9]), goal, odom, bank, torch.tensor([0, 1, 2]))
    assert terms.fear_labels.tolist() == [1.0, 0.0, 0.0]
    expected_bce = (-math.log(0.9) - 2 * math.log(0.1)) / 3
    assert terms.fear.item() == pytest.approx(expected_bce, rel=1e-5)
    # the far obstacle still costs something, the empty map nothing
    per_sample = [
        imperative_loss(
            traj[i : i + 1], torch.tensor([0.9]), goal[i : i + 1], odom[i : i + 1], bank, [i]
        ).obstacle
        for i in range(3)
    ]
    assert per_sample[0] > 1.0 and per_sample[1] > 1.0 and per_sample[2].item() == 0.0
    assert terms.obstacle.item() == pytest.approx(sum(p.item() for p in per_sample) / 3, rel=1e-5)


def test_odometry_moves_trajectory_into_world_frame():
    # Obstacle at world (2, 3); robot at world (2, 1) facing +y: the obstacle is 2 m straight ahead.
    bank = CostMapBank([_disc_map([(2.0, 3.0)], 0.4)])
    odom = torch.tensor(matrix_to_pose7(se2_to_matrix(2.0, 1.0, math.pi / 2)))[None]
    goal = torch.tensor([[4.0, 0.0, 0.0]])
    ahead = imperative_loss(straight_reference(goal, 41), torch.tensor([0.5]), goal, odom, bank, 0)
    side_goal = torch.tensor([[0.0, 4.0, 0.0]])  # base +y is world -x: away from the obstacle
    side = imperative_loss(straight_reference(side_goal, 41), torch.tensor([0.5]), side_goal, odom, bank, 0)
    assert ahead.obstacle.item() > 5.0 and side.obstacle.item() == pytest.approx(0.0, abs=1e-6)


def test_no_nan_for_degenerate_inputs():
    bank = CostMapBank([_disc_map([(0.0, 0.0)], 0.5)])
    traj = torch.zeros(2, 51, 3, requires_grad=True)  # all points at the origin, inside the obstacle
    goal = torch.zeros(2, 3)
    fear = torch.tensor([0.0, 1.0], requires_grad=True)
    odom = torch.tensor([[0, 0, 0, 0, 0, 0, 1.0], [100.0, -50.0, 0, 0, 0, 0, 0]])  # zero quaternion, off map
    terms = imperative_loss(traj, fear, goal, odom, bank, 0, ImperativeLossConfig(height_weight=1.0))
    for name, value in terms.as_dict().items():
        assert math.isfinite(value), name
    terms.total.backward()
    assert torch.isfinite(traj.grad).all() and torch.isfinite(fear.grad).all()


def test_height_term_measures_distance_to_ground():
    cm = _disc_map([(20.0, 20.0)], 0.1)
    cm.ground[:] = 0.2
    bank = CostMapBank([cm])
    goal = torch.tensor([[3.0, 0.0, 0.0]])
    traj = straight_reference(goal, 31)
    terms = imperative_loss(
        traj,
        torch.tensor([0.5]),
        goal,
        torch.tensor([[0, 0, 0, 0, 0, 0, 1.0]]),
        bank,
        0,
        ImperativeLossConfig(height_weight=1.0),
    )
    assert terms.height.item() == pytest.approx(31 * 0.2, rel=1e-4)


def test_direct_trajectory_optimisation_leaves_obstacle_and_reaches_goal():
    # Robot at world (1, 2) with yaw 30 deg; obstacle disc 2.5 m ahead and slightly to the left, goal 6 m ahead.
    T_wb = se2_to_matrix(1.0, 2.0, math.radians(30))
    obstacle_world = transform_points(T_wb, [2.5, 0.1, 0.0])[:2]
    bank = CostMapBank([_disc_map([tuple(obstacle_world)], 0.6)])
    odom = torch.tensor(matrix_to_pose7(T_wb), dtype=torch.float32)[None]
    goal = torch.tensor([[6.0, 0.0, 0.0]])
    # initial keypoints on the straight line, short of the goal: through the obstacle
    kp = (
        torch.stack([torch.tensor([0.8 * (k + 1), 0.0, 0.0]) for k in range(5)])[None]
        .clone()
        .requires_grad_(True)
    )
    opt = torch.optim.Adam([kp], lr=0.05)
    fear = torch.tensor([0.5])

    def evaluate():
        traj = spline_trajectory(kp)
        return traj, imperative_loss(traj, fear, goal, odom, bank, 0)

    traj0, start = evaluate()
    start_max_cost = bank.cost(transform_points_torch_np(T_wb, traj0), 0).max().item()
    for _ in range(150):
        opt.zero_grad()
        _, terms = evaluate()
        terms.total.backward()
        opt.step()
    traj1, end = evaluate()
    end_max_cost = bank.cost(transform_points_torch_np(T_wb, traj1), 0).max().item()
    goal_dist0 = (goal - traj0[:, -1]).norm().item()
    goal_dist1 = (goal - traj1[:, -1]).norm().item()
    assert (
        start.obstacle.item() > 10.0 and start_max_cost > 1.0 and goal_dist0 == pytest.approx(2.0, abs=1e-5)
    )
    assert end.obstacle.item() < 0.2 * start.obstacle.item()
    assert end_max_cost < 0.5  # no point touches the obstacle any more
    assert goal_dist1 < 0.3
    assert end.total.item() < 0.3 * start.total.item()


def transform_points_torch_np(T, traj):
    T = torch.tensor(T, dtype=traj.dtype)
    return (traj @ T[:3, :3].T + T[:3, 3]).detach()


def test_reduction_none_gives_per_sample_terms_whose_mean_is_the_batch_loss():
    bank = CostMapBank([_disc_map([(1.5, 0.0)], 0.4), _disc_map([(3.0, 1.0)], 0.6)])
    gen = torch.Generator().manual_seed(0)
    B = 5
    goal = torch.cat([torch.rand(B, 2, generator=gen) * 5, torch.zeros(B, 1)], dim=1)
    traj = straight_reference(goal, 51) + 0.2 * torch.randn(B, 51, 3, generator=gen)
    traj[:, 0] = 0.0
    fear = torch.rand(B, generator=gen)
    odom = torch.tensor([[0, 0, 0, 0, 0, 0, 1.0], [0.5, -0.2, 0, 0, 0, 0.2, 0.98]]).repeat(3, 1)[:B]
    index = torch.tensor([0, 1, 0, 1, 1])
    cfg = ImperativeLossConfig(height_weight=0.5)
    mean = imperative_loss(traj, fear, goal, odom, bank, index, cfg)
    none = imperative_loss(traj, fear, goal, odom, bank, index, cfg, reduction="none")
    for name in ("total", "obstacle", "goal", "motion", "fear", "height"):
        per_sample, batch = getattr(none, name), getattr(mean, name)
        assert per_sample.shape == (B,) and batch.shape == (), name
        assert per_sample.mean().item() == pytest.approx(batch.item(), rel=1e-6, abs=1e-7), name
    assert torch.equal(none.fear_labels, mean.fear_labels)
    assert none.obstacle.max().item() > 0.1 and none.motion.min().item() > 0.1  # real values, not zeros
    # one sample alone gives its own row
    alone = imperative_loss(traj[2:3], fear[2:3], goal[2:3], odom[2:3], bank, index[2:3], cfg)
    assert alone.total.item() == pytest.approx(none.total[2].item(), rel=1e-6)
    # without the height term, reduction "none" still gives a [B] height of zeros
    assert imperative_loss(traj, fear, goal, odom, bank, index, reduction="none").height.shape == (B,)
    # odometry as 4x4 matrices gives the same losses as the 7-vectors
    from dearllava.geometry.frames import pose7_to_matrix_torch

    as_matrix = imperative_loss(traj, fear, goal, pose7_to_matrix_torch(odom), bank, index, cfg)
    assert as_matrix.total.item() == pytest.approx(mean.total.item(), rel=1e-6)
    with pytest.raises(ConfigError, match="reduction"):
        imperative_loss(traj, fear, goal, odom, bank, index, cfg, reduction="sum")
    # LossTerms.mean() of the per-sample terms is the "mean" result
    for name in ("total", "obstacle", "fear"):
        assert getattr(none.mean(), name).item() == pytest.approx(getattr(mean, name).item(), rel=1e-6)


def test_worst_mean_is_the_mean_of_the_largest_fraction():
    from dearllava.losses.imperative import worst_mean

    x = torch.tensor([0.0, 5.0, 1.0, 3.0, 0.5, 0.0, 0.0, 2.0], requires_grad=True)
    assert worst_mean(x, 0.25).item() == pytest.approx(4.0)  # ceil(0.25 * 8) = 2: (5 + 3) / 2
    assert worst_mean(x, 0.01).item() == pytest.approx(5.0)  # at least one sample
    assert worst_mean(x, 1.0).item() == pytest.approx(x.mean().item())
    worst_mean(x, 0.25).backward()
    assert x.grad.tolist() == [0.0, 0.5, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0]  # only the worst samples move
    with pytest.raises(ConfigError, match="fraction"):
        worst_mean(x, 0.0)
