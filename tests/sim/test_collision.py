import math

import numpy as np
import pytest

from dearllava.sim.collision import CollisionChecker, clearance_map
from dearllava.sim.robot import DiscFootprint, HunterSEConfig, RectangleFootprint, RobotState
from dearllava.sim.world import OccupancyGrid, boxes_world

RES = 0.05


def box_grid(x0, x1, y0, y1, size=(10.0, 10.0)):
    """10 x 10 m grid at 5 cm with one occupied box [x0, x1] x [y0, y1] (metres, cell-aligned)."""
    occ = np.zeros((int(size[0] / RES), int(size[1] / RES)), dtype=bool)
    occ[round(x0 / RES) : round(x1 / RES), round(y0 / RES) : round(y1 / RES)] = True
    return OccupancyGrid(occ, np.zeros(2), RES)


def test_clearance_is_distance_to_box_edge():
    grid = box_grid(5.0, 6.0, 5.0, 6.0)
    c = clearance_map(grid)
    i, j = int(3.025 / RES), int(5.525 / RES)  # cell centre (3.025, 5.525): 1.975 m left of the box
    assert c[i, j] == pytest.approx(1.975, abs=1e-6)
    assert c[int(5.5 / RES), int(5.5 / RES)] == 0.0


def test_rectangle_corner_touching_box_collides_although_centre_is_free():
    grid = box_grid(5.0, 6.0, 5.0, 6.0)
    checker = CollisionChecker(grid)
    rect = HunterSEConfig().footprint  # 0.82 long, 0.87 wide
    yaw = math.atan2(0.435, 0.41)  # the front-right corner (0.41, -0.435) then points along world +x
    half_diag = math.hypot(0.41, 0.435)
    state_hit = RobotState(5.0 - half_diag + 0.03, 5.5, yaw)  # corner 3 cm inside the box
    state_free = RobotState(5.0 - half_diag - 0.03, 5.5, yaw)  # corner 3 cm short of the box
    assert checker.clearance_at(np.array([state_hit.x, state_hit.y])) > 0.5  # centre well clear
    assert checker.static_collision(state_hit, rect)
    assert not checker.static_collision(state_free, rect)
    # a disc of the inscribed radius at the same centre does not collide
    assert not checker.static_collision(state_hit, DiscFootprint(0.41))


def test_rectangle_orientation_matters():
    grid = box_grid(5.0, 6.0, 0.0, 10.0)  # wall at x in [5, 6]
    checker = CollisionChecker(grid)
    rect = RectangleFootprint(length=1.0, width=0.4)
    s_along = RobotState(4.7, 5.0, math.pi / 2)  # long side parallel to the wall: half width 0.2
    s_facing = RobotState(4.7, 5.0, 0.0)  # nose towards the wall: half length 0.5
    assert not checker.static_collision(s_along, rect)
    assert checker.static_collision(s_facing, rect)


def test_disc_collision_exact_to_a_cell():
    grid = box_grid(5.0, 6.0, 0.0, 10.0)
    checker = CollisionChecker(grid)
    disc = DiscFootprint(0.3)
    assert not checker.static_collision(RobotState(4.68, 5.0, 0.0), disc)
    assert checker.static_collision(RobotState(4.72, 5.0, 0.0), disc)


def test_outside_grid_counts_as_collision():
    checker = CollisionChecker(box_grid(5.0, 6.0, 5.0, 6.0))
    assert checker.static_collision(RobotState(0.1, 3.0, 0.0), DiscFootprint(0.3))
    assert not checker.static_collision(RobotState(0.5, 3.0, 0.0), DiscFootprint(0.3))


def test_dynamic_pedestrian_discs():
    grid = box_grid(9.0, 9.5, 9.0, 9.5)

    def people(t):  # one person walking along +x at 1 m/s from x = 0, y = 2, radius 0.25
        return np.array([[t, 2.0, 0.25]])

    checker = CollisionChecker(grid, dynamic=people)
    rect = RectangleFootprint(0.82, 0.87)
    s = RobotState(3.0, 2.0, 0.0)
    assert not checker.collides(s, rect, time_s=0.0)
    assert checker.collides(s, rect, time_s=2.7)  # 3 - 0.41 - 0.25 = 2.34 < 2.7
    assert not checker.collides(s, rect, time_s=2.2)


def test_checker_for_world_uses_meshes():
    world = boxes_world([(5.0, 5.0, 1.0, 1.0, 1.0)], bounds=((0, 0), (10, 10)))
    checker = CollisionChecker.for_world(world, resolution=RES)
    rect = HunterSEConfig().footprint
    assert checker.static_collision(RobotState(4.2, 5.0, 0.0), rect)  # nose 0.09 m into the box
    assert not checker.static_collision(RobotState(4.0, 5.0, 0.0), rect)
