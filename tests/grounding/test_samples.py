import numpy as np
import pytest

from dearllava.data.grounding import GroundingDataset, GroundingSampleWriter
from dearllava.geometry.camera import IPLANNER_SIM_CAMERA
from dearllava.sim.grounding_samples import (
    GroundingCollectConfig,
    ViewSampler,
    collect_world_samples,
    entity_visibility,
    mask_box,
)
from dearllava.sim.world import WorldBuilder


def first_aid_world():
    b = WorldBuilder("first-aid", bounds=((0, 0), (12, 12)))
    for p0, p1 in (((0, 0), (12, 0)), ((0, 12), (12, 12)), ((0, 0), (0, 12)), ((12, 0), (12, 12))):
        b.add_wall(p0, p1)
    b.add_box("bench", (6, 8), (1.6, 0.5, 0.45), color="brown")
    injured = b.add_person((6, 7.2), pose="lying", color="red",
                           attributes={"injured": True, "relation": "next to the bench"})
    b.add_person((3, 5), pose="standing", color="blue")
    b.add_person((9, 5), pose="standing", color="blue")
    return b.build(), injured


def test_mask_box_uses_pixel_edges():
    m = np.zeros((6, 8), bool)
    m[2:4, 3:6] = True
    assert mask_box(m) == (3, 2, 6, 4)
    assert mask_box(np.zeros((3, 3), bool)) is None


def test_view_sampler_sees_the_target_and_box_matches_mask():
    world, injured = first_aid_world()
    cam = IPLANNER_SIM_CAMERA.resized(160, 90)
    sampler = ViewSampler(world, cam)
    got = sampler.sample(injured, np.random.default_rng(0))
    assert got is not None
    T, frame, vis = got
    mask = frame.instance == injured.id
    assert vis.pixels == mask.sum() > 0 and vis.box_px == mask_box(mask)
    assert vis.visible_fraction >= 0.5
    # looking away from the target: not visible
    T_away = T.copy()
    T_away[:3, :3] = T[:3, :3] @ np.diag([-1.0, -1.0, 1.0])
    frame2 = sampler.renderer.render(T_away)
    v2 = entity_visibility(injured, frame2.instance, cam, T_away @ sampler.T_base_camera)
    assert v2.pixels == 0 and not sampler.rule.ok(v2, cam)


def test_collected_samples_are_consistent(tmp_path):
    world, injured = first_aid_world()
    cfg = GroundingCollectConfig(views_per_world=4, width=160, height=90, negative_fraction=1.0)
    w = GroundingSampleWriter(tmp_path)
    counts = collect_world_samples(world, w, np.random.default_rng(1), cfg, "first-aid:0")
    w.finish()
    ds = GroundingDataset(tmp_path)
    assert counts["views"] == 4 and len(ds) == counts["positives"] + counts["negatives"]
    assert counts["negatives"] >= 1
    for i in range(len(ds)):
        item = ds[i]
        assert item["rgb"].shape == (90, 160, 3)
        s = item["sample"]
        if s.box is None:
            continue
        # the box is the bbox of the target's visible pixels (re-render the view to check)
        from dearllava.geometry.frames import pose7_to_matrix

        frame = ViewSampler(world, cfg.camera()).renderer.render(pose7_to_matrix(s.odom), s.time_s)
        x1, y1, x2, y2 = mask_box(frame.instance == s.entity_id)
        assert s.box == pytest.approx([x1 / 160, y1 / 90, x2 / 160, y2 / 90], abs=1e-4)
        if "injured" in s.query or "casualty" in s.query:
            assert s.entity_id == injured.id


def _relation_share(tmp_path, relation_weight):
    """The share of the injured person's samples whose query names its place."""
    world, injured = first_aid_world()
    cfg = GroundingCollectConfig(views_per_world=30, width=160, height=90, negative_fraction=0.0,
                                 paraphrase_prob=0.0, relation_weight=relation_weight)
    w = GroundingSampleWriter(tmp_path)
    collect_world_samples(world, w, np.random.default_rng(3), cfg, "first-aid:0")
    w.finish()
    ds = GroundingDataset(tmp_path)
    queries = [s.query for s in (ds[i]["sample"] for i in range(len(ds))) if s.entity_id == injured.id]
    assert len(queries) >= 10
    return sum("next to the bench" in q for q in queries) / len(queries)


def test_relation_weight_draws_more_queries_that_name_a_place(tmp_path):
    plain = _relation_share(tmp_path / "plain", 1.0)
    weighted = _relation_share(tmp_path / "weighted", 8.0)
    assert weighted > plain + 0.2 and weighted > 0.5
    with pytest.raises(Exception, match="weights must be > 0"):
        GroundingCollectConfig(relation_weight=0.0)


def test_mesh_colours_render_the_same_samples_with_people_in_skin_and_clothes(tmp_path):
    world, _ = first_aid_world()
    rgb = {}
    for flag in (False, True):
        cfg = GroundingCollectConfig(views_per_world=3, width=160, height=90, mesh_colours=flag)
        assert cfg.to_dict()["mesh_colours"] is flag  # recorded in the folder's meta
        w = GroundingSampleWriter(tmp_path / str(flag))
        collect_world_samples(world, w, np.random.default_rng(5), cfg, "first-aid:0")
        w.finish()
        ds = GroundingDataset(tmp_path / str(flag))
        rgb[flag] = [(ds[i]["sample"], ds[i]["rgb"]) for i in range(len(ds))]
    assert [s.query for s, _ in rgb[False]] == [s.query for s, _ in rgb[True]]  # the same views and queries
    changed = 0
    for (s, flat), (_, detail) in zip(rgb[False], rgb[True], strict=True):
        from dearllava.geometry.frames import pose7_to_matrix

        frame = ViewSampler(world, GroundingCollectConfig(width=160, height=90).camera()).renderer.render(
            pose7_to_matrix(s.odom), s.time_s)
        people = np.isin(frame.instance, [e.id for e in world.entities if e.cls == "person"])
        np.testing.assert_array_equal(flat[~people], detail[~people])
        changed += int((flat[people] != detail[people]).any(axis=-1).sum())
    assert changed > 10
