import math

import numpy as np
import pytest

from dearllava.sim.follower import PurePursuit, PurePursuitConfig, ackermann_steer_for_curvature
from dearllava.sim.robot import HunterSE, HunterSEConfig, PointRobot, PointRobotConfig, RobotState


def drive(robot, follower, steps=2000, dt=0.05):
    path, speeds = [], []
    for _ in range(steps):
        if follower.finished:
            break
        cmd = follower.command(robot.state)
        speeds.append(cmd[0])
        robot.step(cmd, dt)
        path.append((robot.state.x, robot.state.y))
    return np.array(path), np.array(speeds)


def test_point_robot_converges_onto_offset_line_in_base_frame():
    cfg = PointRobotConfig()
    robot = PointRobot(cfg, RobotState(0.0, 0.5, 0.0))
    f = PurePursuit(cfg)
    # trajectory given in the base frame of a planning pose at (0, 0.5, yaw 0): a line 0.5 m to the right
    traj = np.column_stack([np.linspace(0, 8, 81), np.full(81, -0.5), np.zeros(81)])
    f.set_trajectory(traj, RobotState(0.0, 0.5, 0.0))
    path, _ = drive(robot, f)
    assert f.finished
    assert abs(path[-1, 1] - 0.0) < 0.05  # world y of the line is 0
    assert path[-1, 0] == pytest.approx(8.0, abs=0.1)


def test_point_robot_turns_in_place_for_target_behind():
    cfg = PointRobotConfig()
    robot = PointRobot(cfg, RobotState(0.0, 0.0, 0.0))
    f = PurePursuit(cfg)
    f.set_path_world(np.array([[0.0, 0.0], [-3.0, 0.0]]))
    v, w = f.command(robot.state)
    assert v == 0.0 and abs(w) > 0
    path, _ = drive(robot, f)
    assert path[-1, 0] == pytest.approx(-3.0, abs=0.1)
    assert np.abs(path[:, 1]).max() < 0.12  # no wide swing (a point robot turns on the spot first)


def test_speed_profile_slows_on_curvature_and_near_the_end():
    cfg = PointRobotConfig(max_speed=1.0)
    fcfg = PurePursuitConfig(max_lateral_accel=0.5)
    # straight 6 m, then a circle arc of radius 0.5 m
    straight = np.column_stack([np.linspace(0, 6, 61), np.zeros(61)])
    a = np.linspace(0, math.pi, 40)
    arc = np.column_stack([6 + 0.5 * np.sin(a), 0.5 - 0.5 * np.cos(a)])
    f = PurePursuit(cfg, fcfg)
    f.set_path_world(np.vstack([straight, arc[1:]]))
    robot = PointRobot(cfg)
    v_straight = f.command(RobotState(2.0, 0.0, 0.0))[0]
    assert v_straight == pytest.approx(1.0)
    f2 = PurePursuit(cfg, fcfg)
    f2.set_path_world(np.vstack([straight, arc[1:]]))
    f2._progress = 6.0
    v_arc = f2.command(RobotState(6.0, 0.0, 0.0))[0]
    assert v_arc <= math.sqrt(0.5 / 2.0) + 1e-6  # curvature 2 1/m
    f3 = PurePursuit(cfg, fcfg)
    f3.set_path_world(straight)
    f3._progress = 5.8
    v_end = f3.command(RobotState(5.8, 0.0, 0.0))[0]
    assert fcfg.min_speed <= v_end < 0.5
    path, _ = drive(robot, f)
    assert np.linalg.norm(path[-1] - arc[-1]) < 0.1


def test_ackermann_follows_wide_arc_with_steer_from_curvature():
    cfg = HunterSEConfig()
    R = 3.0
    a = np.linspace(0, math.pi / 2, 60)
    arc = np.column_stack([R * np.sin(a), R - R * np.cos(a)])
    f = PurePursuit(cfg)
    f.set_path_world(arc)
    robot = HunterSE(cfg)
    path, _ = drive(robot, f)
    r = np.linalg.norm(path - [0.0, R], axis=1)
    assert np.abs(r - R).max() < 0.15
    # steer for curvature 1/R reproduces yaw_rate = v / R in the robot model
    steer = ackermann_steer_for_curvature(1.0 / R, cfg.wheelbase)
    assert robot.yaw_rate(1.0, steer) == pytest.approx(1.0 / R, rel=1e-6)


def test_ackermann_command_respects_steering_limit():
    cfg = HunterSEConfig()
    f = PurePursuit(cfg)
    f.set_path_world(np.array([[0.0, 0.0], [0.0, 1.0], [-1.0, 1.0]]))
    _, steer = f.command(RobotState(0.0, 0.0, 0.0))
    assert abs(steer) <= cfg.max_steer + 1e-12 and steer > 0


def test_ackermann_backs_up_into_a_turn_it_cannot_steer_forward():
    """A point 1 m to the left and a little behind: forward, the Hunter SE (1.3 m turning radius) can only
    circle it; with reverse_speed it backs up with opposite lock, then drives to it."""
    cfg = HunterSEConfig()
    path_world = np.array([[0.0, 0.0], [-0.3, 0.5], [-0.4, 1.0]])
    reached = {}
    for rev in (0.0, 0.3):
        f = PurePursuit(cfg, PurePursuitConfig(reverse_speed=rev, end_tolerance=0.15))
        f.set_path_world(path_world)
        robot = HunterSE(cfg)
        path, speeds = drive(robot, f, steps=600)
        end = np.hypot(*(path - path_world[-1]).T).min()
        reached[rev] = (end, speeds.min())
    assert reached[0.0][1] >= 0.0  # never backs up by default
    assert reached[0.3][1] == pytest.approx(-0.3)  # backed up at the set speed
    assert reached[0.3][0] < 0.25  # ends at the point (0.18 m)
    assert reached[0.0][0] > 0.8  # forward only, it never gets closer than 1.08 m


@pytest.mark.parametrize("bad", [-0.1, float("nan"), float("inf")])
def test_reverse_speed_must_be_a_finite_non_negative_speed(bad):
    from dearllava.errors import ConfigError

    with pytest.raises(ConfigError, match="reverse_speed"):
        PurePursuitConfig(reverse_speed=bad)


def test_reverse_on_behind_only_steers_forward_into_a_sharp_point_ahead():
    """A point ahead but sharper than the 1.3 m turning radius allows: the default backs up into a multi-point
    turn, ``reverse_on="behind"`` drives forward at full lock; a point behind backs up in both."""
    cfg = HunterSEConfig()
    sharp_ahead = np.array([[0.0, 0.0], [0.3, 1.0]])
    behind = np.array([[0.0, 0.0], [-0.5, 0.3], [-1.0, 0.3]])
    first = {}
    for on in ("behind_or_sharp", "behind"):
        for name, path in (("sharp", sharp_ahead), ("behind", behind)):
            f = PurePursuit(cfg, PurePursuitConfig(reverse_speed=0.3, reverse_on=on))
            f.set_path_world(path)
            first[on, name] = f.command(RobotState(0.0, 0.0, 0.0))
    assert first["behind_or_sharp", "sharp"][0] == pytest.approx(-0.3)
    v, steer = first["behind", "sharp"]
    assert v > 0 and steer == pytest.approx(cfg.max_steer)
    assert first["behind_or_sharp", "behind"][0] == pytest.approx(-0.3) == first["behind", "behind"][0]
    from dearllava.errors import ConfigError

    with pytest.raises(ConfigError, match="reverse_on"):
        PurePursuitConfig(reverse_on="always")
