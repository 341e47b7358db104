import math

import numpy as np
import pytest

from dearllava.errors import ConfigError
from dearllava.sim.robot import (
    HunterSE,
    HunterSEConfig,
    PointRobot,
    PointRobotConfig,
    RobotState,
    robot_config_by_name,
)


def test_hunter_defaults_match_paper():
    c = HunterSEConfig()
    assert (c.width, c.length, c.wheelbase) == (0.87, 0.82, 0.61)
    assert 0.4 <= c.max_steer <= 0.6
    assert c.min_turning_radius == pytest.approx(math.hypot(0.61 / math.tan(c.max_steer), 0.61 / 2))
    assert c.footprint.circumscribed_radius == pytest.approx(math.hypot(0.41, 0.435))


def test_point_robot_straight_and_turn_in_place():
    r = PointRobot(PointRobotConfig(max_speed=1.0, max_yaw_rate=1.0), RobotState(1.0, 2.0, math.pi / 2))
    for _ in range(10):
        r.step((0.5, 0.0), 0.1)
    assert (r.state.x, r.state.y) == pytest.approx((1.0, 2.5))
    r.step((0.0, 5.0), 0.5)  # clipped to 1 rad/s
    assert (r.state.x, r.state.y) == pytest.approx((1.0, 2.5))
    assert r.state.yaw == pytest.approx(math.pi / 2 + 0.5)


def test_point_robot_arc_is_exact():
    r = PointRobot(PointRobotConfig(max_yaw_rate=2.0))
    # quarter circle of radius 1 m: v = 1, omega = 1, t = pi/2
    n = 7
    for _ in range(n):
        r.step((1.0, 1.0), math.pi / 2 / n)
    assert (r.state.x, r.state.y, r.state.yaw) == pytest.approx((1.0, 1.0, math.pi / 2), abs=1e-9)


def test_hunter_full_lock_circle_radius():
    c = HunterSEConfig()
    r = HunterSE(c)
    pts = []
    for _ in range(2000):
        r.step((0.5, 10.0), 0.01)  # steer clipped to max_steer
        pts.append((r.state.x, r.state.y))
    pts = np.array(pts)
    # least-squares circle fit: x^2 + y^2 = 2ax + 2by + c
    A = np.column_stack([2 * pts, np.ones(len(pts))])
    a, b, _ = np.linalg.lstsq(A, (pts**2).sum(1), rcond=None)[0]
    radius = np.linalg.norm(pts - [a, b], axis=1)
    # body-centre radius = hypot(rear-axle radius L / tan(steer), L / 2)
    expected = math.hypot(c.wheelbase / math.tan(c.max_steer), c.wheelbase / 2)
    assert radius.mean() == pytest.approx(expected, rel=0.01)
    assert c.min_turning_radius == pytest.approx(expected, rel=1e-9)
    assert radius.std() < 0.01
    assert c.max_speed >= 0.5


def test_state_frames_roundtrip():
    s = RobotState(2.0, -1.0, 0.7)
    p = np.array([[3.0, 4.0, 0.5], [-1.0, 0.0, 0.0]])
    b = s.to_base(p)
    assert np.allclose(s.to_world(b), p)
    T = s.matrix()
    assert np.allclose((T @ np.append(b[0], 1.0))[:3], p[0])
    # a point straight ahead of the robot has base y = 0
    ahead = s.to_world(np.array([[1.0, 0.0]]))
    assert s.to_base(ahead)[0] == pytest.approx([1.0, 0.0])


def test_configs_validate():
    with pytest.raises(ConfigError):
        PointRobotConfig(radius=-0.1)
    with pytest.raises(ConfigError):
        HunterSEConfig(max_steer=2.0)
    assert robot_config_by_name("point:0.4").radius == 0.4
    with pytest.raises(ConfigError, match="unknown robot"):
        robot_config_by_name("tank")
