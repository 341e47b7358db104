"""Honest indicators: I is judged against every entity the query describes, and a run that reached
a goal on the wrong object is not reported as "success". Real renders and real closed-loop runs of
the agent; only the grounding answer is fixed (a grounder that always gives one box)."""

import json

import numpy as np
import pytest

from dearllava.agent.agent import Agent
from dearllava.agent.indicators import (
    nearest_entity,
    outcome_text,
    resolve_target,
    trial_indicators,
    true_box,
)
from dearllava.eval.episode import EpisodeConfig
from dearllava.eval.evalworld import EvalWorld
from dearllava.eval.planners import StraightPlanner
from dearllava.geometry.camera import IPLANNER_SIM_CAMERA
from dearllava.geometry.frames import camera_mount, se2_to_matrix
from dearllava.models.grounding.adapter import add_grounding_adapter
from dearllava.models.grounding.answer import format_answer, parse_answer
from dearllava.sim.camera import Renderer
from dearllava.sim.robot import HunterSEConfig
from dearllava.sim.world import WorldBuilder

START = (0.0, 0.0, 0.0)


class FixedGrounder:
    """Answers the same box text for every image and query (stands in for the adapter's generation)."""

    def __init__(self, text: str):
        self.text = text

    def ground(self, rgb, query):
        return parse_answer(self.text)


@pytest.fixture
def agent(tiny_backbone):
    from dearllava.models.vlm.backbone import LoraSpec

    tiny_backbone.add_lora("planning", LoraSpec())
    add_grounding_adapter(tiny_backbone)
    tiny_backbone.model.eval()
    return Agent(tiny_backbone, StraightPlanner())


def _walls(b, x1=9.0, y=4.0):
    for p0, p1 in (((-1, -y), (x1, -y)), ((-1, y), (x1, y)), ((-1, -y), (-1, y)), ((x1, -y), (x1, y))):
        b.add_wall(p0, p1)


def two_desks_world():
    """An office: two people sitting at two desks (both "person sitting at the desk")."""
    b = WorldBuilder("two-desks", bounds=((-1, -4), (9, 4)))
    _walls(b)
    people = []
    for y in (1.0, -1.0):
        b.add_box("desk", (5.6, y), (0.7, 1.2, 0.75), color="brown", description="a desk")
        people.append(b.add_person((5.0, y), yaw=0.0, pose="sitting", color="blue",
                                   attributes={"relation": "at the desk"}, description="a person sitting at the desk"))
    return b.build(), people


def person_and_box_world():
    """A person, and a cardboard box nearer to the robot's straight line of sight."""
    b = WorldBuilder("person-box", bounds=((-1, -4), (9, 4)))
    _walls(b)
    person = b.add_person((5.5, 1.5), yaw=np.pi, pose="standing", color="red", description="a standing person")
    box = b.add_box("box", (4.5, -1.2), (0.6, 0.6, 0.6), color="brown", description="a brown cardboard box")
    return b.build(), person, box


def _answer_for(world, entity):
    """The answer text of the entity's true box in the agent's first view (same camera as the episode)."""
    cfg = EpisodeConfig()
    frame = Renderer(world, IPLANNER_SIM_CAMERA, camera_mount(cfg.camera_height, cfg.camera_tilt)).render(
        se2_to_matrix(*START), 0.0)
    box = true_box(frame.instance, entity.id)
    assert box is not None, "the entity must be visible from the start"
    return format_answer(box)


def test_either_of_two_described_entities_counts_for_I(agent):
    world, (a, b) = two_desks_world()
    targets = resolve_target(world, "person sitting at the desk")
    assert {t.id for t in targets} == {a.id, b.id}
    agent.grounder = FixedGrounder(_answer_for(world, b))  # the agent grounds the second person
    env = EvalWorld(world)
    res = agent.run(env, START, "person sitting at the desk", HunterSEConfig(), EpisodeConfig())
    assert res.status == "success"
    ind = trial_indicators(res, targets, world=world)
    assert ind["I"] is True and ind["matched_target"] == b.id
    assert ind["iou"] >= 0.5 and ind["goal_error_m"] < 1.0
    assert ind["R"] and ind["S"] and ind["SR"]
    assert ind["goal_entity"]["id"] == b.id and ind["goal_entity"]["is_target"]
    assert ind["final_target_distance_m"] < 2.0
    assert outcome_text(res, ind).startswith("success: reached the target")
    # judged against the first person alone (the old single-target rule) the same run would fail I
    only_a = trial_indicators(res, [a], world=world)
    assert only_a["I"] is False and only_a["SR"] is False and only_a["R"]
    assert not outcome_text(res, only_a).startswith("success")


def test_reaching_the_wrong_object_is_not_reported_as_success(agent):
    world, _person, box = person_and_box_world()
    agent.grounder = FixedGrounder(_answer_for(world, box))  # grounds the cardboard box for "person"
    env = EvalWorld(world)
    res = agent.run(env, START, "person", HunterSEConfig(), EpisodeConfig())
    assert res.status == "success"  # the episode reached its goal ...
    ind = trial_indicators(res, resolve_target(world, "person"), world=world)
    assert ind["R"] and ind["I"] is False and ind["SR"] is False  # ... which was the wrong object
    assert ind["goal_entity"]["id"] == box.id and not ind["goal_entity"]["is_target"]
    assert ind["final_entity"]["id"] == box.id
    text = outcome_text(res, ind)
    assert not text.startswith("success")
    assert "NOT the target" in text and "a brown cardboard box" in text and f"entity {box.id}" in text


def test_box_on_the_sky_or_without_a_target_depth_is_not_found(agent):
    b = WorldBuilder("open", bounds=((-1, -6), (12, 6)))
    pole = b.add_cylinder("lamp", (6.0, 0.0), 0.05, 4.0, color="black")
    world = b.build()
    env = EvalWorld(world)
    agent.grounder = FixedGrounder("[0.10, 0.05, 0.40, 0.30]")  # sky only
    res = agent.run(env, START, "lamp", HunterSEConfig(), EpisodeConfig())
    assert res.status == "no_valid_depth" and res.episode is None and len(res.groundings) == 2
    agent.grounder = FixedGrounder("[0.40, 0.05, 0.60, 0.35]")  # sky around the thin pole
    res = agent.run(env, START, "lamp", HunterSEConfig(), EpisodeConfig())
    assert res.status == "not_found" and res.episode is None and len(res.groundings) == 1
    assert "supports no target" in res.message
    ind = trial_indicators(res, [pole], world=world)
    assert ind["I"] is False and ind["R"] is False and ind["S"] is True


def test_nearest_entity_uses_the_footprint():
    world, person, box = person_and_box_world()
    got = nearest_entity(world, (4.5, -0.8), targets=[person])
    assert got["id"] == box.id and got["distance_m"] == pytest.approx(0.1, abs=1e-6) and not got["is_target"]
    got = nearest_entity(world, (5.5, 1.5), targets=[person])
    assert got["id"] == person.id and got["distance_m"] == 0.0 and got["is_target"]


def test_navigate_prints_what_it_reached_not_success(tmp_path, capsys):
    """The shipped adapters (grounding from session 21) on realworld trial 3 (office:1001, two people at
    desks): the goal is the desk, not the person at it, and the robot stops there, so R holds and I does
    not. ``--no-refine`` drives the network's own plans (the session-8 adapter made such a run on trial 12)."""
    from dearllava.cli.main import main

    start = "7.7227800434671305,1.000046091812172,-3.008054113560806"
    rc = main(["navigate", "--world", "office:1001", "--query", "person sitting at the desk", f"--start={start}",
               "--no-refine", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    line = next(s for s in out.splitlines() if s.startswith("'person sitting at the desk'"))
    assert ": success" not in line and "NOT the target" in line and "(desk: 'the brown lab desk'" in line
    assert '"I": false, "R": true' in out and rc == 1
    trace = json.loads((tmp_path / "trace.json").read_text())
    assert trace["indicators"]["goal_entity"]["cls"] == "desk" and len(trace["indicators"]["target_ids"]) == 2
