import pytest

from dearllava.eval.suites import SUITES
from dearllava.eval.suites_realworld import (
    FIRST_AID,
    UseCase,
    realworld_trials,
    summary_table,
    table_markdown,
)


def test_registered():
    assert "realworld" in SUITES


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
