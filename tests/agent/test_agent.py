import numpy as np
import pytest

from dearllava.agent.agent import Agent, GroundedPlanner
from dearllava.agent.checkpoints import resolve_checkpoints
from dearllava.agent.indicators import resolve_target, trial_indicators
from dearllava.errors import CheckpointError, ConfigError, GroundingError
from dearllava.eval.episode import EpisodeConfig
from dearllava.eval.evalworld import EvalWorld
from dearllava.eval.planners import StraightPlanner
from dearllava.models.grounding.adapter import add_grounding_adapter
from dearllava.sim.robot import HunterSEConfig, RobotState
from dearllava.sim.world import WorldBuilder


class CountingPlanner(StraightPlanner):
    """The straight-line planner, counting its calls (a real Planner, not a mock)."""

    def __init__(self):
        super().__init__()
        self.calls = 0

    def plan(self, depth, goal, **kwargs):
        self.calls += 1
        return super().plan(depth, goal, **kwargs)


def small_world():
    b = WorldBuilder("room", bounds=((0, 0), (10, 8)))
    for p0, p1 in (((0, 0), (10, 0)), ((0, 8), (10, 8)), ((0, 0), (0, 8)), ((10, 0), (10, 8))):
        b.add_wall(p0, p1)
    b.add_box("bench", (7, 4.8), (1.6, 0.5, 0.45), color="brown")
    b.add_person((7, 4.0), pose="lying", color="red", attributes={"injured": True, "relation": "next to the bench"})
    b.add_person((5, 2), pose="standing", color="blue")
    return b.build()


@pytest.fixture
def agent(tiny_backbone):
    from dearllava.models.vlm.backbone import LoraSpec

    tiny_backbone.add_lora("planning", LoraSpec())
    add_grounding_adapter(tiny_backbone)  # untrained: its answers do not parse -> "not found"
    tiny_backbone.model.eval()
    return Agent(tiny_backbone, CountingPlanner())


def test_not_found_means_no_motion(agent):
    env = EvalWorld(small_world())
    res = agent.run(env, (2.0, 4.0, 0.0), "injured person", HunterSEConfig(), EpisodeConfig())
    assert res.status == "not_found"
    assert res.episode is None and not res.moved and res.goal_world is None
    assert agent.planner.calls == 0
    assert res.groundings[0].answer.raw is not None and "not found" in res.message
    ind = trial_indicators(res, resolve_target(env.world, "injured person")[0])
    assert ind == {**ind, "I": False, "R": False, "S": True, "SR": False}


def test_empty_query_is_a_clear_error(agent):
    env = EvalWorld(small_world())
    with pytest.raises(GroundingError, match="empty"):
        agent.run(env, (2.0, 4.0, 0.0), "  \t ", HunterSEConfig())


def test_backbone_without_grounding_adapter_is_rejected(tiny_backbone):
    with pytest.raises(ConfigError, match="'grounding'"):
        Agent(tiny_backbone, StraightPlanner())


def test_goal_kept_in_world_by_the_loop_and_reexpressed_in_base_frame(agent):
    from dearllava.eval.episode import PlannerState
    from dearllava.eval.stepper import PlanRequest, base_goal, replan

    gp = GroundedPlanner(agent, "injured person", None, np.eye(4))
    pose = RobotState(2.0, 3.0, np.pi / 2)  # facing +y: the goal 3 m to the +x side is on the right
    goal_world = np.array([5.0, 3.0, 0.3])
    state = PlannerState(pose, goal_world, 0.0, None, None)
    req = PlanRequest(np.zeros((4, 4), np.float32), base_goal(pose, goal_world), {"state": state}, goal_world)
    answer = replan(gp, req)  # the loop's re-plan step: update_goal (no re-grounding here), then plan
    assert answer.error is None and np.array_equal(answer.goal_world, goal_world)
    np.testing.assert_allclose(answer.plan.trajectory[0, -1], [0.0, -3.0, 0.3], atol=1e-5)
    assert agent.backbone.active == "planning"
    # the planner plans to the goal it is given, never to one of its own
    plan = gp.plan(np.zeros((4, 4), np.float32), np.array([1.0, 2.0, 0.0], np.float32), state=state)
    np.testing.assert_allclose(plan.trajectory[0, -1], [1.0, 2.0, 0.0], atol=1e-5)
    assert not hasattr(gp, "goal_world")


def test_resolve_target_and_missing_checkpoints(tmp_path):
    world = small_world()
    (t,) = resolve_target(world, "The injured person")
    assert t.attributes["pose"] == "lying"
    assert resolve_target(world, "person") != [] and len(resolve_target(world, "person")) == 2
    assert resolve_target(world, "purple elephant") == []
    with pytest.raises(CheckpointError, match="adapter 'planning' missing"):
        resolve_checkpoints(tmp_path)
    (tmp_path / "planning").mkdir()
    (tmp_path / "planning" / "config.json").write_text("{}")
    with pytest.raises(CheckpointError, match="adapter 'grounding' missing"):
        resolve_checkpoints(tmp_path)
