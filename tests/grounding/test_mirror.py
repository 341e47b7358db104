"""Test-time mirroring (models.grounding.mirror): the mirrored query, view and box, the fusion, and the
shipped adapter on a real render with the mirror on."""

import numpy as np
import pytest

from dearllava.errors import ConfigError
from dearllava.models.grounding.answer import Box, GroundingAnswer
from dearllava.models.grounding.mirror import (
    NO_MIRROR,
    MirrorConfig,
    fuse_views,
    mirror_box,
    mirror_query,
    mirror_view,
)


@pytest.mark.parametrize("query, mirrored", [
    ("the chair on the left", "the chair on the right"),
    ("Left box next to the right shelf", "Right box next to the left shelf"),
    ("the leftmost person", "the rightmost person"),
    ("person sitting at the desk", "person sitting at the desk"),
    ("the bright lamp", "the bright lamp"),  # "bright" is not "right"
])
def test_mirrored_query_swaps_the_sides_only(query, mirrored):
    assert mirror_query(query) == mirrored
    assert mirror_query(mirrored) == query


def test_mirrored_box_and_view_agree():
    rgb = np.zeros((180, 320, 3), np.uint8)
    rgb[50:90, 20:60] = 255  # a square near the left edge
    box = Box.from_pixels(20, 50, 60, 90, 320, 180)
    seen = mirror_view(rgb)
    rows, cols = np.nonzero(seen[..., 0])
    seen_box = Box.from_pixels(cols.min(), rows.min(), cols.max() + 1, rows.max() + 1, 320, 180)
    assert np.allclose(mirror_box(box).as_list(), seen_box.as_list())
    assert np.allclose(mirror_box(mirror_box(box)).as_list(), box.as_list())
    assert seen.flags["C_CONTIGUOUS"]


def _found(box):
    return GroundingAnswer("found", box, str(box.as_list()))


def test_agreeing_boxes_are_averaged_and_others_keep_the_first():
    first = _found(Box(0.40, 0.30, 0.50, 0.60))
    near = _found(mirror_box(Box(0.42, 0.30, 0.52, 0.62)))  # as the mirrored view answers it
    fused = fuse_views(first, [mirror_box(near.box)], MirrorConfig(min_agreement=0.2))
    assert np.allclose(fused.box.as_list(), [0.41, 0.30, 0.51, 0.61]) and fused.found
    far = _found(mirror_box(Box(0.80, 0.30, 0.90, 0.60)))  # another object
    assert fuse_views(first, [mirror_box(far.box)], MirrorConfig()) is first
    assert fuse_views(first, [], MirrorConfig()) is first  # the mirror found nothing
    lost = GroundingAnswer("not_found", None, "not found")
    assert fuse_views(lost, [mirror_box(near.box)], MirrorConfig()) is lost  # the view alone decides "not found"


@pytest.mark.parametrize("bad", [-0.1, 1.5])
def test_bad_agreement_is_a_clear_error(bad):
    with pytest.raises(ConfigError, match="min_agreement"):
        MirrorConfig(min_agreement=bad)


def test_shipped_adapter_with_the_mirror_averages_its_two_answers():
    """A first-aid trial's first view (campus:1002, the injured person; the realworld suite's third) and the
    shipped grounding adapter: with the mirror on, the box is the mean of the view's box and the mirrored
    view's box mirrored back. The view is one where the two answers differ, so the mean is not either one."""
    from dearllava.agent.checkpoints import resolve_checkpoints
    from dearllava.eval.evalworld import open_world
    from dearllava.geometry.camera import IPLANNER_SIM_CAMERA
    from dearllava.models.grounding.answer import iou
    from dearllava.models.grounding.pipeline import load_grounder
    from dearllava.sim.camera import Renderer
    from dearllava.sim.robot import RobotState

    world = open_world("campus:1002")
    start = RobotState(15.2964, 13.9763, -1.0801)  # the realworld suite's third first-aid trial
    rgb = Renderer(world, IPLANNER_SIM_CAMERA.resized(320, 180)).render(start.matrix(), 0.0).rgb
    query = "injured person"
    _, grounding_dir = resolve_checkpoints(None)
    g = load_grounder(grounding_dir)
    assert g.mirror == NO_MIRROR
    one = g.ground(rgb, query)
    mirrored = g.ground(mirror_view(rgb), mirror_query(query))
    assert one.found and mirrored.found
    back = mirror_box(mirrored.box)
    assert iou(one.box, back) > 0.5  # the two draws agree on the person
    g.mirror = MirrorConfig()
    both = g.ground(rgb, query)
    assert np.allclose(both.box.as_list(), 0.5 * (np.array(one.box.as_list()) + np.array(back.as_list())))
    assert both.box != one.box and both.box != back


def test_shifted_views_map_back_and_every_agreeing_box_is_averaged():
    from dearllava.models.grounding.mirror import shift_view, unshift_box

    rgb = np.zeros((180, 320, 3), np.uint8)
    rgb[50:90, 100:140] = 200
    for k in (8, -8):
        moved = shift_view(rgb, k)
        cols = np.nonzero(moved[70, :, 0])[0]
        assert (cols.min(), cols.max()) == (100 + k, 139 + k)
        seen = Box.from_pixels(cols.min(), 50, cols.max() + 1, 90, 320, 180)
        assert np.allclose(unshift_box(seen, k, 320).as_list(), Box.from_pixels(100, 50, 140, 90, 320, 180).as_list())
    assert unshift_box(Box(0.0, 0.2, 0.02, 0.4), 8, 320) is None  # shifted out of the view
    first = _found(Box(0.40, 0.30, 0.50, 0.60))
    fused = fuse_views(first, [Box(0.42, 0.30, 0.52, 0.60), Box(0.44, 0.30, 0.54, 0.60), Box(0.9, 0.1, 0.95, 0.2)],
                       MirrorConfig(shift_px=8))
    assert np.allclose(fused.box.as_list(), [0.42, 0.30, 0.52, 0.60])  # the far box is left out
    with pytest.raises(ConfigError, match="shift_px"):
        MirrorConfig(shift_px=-2)


def test_consensus_lets_the_further_views_outvote_a_first_box_on_another_object():
    desk = Box(0.10, 0.50, 0.40, 0.90)  # the first view boxed the desk
    person = [Box(0.60, 0.20, 0.70, 0.60), Box(0.62, 0.20, 0.72, 0.60), Box(0.61, 0.22, 0.71, 0.62)]
    first = _found(desk)
    assert fuse_views(first, person, MirrorConfig(shift_px=8)) is first  # "first": nothing agrees with the desk
    fused = fuse_views(first, person, MirrorConfig(shift_px=8, fuse="consensus"))
    assert fused.found and np.allclose(fused.box.as_list(), [0.61, 0.20 + 0.02 / 3, 0.71, 0.60 + 0.02 / 3])
    # a tie keeps the first view's box: one further view agrees with it, one with another object
    tie = fuse_views(first, [Box(0.12, 0.50, 0.42, 0.90), person[0]], MirrorConfig(fuse="consensus"))
    assert np.allclose(tie.box.as_list(), [0.11, 0.50, 0.41, 0.90])
    # no agreement at all: the first answer as it is, in either rule
    assert fuse_views(first, [person[0]], MirrorConfig(fuse="consensus")) is first
    with pytest.raises(ConfigError, match="fuse"):
        MirrorConfig(fuse="vote")


def test_six_views_are_the_view_and_its_mirror_each_shifted():
    assert MirrorConfig(shift_px=8).looks() == [(True, 0), (False, 8), (False, -8)]
    assert MirrorConfig(shift_px=8, shift_mirror=True).looks() == [(True, 0), (False, 8), (False, -8), (True, 8),
                                                                    (True, -8)]
    assert MirrorConfig(enabled=False, shift_px=8, shift_mirror=True).looks() == [(False, 8), (False, -8)]
    assert NO_MIRROR.looks() == []


def test_shipped_adapter_answers_for_a_shifted_mirror_map_back_to_the_view():
    """The same real render: the answer for the mirrored view shifted 8 px, mapped back, is the box the
    six-view grounder averages in (each further view is grounded on its own, so it can be replayed)."""
    from dearllava.agent.checkpoints import resolve_checkpoints
    from dearllava.eval.evalworld import open_world
    from dearllava.geometry.camera import IPLANNER_SIM_CAMERA
    from dearllava.models.grounding.answer import iou
    from dearllava.models.grounding.mirror import shift_view, unshift_box
    from dearllava.models.grounding.pipeline import load_grounder
    from dearllava.sim.camera import Renderer
    from dearllava.sim.robot import RobotState

    world = open_world("campus:1000")
    rgb = Renderer(world, IPLANNER_SIM_CAMERA.resized(320, 180)).render(
        RobotState(33.5366, 24.0710, -2.7272).matrix(), 0.0).rgb
    query = "injured person"
    g = load_grounder(resolve_checkpoints(None)[1])
    boxes = []
    for mirrored, k in [(False, 0)] + MirrorConfig(shift_px=8, shift_mirror=True).looks():
        view = mirror_view(rgb) if mirrored else rgb
        a = g.ground(shift_view(view, k) if k else view, mirror_query(query) if mirrored else query)
        assert a.found
        b = unshift_box(a.box, k, 320) if k else a.box
        boxes.append(mirror_box(b) if mirrored else b)
    assert all(iou(boxes[0], b) > 0.3 for b in boxes)  # every view finds the same person
    g.mirror = MirrorConfig(shift_px=8, shift_mirror=True, fuse="consensus")
    six = g.ground(rgb, query)
    assert np.allclose(six.box.as_list(), np.mean([b.as_list() for b in boxes], axis=0), atol=1e-6)
