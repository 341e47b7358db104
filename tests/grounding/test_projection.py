import numpy as np
import pytest

from dearllava.errors import GroundingError
from dearllava.geometry.camera import PinholeCamera
from dearllava.geometry.frames import camera_mount, invert_transform, se2_to_matrix, transform_points
from dearllava.models.grounding.answer import Box
from dearllava.models.grounding.projection import ProjectionConfig, project_box, window_median_depth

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
