import numpy as np
import pytest
from eval_test_planners import FearfulPlanner, NaNPlanner, RaisingPlanner

from dearllava.eval.episode import EpisodeConfig, run_episode
from dearllava.eval.planners import OraclePlanner, StraightPlanner, make_planner
from dearllava.sim.robot import HunterSEConfig, PointRobotConfig


def test_oracle_episode_succeeds_with_high_spl(small_env):
    r = run_episode(small_env, (1.5, 4.0, 0.0), (10.5, 4.0, 0.0), OraclePlanner(), PointRobotConfig())
    assert r.reason == "success"
    assert r.spl > 0.95
    assert r.shortest_m > 9.0  # around the block
    assert np.linalg.norm(r.driven_path[-1] - [10.5, 4.0]) <= 0.8 + 1e-9
    assert r.num_plans >= r.driven_m / 0.15 * 0.8  # re-planned about every 0.15 m
    assert len(r.latencies_s) == r.num_plans


def test_oracle_with_ackermann_on_an_easy_episode(small_env):
    r = run_episode(small_env, (1.5, 1.5, 0.0), (10.5, 6.5, 0.0), OraclePlanner(), HunterSEConfig())
    assert r.reason == "success" and r.spl > 0.9


def test_straight_planner_collides_with_the_block(small_env):
    r = run_episode(small_env, (1.5, 4.0, 0.0), (10.5, 4.0, 0.0), StraightPlanner(), PointRobotConfig())
    assert r.reason == "collision" and r.spl == 0.0
    assert 5.5 - 0.3 - 1.5 - 0.1 < r.final_pose[0] < 5.5 - 0.3 + 0.05  # stopped at the block's face


@pytest.mark.parametrize(
    "planner, reason, text",
    [(NaNPlanner(), "invalid_plan", "NaN"), (RaisingPlanner(), "planner_error", "RuntimeError: model exploded"),
     (FearfulPlanner(), "fear_stop", "0.90 > 0.5")],
)
def test_bad_planner_ends_episode_with_reason(small_env, planner, reason, text):
    r = run_episode(small_env, (1.5, 4.0, 0.0), (10.5, 4.0, 0.0), planner, PointRobotConfig())
    assert r.reason == reason and not r.success and r.spl == 0.0
    assert text in r.message


def test_timeout(small_env):
    cfg = EpisodeConfig(time_limit_s=2.0)
    r = run_episode(small_env, (1.5, 4.0, 0.0), (10.5, 4.0, 0.0), OraclePlanner(), PointRobotConfig(), cfg)
    assert r.reason == "timeout" and r.time_s == pytest.approx(2.0, abs=0.1)


def test_make_planner_names():
    assert make_planner("oracle").name == "oracle"
    assert make_planner("straight").needs_observations is False
    from dearllava.errors import DearLlavaError

    with pytest.raises((DearLlavaError, FileNotFoundError)):
        make_planner("iplanner:/nonexistent/ckpt")
