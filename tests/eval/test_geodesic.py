import math

import numpy as np
import pytest

from dearllava.errors import UnreachableGoalError
from dearllava.eval.geodesic import geodesic_field, shortest_path_length

RES = 0.05


def open_grid(n=300):
    free = np.ones((n, n), dtype=bool)
    free[0, :] = free[-1, :] = free[:, 0] = free[:, -1] = False
    return free


def test_open_space_within_2_percent_of_straight_distance():
    free = open_grid()  # 15 x 15 m
    goal = np.array([2.013, 3.371])
    field = geodesic_field(free, (0.0, 0.0), RES, goal)
    rng = np.random.default_rng(0)
    starts = rng.uniform(0.5, 14.5, size=(100, 2))
    starts = starts[np.linalg.norm(starts - goal, axis=1) > 1.0]
    ratio = np.array([field.distance_at(s) / np.linalg.norm(s - goal) for s in starts])
    assert np.abs(ratio - 1).max() < 0.02
    # 8-connected grid paths would be up to 8 % longer at 22.5 deg; check that direction explicitly
    s = goal + 10.0 * np.array([math.cos(math.radians(22.5)), math.sin(math.radians(22.5))])
    assert field.distance_at(s) == pytest.approx(10.0, rel=0.01)


def test_detour_around_wall_matches_analytic_length():
    free = open_grid(240)  # 12 x 12 m
    # wall from x = 0 to x = 7 at y in [5.95, 6.05] (2 cells thick)
    free[: int(7.0 / RES), int(5.95 / RES) : int(6.05 / RES) + 1] = False
    start, goal = np.array([3.0, 9.0]), np.array([3.0, 3.0])
    tip_top, tip_bottom = np.array([7.0, 6.1]), np.array([7.0, 5.95])
    analytic = np.linalg.norm(start - tip_top) + 0.15 + np.linalg.norm(tip_bottom - goal)
    d = shortest_path_length(free, (0.0, 0.0), RES, start, goal)
    assert d == pytest.approx(analytic, rel=0.03)
    assert d > np.linalg.norm(start - goal) + 3.0  # really goes around
    path = geodesic_field(free, (0.0, 0.0), RES, goal).path_from(start)
    length = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
    assert length == pytest.approx(d, rel=0.02)
    assert np.all(path[:, 0] < 7.2 + 0.3)
    assert np.linalg.norm(path[-1] - goal) < 1e-9


def test_unreachable_goal_raises():
    free = open_grid(200)
    free[:, 100] = False  # full wall
    with pytest.raises(UnreachableGoalError, match="unreachable"):
        shortest_path_length(free, (0.0, 0.0), RES, (2.0, 2.0), (2.0, 8.0))
    with pytest.raises(UnreachableGoalError, match="inside"):
        shortest_path_length(free, (0.0, 0.0), RES, (2.0, 2.0), (2.0, 100 * RES + 0.01))


def test_eval_world_crop_matches_full_field(small_env):
    start, goal = (1.5, 4.0), (10.5, 4.0)
    full = small_env.field(goal, 0.3).distance_at(start)
    fast = small_env.field_covering(start, goal, 0.3).distance_at(start)
    assert fast == pytest.approx(full, abs=1e-9)
    # around the 3 m block (half length 1.5 + radius 0.3): longer than the straight 9 m
    assert 9.0 < full < 9.0 + 2 * (math.hypot(4.5, 1.8) - 4.5) + 0.2
