import numpy as np
import pytest
import torch

from dearllava.costmap import CostMap, CostMapBank, CostMapConfig, costmap_from_occupancy
from dearllava.errors import ConfigError


def _random_map(nx, ny, res, origin, seed):
    rng = np.random.default_rng(seed)
    return CostMap(
        rng.uniform(0, 3, (nx, ny)).astype(np.float32),
        res,
        origin,
        esdf=rng.normal(size=(nx, ny)).astype(np.float32),
        ground=rng.normal(size=(nx, ny)),
    )


@pytest.mark.parametrize("mode", ["bilinear", "bicubic", "nearest"])
def test_lookup_at_cell_centres_returns_cell_values(mode):
    cm = _random_map(13, 7, 0.2, (-1.0, 3.0), 0)
    bank = CostMapBank([cm])
    ij = np.array([[0, 0], [12, 6], [5, 3], [7, 1], [3, 5]])
    xy = torch.tensor(cm.index_to_world(ij), dtype=torch.float64)[None]
    for layer in ("cost", "esdf", "ground"):
        got = bank.sample(layer, xy, torch.tensor([0]), mode=mode)[0].numpy()
        np.testing.assert_allclose(got, getattr(cm, layer)[ij[:, 0], ij[:, 1]], atol=1e-5)


def test_x_index_runs_along_world_x():
    cost = np.zeros((4, 3), dtype=np.float32)
    cost[3, 0] = 1.0  # large x, small y
    bank = CostMapBank(CostMap(cost, 1.0, (0.0, 0.0)))
    v = bank.cost(torch.tensor([[[3.5, 0.5], [0.5, 2.5]]]), mode="bilinear")
    assert v[0].tolist() == [1.0, 0.0]


def test_outside_map_takes_border_value():
    cost = np.arange(12, dtype=np.float32).reshape(4, 3)
    bank = CostMapBank(CostMap(cost, 0.5, (0.0, 0.0)))
    pts = torch.tensor([[[-10.0, 0.25], [100.0, 1.25], [0.25, -7.0]]])
    np.testing.assert_allclose(
        bank.cost(pts, mode="bilinear")[0].numpy(), [cost[0, 0], cost[3, 2], cost[0, 0]]
    )


def test_per_sample_maps_of_different_shapes_in_one_batch():
    a = _random_map(20, 10, 0.1, (0.0, 0.0), 1)
    b = _random_map(7, 31, 0.25, (-2.0, -4.0), 2)
    bank = CostMapBank([a, b])
    rng = np.random.default_rng(3)
    pts = torch.tensor(rng.uniform(-1, 2, (4, 9, 3)), requires_grad=True)
    index = torch.tensor([1, 0, 1, 0])
    mixed = bank.cost(pts, index, mode="bicubic")
    single_a = CostMapBank([a]).cost(pts[[1, 3]].detach(), 0, mode="bicubic")
    single_b = CostMapBank([b]).cost(pts[[0, 2]].detach(), 0, mode="bicubic")
    torch.testing.assert_close(mixed[[1, 3]].detach(), single_a)
    torch.testing.assert_close(mixed[[0, 2]].detach(), single_b)
    mixed.sum().backward()
    assert torch.isfinite(pts.grad).all() and pts.grad[..., :2].abs().sum() > 0
    assert (pts.grad[..., 2] == 0).all()  # z is ignored


def test_cost_gradient_points_away_from_obstacle():
    cfg = CostMapConfig(resolution=0.05, robot_radius=0.3, safety_margin=0.6, smoothing_sigma=0.1)
    n = 160
    ii, jj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    centre = np.array([4.0, 4.0])  # disc of radius 0.5 m around (4, 4); cell centres at (i + .5) * 0.05
    occ = ((ii + 0.5) * 0.05 - centre[0]) ** 2 + ((jj + 0.5) * 0.05 - centre[1]) ** 2 < 0.5**2
    bank = CostMapBank(costmap_from_occupancy(occ, (0.0, 0.0), 0.05, cfg))
    angles = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    for mode in ("bilinear", "bicubic"):
        for r in (0.65, 0.9, 1.1, 0.3):  # outside (within the margin) and inside the obstacle
            dirs = np.stack([np.cos(angles), np.sin(angles)], 1)
            p = torch.tensor((centre + r * dirs)[None], requires_grad=True)
            bank.cost(p, 0, mode=mode).sum().backward()
            descent = -p.grad[0].numpy()
            cos = (descent * dirs).sum(1) / np.linalg.norm(descent, axis=1)
            assert (cos > 0.95).all(), (mode, r, cos)


def test_bad_map_index_is_an_error():
    bank = CostMapBank([_random_map(3, 3, 1.0, (0, 0), 0)])
    with pytest.raises(ConfigError):
        bank.cost(torch.zeros(2, 4, 2), torch.tensor([0, 1]))
    with pytest.raises(ConfigError):
        bank.cost(torch.zeros(2, 4, 2), torch.tensor([0, 0, 0]))
