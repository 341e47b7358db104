import dataclasses

import pytest

from dearllava.eval.suites import SUITES
from dearllava.eval.suites_realworld import (
    FIRST_AID,
    UseCase,
    realworld_trials,
    summary_table,
    table_markdown,
)
from dearllava.models.grounding.projection import ProjectionConfig


def test_registered():
    assert "realworld" in SUITES


def test_the_check_suite_is_twice_as_large_in_other_worlds_and_the_cli_offers_both():
    from dearllava.cli.navigate import AGENT_SUITE_NAMES
    from dearllava.errors import WorldError
    from dearllava.eval.suites_realworld import AGENT_SUITES, DELIVERY, suite_title

    assert AGENT_SUITE_NAMES == tuple(AGENT_SUITES)
    cases = [UseCase(c.name, c.family, c.query, 2, c.level) for c in (DELIVERY, FIRST_AID)]
    report, check = realworld_trials(cases), realworld_trials(cases, suite="realworld-check")
    assert [t.use_case for t in check] == [DELIVERY.name] * 4 + [FIRST_AID.name] * 4  # 2 x the trials
    assert all(1000 <= int(t.world.split(":")[1]) < 1100 for t in report)
    assert all(1100 <= int(t.world.split(":")[1]) < 1200 for t in check)
    assert {t.query for t in check} == {DELIVERY.query, FIRST_AID.query}
    assert suite_title("realworld-check").endswith("(`realworld-check`)") and "`" not in suite_title("realworld")
    with pytest.raises(WorldError, match="unknown agent suite 'nope'"):
        realworld_trials(cases, suite="nope")


@pytest.mark.slow
def test_trial_starts_see_the_target_and_are_free():
    from dearllava.eval.evalworld import EvalWorld, open_world
    from dearllava.geometry.camera import IPLANNER_SIM_CAMERA
    from dearllava.geometry.frames import camera_mount
    from dearllava.sim.camera import Renderer
    from dearllava.sim.robot import HunterSEConfig, RobotState

    case = UseCase(FIRST_AID.name, FIRST_AID.family, FIRST_AID.query, 1, 2)
    (tr,) = realworld_trials([case])
    assert tr.world == "campus:1000" and tr.query == "injured person"
    env = EvalWorld(open_world(tr.world))
    target = env.world.entity(tr.target_id)
    assert target.attributes.get("injured")
    s = RobotState(*tr.start)
    assert not env.start_collides(s, HunterSEConfig())
    frame = Renderer(env.world, IPLANNER_SIM_CAMERA, camera_mount(0.5, 0.0)).render(s.matrix(), 0.0)
    assert (frame.instance == target.id).sum() > 0.003 * frame.instance.size


def test_summary_table_counts():
    rows = [
        {"use_case": "A", "I": True, "R": True, "S": True, "SR": True},
        {"use_case": "A", "I": True, "R": False, "S": True, "SR": False},
        {"use_case": "B", "I": False, "R": False, "S": True, "SR": False},
    ]
    s = summary_table(rows)
    assert s["use_cases"]["A"] == {"trials": 2, "I": 2, "R": 1, "S": 2, "SR": 1}
    assert s["total"]["trials"] == 3 and s["total"]["SR"] == 1
    assert s["total"]["SR_rate"] == pytest.approx(1 / 3)
    md = table_markdown(s)
    assert "| A | 2 | 2 | 1 | 2 | 1 |" in md and "33.3%" in md


def test_run_realworld_writes_the_table(tmp_path):
    """The agent's run of the trials (``agent.realworld``; ``dearllava navigate --suite realworld``) on one
    trial: the demo's (trial 20, first aid in campus:1000)."""
    import json

    from dearllava.agent.agent import Agent
    from dearllava.agent.checkpoints import resolve_checkpoints
    from dearllava.agent.realworld import run_realworld
    from dearllava.cli.demo import DEMO_QUERY, DEMO_START, DEMO_TARGET, DEMO_WORLD
    from dearllava.eval.suites_realworld import RealWorldTrial

    trial = RealWorldTrial(FIRST_AID.name, DEMO_WORLD, DEMO_QUERY, DEMO_TARGET, DEMO_START, FIRST_AID.level)
    agent = Agent.from_checkpoints(*resolve_checkpoints(None))
    summary = run_realworld(agent, tmp_path, trials=[trial])
    assert summary["total"]["trials"] == 1 and summary["use_cases"][FIRST_AID.name]["trials"] == 1
    data = json.loads((tmp_path / "realworld.json").read_text())
    (row,) = data["trials"]
    assert row["world"] == DEMO_WORLD and row["target_id"] == DEMO_TARGET and {"I", "R", "S", "SR"} <= set(row)
    assert row["I"] is True  # the demo's trial grounds the injured person with the shipped adapters
    assert data["refine"]["trigger"] == "obstacle"  # the agent's default: plans refined on the depth image
    # the default since session 21: six views (the view and its mirror, each also shifted 8 px either way), the box
    # most of them agree with; the first view alone decides "not found"
    assert data["mirror"] == {"enabled": True, "min_agreement": 0.2, "shift_px": 8, "fuse": "consensus",
                              "shift_mirror": True, "not_found_votes": 0}
    assert data["goal_clearance"] is True  # the default: the goal moved clear of what the depth image shows
    assert data["mirror_plans"] is None  # the default: one plan per depth image
    assert data["projection"] == dataclasses.asdict(ProjectionConfig())  # the box -> goal rule the trials used
    assert data["follower"]["reverse_speed"] == 0.0  # the Hunter SE never backs up unless told to
    assert "| First-Aid Response | 1 |" in (tmp_path / "realworld.md").read_text()


def test_the_agent_refines_its_plans_unless_told_not_to():
    from dearllava.agent.agent import Agent, AgentConfig
    from dearllava.agent.checkpoints import resolve_checkpoints
    from dearllava.models.inference import ModulePlanner
    from dearllava.refine import DepthRefinedPlanner, RefineConfig

    refined = Agent.from_checkpoints(*resolve_checkpoints(None))
    assert isinstance(refined.planner, DepthRefinedPlanner) and refined.planner.inner.name == "vlm"
    assert refined.planner.config == RefineConfig()
    c = refined.planner.config
    assert (c.trigger, c.fear, c.solver.iterations, c.solver.straight_start) == ("obstacle", "min", 60, False)
    paper = Agent.from_checkpoints(*resolve_checkpoints(None), config=AgentConfig(refine=None))
    assert isinstance(paper.planner, ModulePlanner)
