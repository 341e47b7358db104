import numpy as np
import pytest

from dearllava.errors import GroundingError
from dearllava.geometry.camera import PinholeCamera
from dearllava.geometry.frames import camera_mount, invert_transform, se2_to_matrix, transform_points
from dearllava.models.grounding.answer import Box
from dearllava.models.grounding.projection import (
    EARLIER_DEPTH_MODE,
    ProjectionConfig,
    project_box,
    window_median_depth,
)

CAM = PinholeCamera(64, 48, 50.0, 50.0, 31.5, 23.5)


def _box_around(u, v, half=3):
    return Box.from_pixels(u - half, v - half, u + half + 1, v + half + 1, CAM.width, CAM.height)


def test_known_pixel_and_depth_give_known_world_point():
    T_base_camera = camera_mount(1.0, 0.0)  # level camera 1 m above the floor
    T_world_base = se2_to_matrix(2.0, -1.0, np.pi / 2)  # robot at (2, -1) facing +y
    u, v, d = 41, 13, 4.0
    depth = np.full((CAM.height, CAM.width), 4.0, dtype=np.float32)
    goal = project_box(_box_around(u, v), depth, CAM, T_world_base, T_base_camera)
    assert goal.pixel == pytest.approx((u, v))
    x_cam = (u - CAM.cx) / CAM.fx * d  # right
    y_cam = (v - CAM.cy) / CAM.fy * d  # down
    np.testing.assert_allclose(goal.goal_camera, [x_cam, y_cam, d], atol=1e-9)
    # base: forward = d, left = -x_cam, up = 1 - y_cam; robot faces +y so world = (2 + x_cam, -1 + d)
    np.testing.assert_allclose(goal.goal_world, [2.0 + x_cam, -1.0 + d, 1.0 - y_cam], atol=1e-9)
    # and the goal re-expressed in the base frame is forward/left as expected
    g_base = transform_points(invert_transform(T_world_base), goal.goal_world[None])[0]
    np.testing.assert_allclose(g_base, [d, -x_cam, 1.0 - y_cam], atol=1e-9)


def test_median_window_ignores_nan_and_zero():
    depth = np.full((CAM.height, CAM.width), 3.0, dtype=np.float32)
    depth[20:28, 28:36] = np.nan
    depth[22:26, 30:34] = 0.0
    depth[23, 31] = 5.0  # the centroid pixel itself is an outlier; the median is robust to it
    depth[27, 35] = 2.0
    depth[24, 32] = 2.0
    d, n = window_median_depth(depth, 31.5, 23.5, ProjectionConfig(window_half_px=4, min_valid_px=3))
    # 9x9 window around (32, 24) = rows 20..28, cols 28..36: valid = the border outside the NaN block + 3 values
    assert np.isfinite(d)
    assert d == pytest.approx(3.0)
    assert n == 9 * 9 - 8 * 8 + 3


def test_no_valid_depth_raises_grounding_error_not_origin():
    depth = np.zeros((CAM.height, CAM.width), dtype=np.float32)
    depth[:, :] = np.nan
    with pytest.raises(GroundingError, match="no valid depth"):
        project_box(_box_around(30, 20), depth, CAM, np.eye(4), camera_mount(0.5, 0.0))


def test_window_is_clipped_to_the_box():
    depth = np.full((CAM.height, CAM.width), 10.0, dtype=np.float32)  # background
    depth[20:23, 30:33] = 2.0  # a small target exactly covered by the box
    box = Box.from_pixels(30, 20, 33, 23, CAM.width, CAM.height)
    goal = project_box(box, depth, CAM, np.eye(4), camera_mount(0.5, 0.0), ProjectionConfig(window_half_px=6))
    assert goal.depth_m == pytest.approx(2.0)
    assert goal.num_valid == 9


def test_wrong_depth_shape_is_a_clear_error():
    with pytest.raises(GroundingError, match="does not match the camera"):
        project_box(_box_around(30, 20), np.ones((10, 10)), CAM, np.eye(4), np.eye(4))


# ---------------------------------------------------------------- depth-mode rule on real ray-cast renders
from dearllava.errors import ConfigError, TargetNotFoundError

SIM_CAM = PinholeCamera(320, 180, 102.735, 102.735, 160.0, 90.0)  # the episode camera at half size


def _render(world, x=0.0, y=0.0, yaw=0.0):
    from dearllava.sim.camera import Renderer

    r = Renderer(world, SIM_CAM, camera_mount(0.5, 0.0))
    T = se2_to_matrix(x, y, yaw)
    return r.render(T, 0.0), T, r.T_base_camera


def _person_before_wall():
    """A person sitting in profile 3 m ahead of the camera, a wall 1.5 m behind them (x = 4.5)."""
    from dearllava.sim.world import WorldBuilder

    b = WorldBuilder("wall", bounds=((-1, -4), (6, 4)))
    wall = b.add_wall((4.5, -4.0), (4.5, 4.0))
    person = b.add_person((3.0, 0.0), yaw=np.pi / 2, pose="sitting", color="red")
    return b.build(), wall, person


def test_depth_mode_lands_on_the_person_where_the_centre_window_hits_the_wall():
    from dearllava.agent.indicators import true_box

    world, wall, person = _person_before_wall()
    frame, T, T_bc = _render(world)
    box = true_box(frame.instance, person.id)  # the person's exact box
    u, v = box.centroid_pixels(SIM_CAM.width, SIM_CAM.height)
    # in profile a sitting person is an L: the box centre lies in front of the chest, on the wall behind
    assert frame.instance[round(v), round(u)] == wall.id
    target = person.position_at(0.0)
    centre = project_box(box, frame.depth, SIM_CAM, T, T_bc, ProjectionConfig(rule="centre_window"))
    assert centre.rule == "centre_window"
    assert centre.goal_world[0] == pytest.approx(4.5 - 0.075, abs=0.02)  # the wall's front face
    assert np.linalg.norm(centre.goal_world - target) > 1.2
    mode = project_box(box, frame.depth, SIM_CAM, T, T_bc, ProjectionConfig(rule="depth_mode"))
    assert mode.rule == "depth_mode" and mode.mode_share > 0.3
    person_depths = frame.depth[frame.instance == person.id]
    assert person_depths.min() <= mode.depth_m <= person_depths.max()
    assert np.linalg.norm(mode.goal_world[:2] - target[:2]) < 0.35
    # the default rule is the depth mode
    default = project_box(box, frame.depth, SIM_CAM, T, T_bc)
    np.testing.assert_allclose(default.goal_world, mode.goal_world)


def test_depth_mode_passes_over_a_small_occluder_in_front():
    from dearllava.agent.indicators import true_box
    from dearllava.sim.world import WorldBuilder

    b = WorldBuilder("occluder", bounds=((-1, -4), (8, 4)))
    crate = b.add_box("box", (5.0, 0.0), (0.8, 0.8, 0.8), color="purple")
    small = b.add_box("box", (3.5, -0.3), (0.4, 0.5, 0.45), color="yellow")  # before the crate's lower corner
    world = b.build()
    frame, T, T_bc = _render(world)
    box = true_box(frame.instance, crate.id)
    x1, y1, x2, y2 = (round(c) for c in box.to_pixels(SIM_CAM.width, SIM_CAM.height))
    in_front = frame.instance[y1:y2, x1:x2] == small.id
    assert 0.15 < in_front.mean() < 0.3 and in_front.any(axis=1).mean() < 0.6  # a band, a fifth of the box
    got = project_box(box, frame.depth, SIM_CAM, T, T_bc)
    assert got.goal_world[0] == pytest.approx(4.6, abs=0.05)  # the crate's front face, not the small box (3.3 m)
    assert np.linalg.norm(got.goal_world[:2] - crate.position_at(0.0)[:2]) < 0.5
    # the plain nearest mode above the share (no ratio, no cover) would take the small box
    nearest = project_box(box, frame.depth, SIM_CAM, T, T_bc, ProjectionConfig(min_mode_ratio=0, min_mode_cover=0))
    assert nearest.goal_world[0] == pytest.approx(3.3, abs=0.05)


def _open_world_with_pole():
    from dearllava.sim.world import WorldBuilder

    b = WorldBuilder("open", bounds=((-1, -6), (12, 6)))
    pole = b.add_cylinder("lamp", (6.0, 0.0), 0.05, 4.0, color="black")
    return b.build(), pole


def test_box_on_the_sky_is_not_found_with_both_rules():
    world, _ = _open_world_with_pole()
    frame, T, T_bc = _render(world)
    sky = Box(0.10, 0.05, 0.40, 0.30)  # above the horizon, left of the pole: no ray hits anything
    assert not (frame.depth[9:54, 32:128] > 0).any()
    for rule in ("depth_mode", "centre_window"):
        with pytest.raises(TargetNotFoundError, match="no valid depth") as exc:
            project_box(sky, frame.depth, SIM_CAM, T, T_bc, ProjectionConfig(rule=rule))
        assert exc.value.reason == "no_valid_depth"


def test_box_whose_depth_holds_no_target_is_not_found():
    world, pole = _open_world_with_pole()
    frame, T, T_bc = _render(world)
    # a wide box on the sky around the thin pole: valid depth, but far too few pixels for a target
    box = Box(0.40, 0.05, 0.60, 0.35)
    x1, y1, x2, y2 = (round(c) for c in box.to_pixels(SIM_CAM.width, SIM_CAM.height))
    pole_px = int((frame.instance[y1:y2, x1:x2] == pole.id).sum())
    assert 3 <= pole_px < 0.15 * (x2 - x1) * (y2 - y1)
    with pytest.raises(TargetNotFoundError, match="supports no target") as exc:
        project_box(box, frame.depth, SIM_CAM, T, T_bc)
    assert exc.value.reason == "no_depth_mode"
    # the earlier rule takes whatever the centre window holds: the pole
    g = project_box(box, frame.depth, SIM_CAM, T, T_bc, ProjectionConfig(rule="centre_window"))
    assert g.goal_world[0] == pytest.approx(5.95, abs=0.1)


def test_tiny_box_falls_back_to_the_centre_window():
    depth = np.full((CAM.height, CAM.width), 3.0, dtype=np.float32)
    box = Box.from_pixels(30, 20, 33, 23, CAM.width, CAM.height)  # 9 pixels < min_mode_box_px
    g = project_box(box, depth, CAM, np.eye(4), camera_mount(0.5, 0.0))
    assert g.rule == "centre_window_fallback" and g.depth_m == pytest.approx(3.0)


def test_projection_config_is_checked():
    with pytest.raises(ConfigError, match="unknown projection rule"):
        ProjectionConfig(rule="median")
    with pytest.raises(ConfigError):
        ProjectionConfig(min_mode_share=0.0)
    assert ProjectionConfig().rule == "depth_mode"


def test_stand_off_moves_the_goal_towards_the_robot_and_keeps_the_point_on_the_target():
    from dearllava.models.grounding.projection import ProjectedGoal, stand_off

    g = ProjectedGoal(np.array([4.0, 3.0, 0.4]), np.zeros(3), (0.0, 0.0), 5.0, 10)
    s = stand_off(g, (1.0, -1.0), 0.5)  # the target 5 m away along (0.6, 0.8)
    assert np.allclose(s.goal_world, [4.0 - 0.3, 3.0 - 0.4, 0.4])  # height kept
    assert np.allclose(s.target_world, g.goal_world) and np.allclose(s.target_point, g.goal_world)
    assert g.target_world is None and np.allclose(g.target_point, g.goal_world)  # the input is unchanged
    # again from the stood-off goal: measured from the point on the target, not compounded
    assert np.allclose(stand_off(s, (1.0, -1.0), 0.5).goal_world, s.goal_world)
    assert np.allclose(stand_off(g, (3.9, 3.0), 0.5).goal_world, [3.9, 3.0, 0.4])  # never past the robot
    assert stand_off(g, (1.0, -1.0), 0.0) is g
    with pytest.raises(ConfigError):
        stand_off(g, (1.0, -1.0), -0.1)


def _person_behind_a_desk():
    """A person sitting 4.3 m ahead, facing the camera, behind a desk at 2.9 m (its top a band across the
    person's box, one side panel down the box's side) and before a wall at 6 m: the desk's two parts
    reach every column and two thirds of the rows of the person's box."""
    from dearllava.sim.world import WorldBuilder

    b = WorldBuilder("desk", bounds=((-1, -4), (7, 4)))
    b.add_wall((6.0, -4.0), (6.0, 4.0))
    person = b.add_person((4.3, 0.0), yaw=np.pi, pose="sitting", color="orange")
    top = b.add_box("desk", (2.9, 0.0), (0.7, 1.6, 0.08), z0=0.70, color="white")
    panel = b.add_box("desk", (2.9, 0.12), (0.6, 0.08, 0.70), color="white")
    return b.build(), person, (top.id, panel.id)


def test_a_desk_panel_does_not_span_the_box_when_lines_must_hold_a_share():
    from dearllava.agent.indicators import true_box

    world, person, desk_ids = _person_behind_a_desk()
    frame, T, T_bc = _render(world)
    box = true_box(frame.instance, person.id)
    x1, y1, x2, y2 = (round(c) for c in box.to_pixels(SIM_CAM.width, SIM_CAM.height))
    desk = np.isin(frame.instance[y1:y2, x1:x2], desk_ids)
    assert desk.any(axis=0).all() and desk.any(axis=1).mean() > 0.6  # one pixel per line: it "spans" the box
    target = person.position_at(0.0)
    earlier = project_box(box, frame.depth, SIM_CAM, T, T_bc, EARLIER_DEPTH_MODE)  # one pixel a line: the desk
    assert earlier.depth_m == pytest.approx(2.6, abs=0.05) and np.linalg.norm(earlier.goal_world[:2] - target[:2]) > 1.3
    shared = ProjectionConfig(mode_line_share=0.25, mode_fallback="widest")
    got = project_box(box, frame.depth, SIM_CAM, T, T_bc, shared)
    person_depths = frame.depth[frame.instance == person.id]
    assert person_depths.min() <= got.depth_m <= person_depths.max()
    assert np.linalg.norm(got.goal_world[:2] - target[:2]) < 0.35
    # the line share alone: no mode reaches the cover, and the nearest one (the desk) is taken as before
    alone = project_box(box, frame.depth, SIM_CAM, T, T_bc, ProjectionConfig(mode_line_share=0.25, mode_fallback="nearest"))
    assert alone.depth_m == pytest.approx(earlier.depth_m)
    # the default's share (0.05, chosen on the selection set) still lets a desk top four rows deep span the box
    default = project_box(box, frame.depth, SIM_CAM, T, T_bc)
    assert default.depth_m == pytest.approx(earlier.depth_m)


def test_projection_specs_parse_into_configs():
    from dearllava.eval.planners import projection_config

    assert projection_config("depth_mode") == ProjectionConfig()
    assert projection_config("centre_window").rule == "centre_window"
    got = projection_config(" depth_mode[mode_line_share=0.25, mode_fallback=widest, min_mode_cover=0.4] ")
    assert (got.mode_line_share, got.mode_fallback, got.min_mode_cover) == (0.25, "widest", 0.4)
    for bad, match in [("median", "unknown projection rule"), ("depth_mode[cover=1]", "unknown option 'cover'"),
                       ("depth_mode[mode_line_share=0.2", "expected RULE"), ("depth_mode[mode_line_share]", "KEY=VALUE"),
                       ("depth_mode[mode_fallback=far]", "mode_fallback"), ("depth_mode[mode_line_share=1.5]", "depth-mode")]:
        with pytest.raises(ConfigError, match=match):
            projection_config(bad)
