"""The goal kept clear of what the grounding's depth image shows (projection.clear_goal), on real renders."""

import numpy as np
import pytest

from dearllava.errors import ConfigError
from dearllava.geometry.camera import PinholeCamera
from dearllava.geometry.frames import camera_mount, se2_to_matrix
from dearllava.models.grounding.projection import ProjectedGoal, clear_goal

CAM = PinholeCamera(320, 180, 102.735, 102.735, 160.0, 90.0)  # the episode camera at half size
T_BC = camera_mount(0.5, 0.0)


def _lying_target():
    """A 1.8 m long, 0.3 m high target lying along the approach (x 3.5-5.3 at y = 0), as a person on the floor."""
    from dearllava.sim.world import WorldBuilder

    b = WorldBuilder("lying", bounds=((-2, -6), (12, 6)))
    b.add_box("box", (4.4, 0.0), (1.8, 0.5, 0.3), color="orange")
    return b.build()


def _depth(world, x=0.0, y=0.0, yaw=0.0):
    from dearllava.sim.camera import Renderer

    return Renderer(world, CAM, T_BC).render(se2_to_matrix(x, y, yaw), 0.0).depth


def _goal(xyz):
    return ProjectedGoal(np.asarray(xyz, dtype=float), np.zeros(3), (160.0, 100.0), 4.4, 50, "depth_mode")


def test_a_goal_on_a_long_target_moves_back_until_the_footprint_is_clear():
    depth = _depth(_lying_target())
    on_target = _goal([4.4, 0.0, 0.15])  # the body's middle: a stand-off of 0.3 m would leave it inside
    got = clear_goal(on_target, depth, CAM, np.eye(4), T_BC, clearance_m=0.6)
    assert got.goal_world[0] == pytest.approx(3.5 - 0.6, abs=0.08)  # the near end, less the clearance
    assert got.goal_world[1] == pytest.approx(0.0, abs=1e-9) and got.goal_world[2] == 0.15
    assert np.array_equal(got.target_point, on_target.goal_world)  # I is still judged on the target


def test_the_line_follows_the_robot_and_a_clear_goal_stays():
    world = _lying_target()
    T = se2_to_matrix(0.0, -2.0, np.arctan2(2.0, 3.5))  # seen at an angle: the line runs back to (0, -2)
    got = clear_goal(_goal([4.0, 0.0, 0.0]), _depth(world, 0.0, -2.0, np.arctan2(2.0, 3.5)), CAM, T, T_BC, 0.6)
    d = np.array([4.0, 2.0]) / np.hypot(4.0, 2.0)
    moved = np.array([4.0, 0.0]) - got.goal_world[:2]
    assert np.hypot(*moved) > 0.6 and abs(moved[0] * d[1] - moved[1] * d[0]) < 1e-9  # back along the line
    free = _goal([2.0, 0.0, 0.0])
    assert clear_goal(free, _depth(world), CAM, np.eye(4), T_BC, 0.6) is free
    assert clear_goal(_goal([4.4, 0.0, 0.0]), _depth(world), CAM, np.eye(4), T_BC, 0.0).target_world is None


def test_bad_clearance_is_a_clear_error():
    with pytest.raises(ConfigError, match="clearance"):
        clear_goal(_goal([1.0, 0.0, 0.0]), np.zeros((180, 320), np.float32), CAM, np.eye(4), T_BC, -1.0)
