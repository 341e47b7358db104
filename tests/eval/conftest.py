import pytest
from eval_world_data import EPISODES, small_world

from dearllava.eval.evalworld import EvalWorld
from dearllava.eval.scenario import Scenario


@pytest.fixture(scope="session")
def small_env():
    return EvalWorld(small_world(), spec="small")


@pytest.fixture
def small_scenario(small_env):
    return Scenario("small", "small", list(EPISODES), world_object=small_env.world, env=small_env)
