import numpy as np
import pytest
import torch

from dearllava.errors import ConfigError
from dearllava.eval.episode import PlannerState, run_episode
from dearllava.eval.planners import BUILTIN_PLANNERS, LossOptPlanner, make_planner
from dearllava.sim.collect import CollectConfig
from dearllava.sim.robot import PointRobotConfig, RobotState


@pytest.fixture(autouse=True)
def one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def test_lossopt_drives_round_the_block_to_the_goal(small_env):
    # the straight planner collides with the block on this episode (test_episode.py)
    planner = make_planner("lossopt:iterations=20")
    r = run_episode(small_env, (1.5, 4.0, 0.0), (10.5, 4.0, 0.0), planner, PointRobotConfig())
    assert r.reason == "success", r.message
    assert r.spl > 0.9 and r.fear_max == 0.0
    assert np.abs(r.driven_path[:, 1] - 4.0).max() > 1.5 + 0.3  # passed beside the 3 m block
    assert r.num_plans >= 40  # re-planned every 0.15 m


def test_lossopt_plan_uses_the_training_cost_map_and_warm_start(small_env):
    planner = make_planner("lossopt")
    assert planner.needs_observations is False and "lossopt" in BUILTIN_PLANNERS
    pose, goal_world = RobotState(1.5, 4.0, 0.0), np.array([10.5, 4.0, 0.0])
    state = PlannerState(pose, goal_world, 0.0, small_env, PointRobotConfig())
    plan = planner.plan(None, pose.to_base(goal_world[None])[0], state=state)
    assert plan.keypoints.shape == (1, 5, 3) and plan.trajectory.shape == (1, 51, 3) and plan.fear.tolist() == [0.0]
    assert np.abs(plan.trajectory[0, :, 1]).max() > 1.5  # round the block, in the base frame
    assert np.allclose(plan.trajectory[0, -1], [9.0, 0.0, 0.0], atol=0.1)
    bank = planner.bank(small_env)
    assert planner.bank(small_env) is bank  # built once per world
    expected = small_env.world.costmap(CollectConfig().costmap)  # what `dearllava collect` writes
    assert np.array_equal(bank.maps[0].cost, expected.cost) and bank.maps[0].origin == expected.origin
    # second call from a pose a little further on: the previous plan is an extra start
    pose2 = RobotState(1.65, 4.0, 0.0)
    state2 = PlannerState(pose2, goal_world, 0.15, small_env, PointRobotConfig())
    planner.plan(None, pose2.to_base(goal_world[None])[0], state=state2)
    assert planner.last_result.start_loss.shape == (1, 6)
    planner.reset()
    planner.plan(None, pose2.to_base(goal_world[None])[0], state=state2)
    assert planner.last_result.start_loss.shape == (1, 5)
    with pytest.raises(ConfigError, match="state"):
        planner.plan(None, np.array([1.0, 0.0, 0.0]))


def test_lossopt_spec_options():
    p = make_planner("lossopt:gamma=0.5,alpha=1,iterations=20,lateral_offsets=1/2/3,fear=off,warm_start=false,"
                     "costmap=eval")
    assert isinstance(p, LossOptPlanner) and p.name.startswith("lossopt:gamma=0.5")
    assert p.loss.gamma == 0.5 and p.loss.alpha == 1.0 and p.loss.beta == 5.0
    assert p.solver.iterations == 20 and p.solver.lateral_offsets == (1.0, 2.0, 3.0)
    assert p.fear == "off" and p.warm_start is False and p.costmap == "eval"
    assert make_planner("lossopt").loss.gamma == 2.0
    for bad, text in [("lossopt:gama=0.5", "unknown option 'gama'"), ("lossopt:gamma", "KEY=VALUE"),
                      ("lossopt:iterations=ten", "iterations"), ("lossopt:cost_mode=cubic", "cost_mode"),
                      ("lossopt:fear=maybe", "fear"), ("lossopt:lr=-1", "lr"), ("oracle:margin=1", "no options")]:
        with pytest.raises(ConfigError, match=text):
            make_planner(bad)


def test_lossopt_eval_costmap_option_uses_the_collision_grid(small_env):
    p = make_planner("lossopt:costmap=eval")
    cm = p.bank(small_env).maps[0]
    assert cm.cost.shape == small_env.grid.occupied.shape
    assert np.allclose(cm.origin, small_env.grid.origin)
