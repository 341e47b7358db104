"""'Not found' by the views' vote (MirrorConfig.not_found_votes): the fusion rule and the shipped adapter on a
real render grounding every view (the script that re-fuses an evaluation's views: tests/cli/test_not_found_votes_script.py)."""

import numpy as np
import pytest

from dearllava.errors import ConfigError
from dearllava.models.grounding.answer import Box, GroundingAnswer
from dearllava.models.grounding.mirror import NO_MIRROR, MirrorConfig, fuse_answers, fuse_views

SIX = {"shift_px": 8, "shift_mirror": True, "fuse": "consensus"}
PERSON = [Box(0.60, 0.20, 0.70, 0.60), Box(0.62, 0.20, 0.72, 0.60), Box(0.61, 0.22, 0.71, 0.62)]
LOST = GroundingAnswer("not_found", None, "not found")


def test_without_votes_the_first_view_decides_and_the_views_are_recorded():
    first = GroundingAnswer("found", PERSON[0], "[0.60, 0.20, 0.70, 0.60]")
    further = [PERSON[1], None, PERSON[2], None, None]
    fused = fuse_answers(first, further, MirrorConfig(**SIX))
    assert fused.box == fuse_views(first, [PERSON[1], PERSON[2]], MirrorConfig(**SIX)).box
    assert fused.views == (PERSON[0], *further)
    assert fuse_answers(LOST, [PERSON[0]] * 5, MirrorConfig(**SIX)).status == "not_found"  # outvoting needs votes


def test_votes_turn_a_lone_box_into_not_found_and_a_lone_miss_into_a_box():
    first = GroundingAnswer("found", PERSON[0], "[0.60, 0.20, 0.70, 0.60]")
    four_missed = fuse_answers(first, [None, None, PERSON[1], None, None], MirrorConfig(**SIX, not_found_votes=4))
    assert four_missed.status == "not_found" and four_missed.box is None
    assert "not found in 4 of 6 views" in four_missed.raw and four_missed.views[0] == PERSON[0]
    three_missed = fuse_answers(first, [None, None, PERSON[1], PERSON[2], None], MirrorConfig(**SIX, not_found_votes=4))
    assert three_missed.found and np.allclose(three_missed.box.as_list(), np.mean([b.as_list() for b in PERSON], 0))
    # the first view missed, three further views agree: their mean, the first found one leading
    found = fuse_answers(LOST, [None, PERSON[0], None, PERSON[1], PERSON[2]], MirrorConfig(**SIX, not_found_votes=4))
    assert found.found and np.allclose(found.box.as_list(), np.mean([b.as_list() for b in PERSON], 0))
    assert found.views[0] is None
    still_lost = fuse_answers(LOST, [None, None, None, PERSON[1], PERSON[2]], MirrorConfig(**SIX, not_found_votes=4))
    assert still_lost.status == "not_found"


@pytest.mark.parametrize("config, bad", [(SIX, 7), (SIX, -1), ({}, 3), ({"enabled": False}, 2)])
def test_more_votes_than_views_is_a_clear_error(config, bad):
    with pytest.raises(ConfigError, match="not_found_votes"):
        MirrorConfig(**config, not_found_votes=bad)
    assert NO_MIRROR.not_found_votes == 0 and MirrorConfig(enabled=False, not_found_votes=1).not_found_votes == 1


def _render():
    from dearllava.eval.evalworld import open_world
    from dearllava.geometry.camera import IPLANNER_SIM_CAMERA
    from dearllava.sim.camera import Renderer
    from dearllava.sim.robot import RobotState

    world = open_world("campus:1000")
    return Renderer(world, IPLANNER_SIM_CAMERA.resized(320, 180)).render(
        RobotState(33.5366, 24.0710, -2.7272).matrix(), 0.0).rgb


def test_shipped_adapter_grounds_every_view_when_the_first_finds_nothing():
    """A first-aid trial's first view (campus:1000): the shipped adapter does not find a "standing person" in
    the view itself, where the injured person lies, but one of the five further views boxes the person. The
    first view alone says "not found"; with votes every view is grounded and the count decides."""
    from dearllava.agent.checkpoints import resolve_checkpoints
    from dearllava.models.grounding.pipeline import load_grounder

    rgb, query = _render(), "standing person"
    g = load_grounder(resolve_checkpoints(None)[1])
    g.mirror = MirrorConfig(**SIX)
    alone = g.ground(rgb, query)
    assert alone.status == "not_found" and alone.views == ()  # the further views were not grounded
    g.mirror = MirrorConfig(**SIX, not_found_votes=6)
    every = g.ground(rgb, query)
    assert len(every.views) == 6 and every.views[0] is None
    boxes = [b for b in every.views if b is not None]
    assert len(boxes) == 1 and every.found and every.box == boxes[0]  # fewer than 6 views missed it
    g.mirror = MirrorConfig(**SIX, not_found_votes=5)
    assert g.ground(rgb, query).status == "not_found"  # 5 of 6 views missed it
    # the injured person is found by all six views: no vote count says "not found"
    g.mirror = MirrorConfig(**SIX, not_found_votes=1)
    injured = g.ground(rgb, "injured person")
    assert injured.found and all(b is not None for b in injured.views)
