"""The depth bumper on ray-cast depth images of known boxes (world = base frame at the origin, metres)."""

from __future__ import annotations

import numpy as np
import pytest

from dearllava.control.bumper import BumperConfig, free_distance_ahead, front_and_half_width
from dearllava.control.vehicle import DiscFootprint, HunterSEConfig
from dearllava.errors import ConfigError
from dearllava.geometry.camera import IPLANNER_SIM_CAMERA
from dearllava.geometry.frames import camera_mount, se2_to_matrix
from dearllava.sim.camera import Renderer
from dearllava.sim.world import WorldBuilder

HUNTER = HunterSEConfig().footprint  # 0.82 m long, 0.87 m wide, base origin at its middle
MOUNT = camera_mount(0.5, 0.0)
CAMERA = IPLANNER_SIM_CAMERA.resized(320, 180)


def depth_of(*boxes):
    """Depth seen from the origin facing +x of boxes ``(x, y, sx, sy, sz)`` on an open floor."""
    b = WorldBuilder("bumper", ((-5, -5), (10, 5)))
    for x, y, sx, sy, sz in boxes:
        b.add_box("box", (x, y), (sx, sy, sz))
    return Renderer(b.build(), camera=CAMERA, T_base_camera=MOUNT).render(se2_to_matrix(0.0, 0.0, 0.0)).depth


def test_a_low_box_ahead_is_its_distance_from_the_front_edge():
    # a 0.3 m high box (a person lying across the way) whose near face is at x = 1.5
    free = free_distance_ahead(depth_of((1.7, 0.0, 0.4, 1.6, 0.3)), CAMERA, MOUNT, HUNTER)
    assert free == pytest.approx(1.5 - 0.41, abs=0.03)


def test_the_floor_and_boxes_beside_the_corridor_are_not_in_the_way():
    assert free_distance_ahead(depth_of(), CAMERA, MOUNT, HUNTER) is None  # floor only
    # a tall box whose inner side is 0.2 m beyond the footprint's half width (0.435 m) + margin
    assert free_distance_ahead(depth_of((2.0, 1.2, 0.5, 1.0, 1.0)), CAMERA, MOUNT, HUNTER) is None
    # the same box moved in so that it overlaps the corridor by 0.1 m: in the way
    free = free_distance_ahead(depth_of((2.0, 0.88, 0.5, 1.0, 1.0)), CAMERA, MOUNT, HUNTER)
    assert free == pytest.approx(1.75 - 0.41, abs=0.03)


def test_something_lower_than_min_height_is_floor():
    kerb = depth_of((1.5, 0.0, 0.4, 2.0, 0.06))
    assert free_distance_ahead(kerb, CAMERA, MOUNT, HUNTER) is None
    assert free_distance_ahead(kerb, CAMERA, MOUNT, HUNTER, BumperConfig(min_height_m=0.02)) is not None


def test_a_few_stray_returns_do_not_count():
    d = np.zeros((180, 320), np.float32)
    d[90, 160:163] = 1.0  # three pixels 1 m ahead, at the camera's height
    assert free_distance_ahead(d, CAMERA, MOUNT, HUNTER) is None
    d[90, 160:166] = 1.0
    assert free_distance_ahead(d, CAMERA, MOUNT, HUNTER) == pytest.approx(1.0 - 0.41, abs=1e-3)
    assert free_distance_ahead(np.zeros((180, 320), np.float32), CAMERA, MOUNT, HUNTER) is None


def test_footprints_and_config_checks():
    assert front_and_half_width(HUNTER) == (pytest.approx(0.41), pytest.approx(0.435))
    assert front_and_half_width(DiscFootprint(0.3)) == (0.3, 0.3)
    with pytest.raises(ConfigError):
        BumperConfig(min_height_m=1.0, max_height_m=0.5)
    with pytest.raises(ConfigError):
        BumperConfig(min_points=0)
