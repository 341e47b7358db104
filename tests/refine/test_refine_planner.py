"""A plan refined on its own depth image's cost map: real renders of a crate in the robot's way."""

import numpy as np
import pytest
import torch

from dearllava.costmap.lookup import CostMapBank
from dearllava.errors import ConfigError
from dearllava.eval.planners import StraightPlanner, make_planner, planner_fingerprint, split_wrapper_spec
from dearllava.geometry.camera import PinholeCamera
from dearllava.geometry.frames import camera_mount, se2_to_matrix, transform_points
from dearllava.planning import Plan
from dearllava.refine import DepthRefinedPlanner, RefineConfig

CAM = PinholeCamera(320, 180, 102.735, 102.735, 160.0, 90.0)
T_BC = camera_mount(0.5, 0.0)


@pytest.fixture(scope="module")
def world():
    from dearllava.sim.world import WorldBuilder

    b = WorldBuilder("crate", bounds=((-2, -6), (12, 6)))
    b.add_box("box", (4.0, 0.0), (1.0, 1.0, 1.0), color="purple")
    return b.build()


def _depth(world, x=0.0, y=0.0, yaw=0.0):
    from dearllava.sim.camera import Renderer

    return Renderer(world, CAM, T_BC).render(se2_to_matrix(x, y, yaw), 0.0).depth


def _max_true_cost(world, traj_base, x=0.0, y=0.0, yaw=0.0):
    """Largest cost of the world's own (training) cost map along a base-frame trajectory ``[M, 3]``."""
    pts = transform_points(se2_to_matrix(x, y, yaw), np.asarray(traj_base, np.float64))
    bank = CostMapBank([world.costmap()])
    return float(bank.cost(torch.tensor(pts)[None], 0).max())


def test_a_straight_line_through_the_crate_is_bent_round_it(world):
    depth = _depth(world)
    goal = np.array([8.0, 0.0, 0.0])
    straight = StraightPlanner().plan(depth, goal)
    assert _max_true_cost(world, straight.trajectory[0]) > 1.0  # through the crate
    planner = make_planner("refine[lateral_offsets=1/2.5]:straight")
    assert isinstance(planner, DepthRefinedPlanner) and planner.config.solver.lateral_offsets == (1.0, 2.5)
    plan = planner.plan(depth, goal, camera=CAM)
    assert plan.keypoints.shape == (1, 5, 3) and plan.trajectory.shape == (1, 51, 3)
    assert _max_true_cost(world, plan.trajectory[0]) < 0.5  # round it, in the world's own map
    assert np.linalg.norm(plan.trajectory[0, -1] - goal) < 0.3
    assert plan.fear[0] == 0.0  # fear "min": never above the straight planner's own 0


def test_only_the_plans_that_meet_an_obstacle_change_with_trigger_obstacle(world):
    depth = np.stack([_depth(world), _depth(world)])
    goals = np.array([[8.0, 0.0, 0.0], [3.0, -3.0, 0.0]])  # through the crate / clear of it
    inner = _BatchStraight()
    plan = DepthRefinedPlanner(inner, RefineConfig(trigger="obstacle")).plan(depth, goals, camera=CAM)
    base = inner.plan(depth, goals)
    np.testing.assert_array_equal(plan.trajectory[1], base.trajectory[1])  # untouched
    assert not np.allclose(plan.trajectory[0], base.trajectory[0])
    assert _max_true_cost(world, plan.trajectory[0]) < _max_true_cost(world, base.trajectory[0])


def test_a_batch_gives_each_row_what_it_gets_alone(world):
    depths = np.stack([_depth(world), _depth(world, 0.5, -1.0, 0.3)])
    goals = np.array([[8.0, 0.0, 0.0], [7.0, 1.5, 0.0]])
    planner = DepthRefinedPlanner(_BatchStraight())
    assert planner.batch_planning
    both = planner.plan(depths, goals, camera=CAM)
    for i in range(2):
        one = planner.plan(depths[i], goals[i], camera=CAM)
        np.testing.assert_allclose(both.trajectory[i], one.trajectory[0], atol=1e-5)



def test_a_planner_that_plans_one_goal_at_a_time_is_asked_row_by_row(world):
    # The straight planner answers a batch with one plan; the wrapper still refines every row on its
    # own map (what `dearllava loss-gap` asks of `refine:straight`, the optimum of what the camera sees).
    depths = np.stack([_depth(world), _depth(world, 0.5, -1.0, 0.3)])
    goals = np.array([[8.0, 0.0, 0.0], [3.0, -3.0, 0.0]])
    planner = make_planner("refine[trigger=always,lateral_offsets=1/2.5]:straight")
    assert not planner.batch_planning
    both = planner.plan(depths, goals, camera=CAM)
    assert both.keypoints.shape == (2, 5, 3) and both.trajectory.shape == (2, 51, 3)
    for i in range(2):
        one = planner.plan(depths[i], goals[i], camera=CAM)
        np.testing.assert_allclose(both.trajectory[i], one.trajectory[0], atol=1e-5)
    assert _max_true_cost(world, both.trajectory[0]) < 0.5  # round the crate

def test_fear_modes_and_the_camera_fallback(world):
    from dearllava.losses.optimum import LossOptConfig

    depth = _depth(world, 2.0)  # the crate's face 1.5 m ahead
    goal = np.array([4.0, 0.0, 0.0])  # behind it: with no iterations the plan stays through the crate
    inner = _BatchStraight(fear=0.3)
    still = LossOptConfig(iterations=0, lateral_offsets=())

    def refined(fear, camera=CAM):
        return DepthRefinedPlanner(inner, RefineConfig(fear=fear, solver=still)).plan(depth, goal, camera=camera)

    local, net, low = refined("local"), refined("net"), refined("min")
    assert local.fear[0] == 1.0 and net.fear[0] == pytest.approx(0.3) and low.fear[0] == pytest.approx(0.3)
    # without a camera: iPlanner's simulator camera resized to the image (this one, at half size)
    np.testing.assert_allclose(refined("local", camera=None).trajectory, local.trajectory, atol=1e-6)
    # a clear plan: the local label is 0, so "min" drops the planner's 0.3
    clear = DepthRefinedPlanner(inner, RefineConfig(fear="min", solver=still)).plan(
        depth, np.array([1.0, 2.0, 0.0]), camera=CAM)
    assert clear.fear[0] == 0.0


def test_an_invalid_inner_plan_is_passed_on_unrefined(world):
    class NaNPlanner:
        def plan(self, depth, goal, **kw):
            return Plan(np.full((1, 5, 3), np.nan), np.full((1, 51, 3), np.nan), np.zeros(1))

    plan = DepthRefinedPlanner(NaNPlanner()).plan(_depth(world), np.array([5.0, 0.0, 0.0]))
    assert not plan.is_finite


def test_specs_parse_and_fail_with_one_clear_line():
    assert split_wrapper_spec("refine:straight") == ("refine", "", "straight")
    assert split_wrapper_spec("refine[iterations=5,fear=min]:vlm:a:b") == ("refine", "iterations=5,fear=min", "vlm:a:b")
    assert split_wrapper_spec("mirror[agree_m=1]:vlm:a") == ("mirror", "agree_m=1", "vlm:a")
    assert split_wrapper_spec("refinery:x") is None and split_wrapper_spec("straight") is None
    p = make_planner("refine[iterations=5,gamma=1,surface_thickness_m=0.2,fear=min,trigger=obstacle]:straight")
    c = p.config
    assert (c.solver.iterations, c.loss.gamma, c.depth_map.surface_thickness_m, c.fear, c.trigger) == \
        (5, 1.0, 0.2, "min", "obstacle")
    assert c.loss.beta == 5.0 and RefineConfig().loss.gamma == 0.5  # the shipped adapter's training loss
    assert make_planner("refine[iterations=5,iterations=7]:straight").config.solver.iterations == 7  # the last
    wide = make_planner("refine[robot_radius=0.6]:straight").config.depth_map
    assert wide.costmap.robot_radius == 0.6 and wide.resolution == 0.1  # the local map's inflation only
    assert planner_fingerprint("refine:straight") is None
    for bad, msg in [("refine[iterations=5:straight", "without"), ("refine:", "expected refine"),
                     ("refine[colour=red]:straight", "unknown option"), ("refine[fear=maybe]:straight", "fear"),
                     ("refine[iterations=x]:straight", "expected int"), ("refine[trigger]:straight", "KEY=VALUE")]:
        with pytest.raises(ConfigError, match=msg):
            make_planner(bad)


class _BatchStraight:
    """Straight lines for a batch of goals (a batching planner, as the checkpoint planners are)."""

    batch_planning = True

    def __init__(self, fear: float = 0.0):
        self.fear = fear

    def plan(self, depth, goal, **kw):
        g = np.asarray(goal, np.float64).reshape(-1, 3)
        from dearllava.geometry.spline import spline_trajectory

        kp = np.arange(1, 6)[None, :, None] / 5.0 * g[:, None, :]
        traj = spline_trajectory(torch.tensor(kp), step=0.1).numpy()
        return Plan(kp, traj, np.full(len(g), self.fear))


def test_the_callers_camera_mounting_is_used_when_given(world):
    from dearllava.sim.camera import Renderer

    high = camera_mount(1.4, 0.3)  # 1.4 m up, pitched down 0.3 rad: the config's default (0.5 m, level) is wrong
    depth = Renderer(world, CAM, high).render(se2_to_matrix(0.0, 0.0, 0.0), 0.0).depth
    planner = DepthRefinedPlanner(_BatchStraight())
    planner.plan(depth, np.array([8.0, 0.0, 0.0]), camera=CAM, T_base_camera=high)
    right = planner.last_maps[0]
    planner.plan(depth, np.array([8.0, 0.0, 0.0]), camera=CAM)
    wrong = planner.last_maps[0]
    i, j = int((3.55 - right.origin[0]) / right.resolution), int((0.0 - right.origin[1]) / right.resolution)
    assert right.esdf[i, j] < 0  # the crate's face where it is
    assert (right.esdf < 0).sum() != (wrong.esdf < 0).sum()


def test_fit_footprint_inflates_the_local_map_by_the_robots_own_size(world):
    from dearllava.control.vehicle import DiscFootprint, HunterSEConfig

    depth = _depth(world)
    planner = DepthRefinedPlanner(_BatchStraight())  # on by default
    planner.plan(depth, np.array([3.0, -3.0, 0.0]), camera=CAM, footprint=HunterSEConfig().footprint)
    hunter = planner.last_maps[0]
    planner.plan(depth, np.array([3.0, -3.0, 0.0]), camera=CAM, footprint=DiscFootprint(0.3))
    small = planner.last_maps[0]  # smaller than the training maps' 0.4 m: their radius stays
    plain = DepthRefinedPlanner(_BatchStraight(), RefineConfig(fit_footprint=False))
    plain.plan(depth, np.array([3.0, -3.0, 0.0]), camera=CAM, footprint=HunterSEConfig().footprint)
    cell = (int((2.95 - hunter.origin[0]) / 0.1), int((0.0 - hunter.origin[1]) / 0.1))  # 0.5 m before the crate
    assert hunter.cost[cell] > 0.5 > small.cost[cell]
    np.testing.assert_array_equal(small.cost, plain.last_maps[0].cost)  # the training radius either way


def test_bad_inputs_fail_with_one_clear_line(world):
    depth = _depth(world)
    planner = DepthRefinedPlanner(_BatchStraight())
    with pytest.raises(ConfigError, match="PinholeCamera"):
        planner.plan(depth, np.array([5.0, 0.0, 0.0]), camera="front")
    with pytest.raises(ConfigError, match="2 depth images, 3 goals"):
        planner.plan(np.stack([depth, depth]), np.zeros((3, 3)) + [5.0, 0.0, 0.0], camera=CAM)
    with pytest.raises(ConfigError, match="trigger"):
        RefineConfig(trigger="sometimes")
