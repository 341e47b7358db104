"""World model, occupancy grid and the procedural generators."""

import numpy as np
import pytest

from dearllava.errors import WorldError
from dearllava.sim.freespace import clearance_map, navigable_mask, sample_free_points
from dearllava.sim.generators import build_world, list_worlds
from dearllava.sim.world import WaypointLoop, WorldBuilder, boxes_world

FAMILIES = ["indoor", "forest", "office", "campus", "warehouse", "maze"]


def test_occupancy_of_a_box_matches_its_footprint():
    # box x in [4.0, 6.0], y in [4.5, 5.5] (not on cell borders at 0.1 m: shift by 0.05)
    w = boxes_world([(5.05, 5.05, 2.0, 1.0, 1.0)], ((0, 0), (10, 10)))
    g = w.occupancy(resolution=0.1)
    assert g.occupied.shape == (100, 100)
    assert np.allclose(g.origin, [0, 0])
    ii, jj = np.nonzero(g.occupied)
    assert (ii.min(), ii.max(), jj.min(), jj.max()) == (40, 60, 45, 55)  # x first, conservative edges
    assert g.is_occupied(np.array([[5.0, 5.0], [1.0, 1.0], [-1.0, 5.0]])).tolist() == [True, False, True]


def test_height_band_and_overhang():
    b = WorldBuilder("t", ((0, 0), (6, 6)))
    b.add_box("box", (1.05, 1.05), (0.5, 0.5, 0.05))  # too low for the band
    from dearllava.sim import primitives as prim
    b.add_mesh("desk", prim.table((4.05, 4.05), (1.6, 0.8, 0.75)))
    w = b.build()
    g = w.occupancy(resolution=0.05, z_min=0.1, z_max=1.5)
    assert not g.is_occupied(np.array([[1.05, 1.05]]))[0]
    # the table top (not only the legs) occupies its whole footprint: overhang is seen
    assert g.is_occupied(np.array([[4.05, 4.05], [4.8, 4.4], [3.3, 3.7]])).all()
    assert g.occupied.sum() * 0.05**2 == pytest.approx(1.6 * 0.8, rel=0.15)
    # below the top only the legs are obstacles
    low = w.occupancy(resolution=0.05, z_min=0.1, z_max=0.6)
    assert not low.is_occupied(np.array([[4.05, 4.05]]))[0]
    assert 0 < low.occupied.sum() < 30


def test_pedestrian_moves_along_loop_and_enters_occupancy_at_time():
    b = WorldBuilder("t", ((0, 0), (10, 10)))
    p = b.add_person((0, 0), motion=WaypointLoop([(2, 5), (8, 5)], speed=1.0))
    w = b.build()
    assert p.dynamic and w.dynamic_entities == [p]
    x0, y0, yaw0 = p.motion.pose_at(0.0)
    x3, _, _ = p.motion.pose_at(3.0)
    x8, _, yaw8 = p.motion.pose_at(8.0)  # 6 m out, 2 m back
    assert (x0, y0, yaw0) == (2.0, 5.0, 0.0) and x3 == pytest.approx(5.0) and x8 == pytest.approx(6.0)
    assert yaw8 == pytest.approx(np.pi)
    assert not w.occupancy(0.1).occupied.any()  # static grid ignores walkers
    g = w.occupancy(0.1, time_s=3.0)
    assert g.is_occupied(np.array([[5.0, 5.0]]))[0] and not g.is_occupied(np.array([[2.0, 5.0]]))[0]
    assert w.pedestrian_discs(3.0)[0, :2] == pytest.approx([5.0, 5.0])
    assert p.mesh_at(3.0).bounds[1, 2] == pytest.approx(1.75, abs=0.01)


def test_people_sizes_match_pose():
    from dearllava.sim.primitives import person
    stand, sit, lie = person("standing").extents, person("sitting").extents, person("lying").extents
    assert stand[2] == pytest.approx(1.75, abs=0.01)
    assert 1.1 < sit[2] < 1.4
    assert 0.2 < lie[2] < 0.35 and 1.6 < lie[0] < 1.8


def test_registry_and_bad_specs():
    assert set(FAMILIES) <= set(list_worlds())
    with pytest.raises(WorldError, match="unknown world family"):
        build_world("moon:1")
    with pytest.raises(WorldError, match="integer"):
        build_world("indoor:x")
    assert build_world("maze", seed=2).name == "maze:2"


@pytest.mark.parametrize("family", FAMILIES)
def test_generator_deterministic_connected_and_semantic(family):
    a, a2, b = build_world(f"{family}:1"), build_world(f"{family}:1"), build_world(f"{family}:2")
    sig = lambda w: [(e.cls, e.description, tuple(np.round(e.mesh.bounds.ravel(), 6))) for e in w.entities]
    assert sig(a) == sig(a2)
    assert sig(a) != sig(b)
    size = a.bounds[1] - a.bounds[0]
    assert (size >= 12).all() and size.max() >= 18 and (size <= 45).all()
    assert 10 <= len(a.entities) <= 400
    people = a.of_class("person")
    assert len(people) >= 2 and all(p.description for p in people)
    assert {p.attributes["pose"] for p in people} >= {"standing", "lying"}
    assert all(e.mesh.is_watertight or e.cls in ("desk", "chair", "shelf", "rack", "tree", "bench", "person")
               for e in a.entities)
    # free space: the largest clearance component holds nearly all the free space
    mask, grid = navigable_mask(a, clearance=0.45, resolution=0.1)
    free = clearance_map(grid) > 0.45
    assert mask.sum() >= 0.9 * free.sum() and mask.sum() * 0.01 > 40.0
    pts = sample_free_points(a, 20, np.random.default_rng(0), clearance=0.45)
    assert not grid.is_occupied(pts).any()


def test_people_variety_in_semantic_worlds():
    for family in ("indoor", "office", "campus"):
        w = build_world(f"{family}:0")
        poses = {p.attributes["pose"] for p in w.of_class("person")}
        assert len(w.of_class("person")) >= 3 and "lying" in poses, family
        assert any(p.dynamic for p in w.of_class("person"))
    indoor = build_world("indoor:0")
    assert any("sitting at the desk" in p.description for p in indoor.of_class("person"))
    campus = build_world("campus:0")
    assert any("lying next to the bench" in p.description for p in campus.of_class("person"))
    assert any(e.cls == "box" and e.attributes.get("color") in e.description for e in indoor.entities)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_office_obstacle_density_is_about_45_percent(seed):
    w = build_world(f"office:{seed}")
    density = w.occupancy(resolution=0.05).occupied.mean()
    assert density == pytest.approx(0.45, abs=0.07)
    # narrow corridors: typical free-space clearance is small
    grid = w.occupancy(resolution=0.05)
    clear = clearance_map(grid)[~grid.occupied]
    assert np.median(clear) < 0.7


def test_costmap_through_costmap_package():
    w = build_world("maze:0")
    cm = w.costmap()
    assert cm.cost.shape[0] == int(np.ceil((w.bounds[1, 0] - w.bounds[0, 0] + 2.0) / 0.05 - 1e-9))
    assert np.allclose(cm.origin, w.bounds[0] - 1.0)
    wall_xy = np.array([[w.bounds[0, 0] + 0.02, (w.bounds[0, 1] + w.bounds[1, 1]) / 2]])  # outer wall
    assert cm.value_at(wall_xy)[0] > 0.5
    assert cm.esdf.min() < 0 < cm.esdf.max()
