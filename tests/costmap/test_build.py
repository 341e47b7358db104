import numpy as np
import pytest

from dearllava.costmap import CostMapConfig, costmap_from_occupancy, costmap_from_point_clouds, signed_esdf
from dearllava.costmap.build import cost_from_clearance, split_terrain


def _brute_force_esdf(occ, res):
    ij = np.argwhere(np.ones_like(occ))
    occ_c, free_c = np.argwhere(occ), np.argwhere(~occ)
    out = np.zeros(occ.shape)
    for i, j in ij:
        targets = free_c if occ[i, j] else occ_c
        d = np.sqrt(((targets - [i, j]) ** 2).sum(1)).min() * res
        out[i, j] = -(d - res / 2) if occ[i, j] else d - res / 2
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_esdf_matches_brute_force_both_signs(seed):
    rng = np.random.default_rng(seed)
    occ = np.zeros((17, 23), dtype=bool)
    for _ in range(4):
        x, y = rng.integers(0, 15), rng.integers(0, 20)
        occ[x : x + rng.integers(2, 6), y : y + rng.integers(2, 6)] = True
    esdf = signed_esdf(occ, 0.1)
    ref = _brute_force_esdf(occ, 0.1)
    np.testing.assert_allclose(esdf, ref, atol=1e-6)
    assert (esdf[occ] < 0).all() and (esdf[~occ] > 0).all()
    assert esdf.min() < -0.09  # some cells are deep inside


def test_esdf_axis_distance_to_wall_is_exact():
    occ = np.zeros((40, 5), dtype=bool)
    occ[20:, :] = True  # wall surface at x index 20 (cell edge)
    esdf = signed_esdf(occ, 0.05)
    # centre of cell i is at (i + 0.5) * 0.05; surface at 20 * 0.05 = 1.0
    np.testing.assert_allclose(esdf[:, 2], 1.0 - (np.arange(40) + 0.5) * 0.05, atol=1e-6)


def test_cost_shape_zero_beyond_margin_half_at_contact():
    c = np.array([2.0, 0.5, 0.25, 0.0, -0.25, -1.0])
    cost = cost_from_clearance(c, 0.5)
    np.testing.assert_allclose(cost, [0.0, 0.0, 0.125, 0.5, 1.0, 2.5], atol=1e-6)


def test_costmap_from_occupancy_cost_levels():
    cfg = CostMapConfig(resolution=0.05, robot_radius=0.3, safety_margin=0.5, smoothing_sigma=0.0)
    occ = np.zeros((200, 200), dtype=bool)
    occ[90:110, 90:110] = True  # 1 m box, world [4.5, 5.5]^2 with origin (0, 0)
    cm = costmap_from_occupancy(occ, (0.0, 0.0), 0.05, cfg)
    assert cm.shape == (200, 200) and cm.ground is not None and (cm.ground == 0).all()
    assert cm.value_at([5.0, 5.0]) > 1.0  # inside
    assert cm.value_at([1.0, 1.0]) == 0.0  # far away
    # ~0.3 m from the surface (x = 4.5): clearance ~0, cost ~0.5
    assert cm.value_at([4.5 - 0.3 - 0.025, 5.0]) == pytest.approx(0.5, abs=0.06)
    # beyond robot_radius + margin the cost is exactly zero
    assert cm.value_at([4.5 - 0.85, 5.0]) == 0.0
    assert cm.value_at([4.5 - 0.75, 5.0]) > 0.0


def test_costmap_from_point_clouds_band_and_ground():
    rng = np.random.default_rng(0)
    floor_xy = rng.uniform(-3, 3, size=(20000, 2))
    floor = np.column_stack([floor_xy, np.full(len(floor_xy), 0.1)])  # floor at z = 0.1
    pillar = np.column_stack(
        [rng.uniform(0.8, 1.2, 2000), rng.uniform(-0.2, 0.2, 2000), rng.uniform(0.1, 1.0, 2000)]
    )
    overhang = np.column_stack([rng.uniform(-2, -1.6, 500), rng.uniform(-2, -1.6, 500), np.full(500, 2.5)])
    obstacles, free = split_terrain(np.concatenate([floor, pillar, overhang]), CostMapConfig(ground_z=0.1))
    assert len(obstacles) < 2000 and len(free) > 19000  # overhang and low pillar points are not obstacles
    cfg = CostMapConfig(resolution=0.1, robot_radius=0.2, clear_dist=0.5)
    cm = costmap_from_point_clouds(obstacles, free, cfg)
    assert cm.shape[0] % 10 == 0 and cm.shape[1] % 10 == 0
    x0, x1, y0, y1 = cm.extent
    assert x0 <= free[:, 0].min() - 0.5 + 1e-9 and x1 >= free[:, 0].max() + 0.5 - 1e-9
    assert y0 <= free[:, 1].min() - 0.5 + 1e-9 and y1 >= free[:, 1].max() + 0.5 - 1e-9
    assert cm.value_at([1.0, 0.0], "esdf") < 0  # pillar occupied
    assert cm.value_at([-1.8, -1.8], "esdf") > 0.5  # overhang ignored
    assert cm.value_at([-1.0, 1.0]) == 0.0
    np.testing.assert_allclose(cm.value_at([0.0, 2.0], "ground"), 0.1, atol=1e-6)
    # beyond the observed floor is unknown -> occupied
    assert cm.value_at([x0 + 0.05, y0 + 0.05], "esdf") < 0
