"""The local cost map of one rendered depth image, against the world's own cost map."""

import numpy as np
import pytest

from dearllava.costmap.depth import DepthCostMapConfig, costmap_from_depth, obstacle_points
from dearllava.errors import ConfigError
from dearllava.geometry.camera import PinholeCamera
from dearllava.geometry.frames import camera_mount, se2_to_matrix

CAM = PinholeCamera(320, 180, 102.735, 102.735, 160.0, 90.0)  # the episode camera at half size
T_BC = camera_mount(0.5, 0.0)


def _scene():
    """A 1 m crate 4 m ahead (x 3.5-4.5, y -0.5..0.5), a low 0.15 m kerb to the left, open elsewhere."""
    from dearllava.sim.world import WorldBuilder

    b = WorldBuilder("crate", bounds=((-2, -6), (12, 6)))
    b.add_box("box", (4.0, 0.0), (1.0, 1.0, 1.0), color="purple")
    b.add_box("box", (3.0, 2.5), (1.0, 1.0, 0.15), color="yellow")  # below the 0.25 m obstacle band
    return b.build()


def _render(world, x=0.0, y=0.0, yaw=0.0):
    from dearllava.sim.camera import Renderer

    return Renderer(world, CAM, T_BC).render(se2_to_matrix(x, y, yaw), 0.0).depth


def _cell(cm, x, y):
    i = int(np.floor((x - cm.origin[0]) / cm.resolution))
    j = int(np.floor((y - cm.origin[1]) / cm.resolution))
    return i, j


def test_the_crate_front_is_an_obstacle_and_the_floor_and_the_kerb_are_not():
    depth = _render(_scene())
    cm = costmap_from_depth(depth, CAM, T_BC)
    assert cm.cost.shape == DepthCostMapConfig().shape == (160, 240)
    # the crate's front face (x = 3.5) and 0.3 m behind it are inside; clearance grows in front of it
    assert cm.esdf[_cell(cm, 3.55, 0.0)] < 0
    assert cm.esdf[_cell(cm, 3.75, 0.0)] < 0
    assert cm.esdf[_cell(cm, 2.5, 0.0)] == pytest.approx(0.95, abs=0.12)  # 1 m, less half a 0.1 m cell
    assert cm.cost[_cell(cm, 3.3, 0.0)] > 0.5  # within the 0.4 m robot radius: a collision for the loss
    # its far side is unseen, hence free; so is the floor, and the kerb is below the obstacle band
    assert cm.esdf[_cell(cm, 4.9, 0.0)] > 0
    assert cm.cost[_cell(cm, 1.0, 0.0)] == 0.0
    assert cm.cost[_cell(cm, 3.0, 2.5)] == 0.0


def test_the_local_map_agrees_with_the_world_map_where_the_camera_sees():
    world = _scene()
    x, y, yaw = 0.5, -0.3, 0.2
    local = costmap_from_depth(_render(world, x, y, yaw), CAM, T_BC)
    truth = world.costmap()
    T = se2_to_matrix(x, y, yaw)
    # points on the visible side of the crate and in the open, base frame
    for bx, by in [(2.0, 0.0), (3.2, 0.3), (2.8, -1.5), (1.0, 1.0), (6.0, 2.0)]:
        wx, wy = (T @ np.array([bx, by, 0.0, 1.0]))[:2]
        want = truth.cost[_cell(truth, wx, wy)] > 0.5
        assert (local.cost[_cell(local, bx, by)] > 0.5) == want, (bx, by)


def test_surface_thickness_adds_points_behind_each_return_along_its_ray():
    depth = _render(_scene())
    thin = obstacle_points(depth, CAM, T_BC, DepthCostMapConfig(surface_thickness_m=0.0))
    thick = obstacle_points(depth, CAM, T_BC, DepthCostMapConfig(surface_thickness_m=0.3))
    assert thin[:, 0].min() == pytest.approx(3.5, abs=0.02) and thin[:, 0].max() < 3.6
    assert len(thick) == 7 * len(thin)  # 6 steps of half a cell (0.05 m) up to 0.3 m
    assert thick[:, 0].max() == pytest.approx(3.8, abs=0.02)


def test_no_return_is_free_and_bad_inputs_fail_clearly():
    empty = np.zeros((CAM.height, CAM.width), np.float32)
    empty[0, 0] = np.nan
    cm = costmap_from_depth(empty, CAM, T_BC)
    assert (cm.cost == 0).all()
    with pytest.raises(ConfigError, match="does not match the camera"):
        costmap_from_depth(np.zeros((10, 10), np.float32), CAM, T_BC)
    with pytest.raises(ConfigError, match="4x4"):
        costmap_from_depth(empty, CAM, np.eye(3))
    with pytest.raises(ConfigError, match="x_range_m"):
        DepthCostMapConfig(x_range_m=(3.0, 1.0))
