"""AgentRuntime: the paper's cadence and every safety rule of issue 14, on a simulated clock."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dearllava.control.vehicle import HunterSEConfig, PointRobotConfig
from dearllava.errors import ConfigError
from dearllava.robot.messages import OdometryPose
from dearllava.robot.runtime import AgentRuntime, OdometryBuffer, RuntimeConfig

from .helpers import T_BASE_CAMERA, FakeAgent, Feed, pose


def make(agent=None, robot=None, **cfg):
    agent = agent or FakeAgent()
    rt = AgentRuntime(agent, robot or HunterSEConfig(), T_BASE_CAMERA, RuntimeConfig(**cfg), clock=lambda: 0.0)
    events = []
    rt.subscribe(events.append)
    return rt, agent, events


def statuses(events):
    return [e.data for e in events if e.kind == "status"]


def test_idle_without_query_commands_zero():
    rt, _, events = make()
    feed = Feed(rt)
    cmds = feed.run(0.5)
    assert all(c.is_zero for c in cmds)
    assert statuses(events)[-1].phase == "idle"


def test_drives_to_the_goal_and_stops_within_success_radius():
    rt, agent, events = make()
    feed = Feed(rt)
    rt.on_query("the red chair", stamp_s=0.0)
    feed.run(12.0)
    st = statuses(events)[-1]
    assert st.phase == "stopped" and st.reason == "success"
    assert math.hypot(feed.x - 5.0, feed.y) <= 0.8 + 0.06
    assert feed.commands[-1].is_zero
    # grounding used the image after the query, the goal is the grounded one
    assert agent.grounded[0]["query"] == "the red chair"
    assert st.goal_odom == [5.0, 0.0, 0.0]
    kinds = {e.kind for e in events}
    assert {"grounding", "path", "command", "status"} <= kinds


def test_replans_every_0p15_m_driven():
    rt, _, events = make(replan_interval_s=100.0)
    feed = Feed(rt)
    rt.on_query("chair", stamp_s=0.0)
    feed.run(3.0)
    paths = [e.data for e in events if e.kind == "path"]
    xs = [p.T_odom_base[0, 3] for p in paths]
    gaps = np.diff(xs)
    assert len(paths) >= 5
    # each re-plan after >= 0.15 m driven (odometry comes every 0.05 s, so at most one step more)
    assert (gaps >= 0.15 - 1e-6).all() and (gaps <= 0.15 + 0.06).all()


def test_replans_on_a_timer_when_standing():
    rt, agent, _ = make(replan_interval_s=0.5)
    feed = Feed(rt)
    rt.on_query("chair", stamp_s=0.0)
    feed.step()  # ground
    feed.step()  # first plan

    n0 = len(agent.planner.calls)
    for _ in range(40):  # 2 s without moving: the robot does not follow the commands
        feed.sensors()
        rt.tick(feed.t)
        feed.t += 0.05
    assert len(agent.planner.calls) - n0 >= 3


def test_hunter_commands_respect_the_steering_limit_and_yaw_rate_matches():
    robot = HunterSEConfig()
    rt, _, _ = make(FakeAgent(goal_world=(2.0, 4.0, 0.0)), robot)
    feed = Feed(rt)
    rt.on_query("chair", stamp_s=0.0)
    cmds = feed.run(4.0)
    moving = [c for c in cmds if not c.is_zero]
    assert moving
    for c in moving:
        assert abs(c.steer) <= robot.max_steer + 1e-9
        assert c.v <= robot.max_speed + 1e-9
        beta = math.atan(0.5 * math.tan(c.steer))
        assert c.yaw_rate == pytest.approx(c.v * math.cos(beta) * math.tan(c.steer) / robot.wheelbase)
    assert max(abs(c.steer) for c in moving) == pytest.approx(robot.max_steer)  # a sharp turn saturates


def test_point_robot_commands_have_no_steer():
    rt, _, _ = make(robot=PointRobotConfig())
    feed = Feed(rt)
    rt.on_query("chair", stamp_s=0.0)
    cmds = feed.run(1.0)
    assert any(not c.is_zero for c in cmds) and all(c.steer is None for c in cmds)


@pytest.mark.parametrize("which", ["depth", "odom"])
def test_stale_or_missing_sensor_gives_zero_command_then_recovers(which):
    rt, agent, events = make()
    feed = Feed(rt)
    rt.on_query("chair", stamp_s=0.0)
    feed.run(1.0)
    assert not feed.commands[-1].is_zero
    setattr(feed, "send_depth" if which == "depth" else "send_odom", False)
    cmds = feed.run(1.0)
    stale = [c for c, t in zip(cmds, np.arange(len(cmds)) * 0.05) if t > 0.5 + 0.05]
    assert stale and all(c.is_zero for c in stale)
    st = statuses(events)[-1]
    assert st.phase == "holding" and st.reason == ("stale_depth" if which == "depth" else "stale_odometry")
    n_plans = len(agent.planner.calls)
    setattr(feed, "send_depth" if which == "depth" else "send_odom", True)
    feed.run(0.5)
    assert not feed.commands[-1].is_zero
    assert len(agent.planner.calls) > n_plans  # re-planned from fresh depth before moving again


def test_never_received_depth_holds_with_zero_command():
    rt, agent, events = make()
    feed = Feed(rt)
    feed.send_depth = False
    rt.on_query("chair", stamp_s=0.0)
    cmds = feed.run(1.0)
    assert all(c.is_zero for c in cmds) and not agent.grounded
    assert statuses(events)[-1].reason == "stale_depth"


def test_fear_above_threshold_stops():
    agent = FakeAgent(mu=lambda n: 0.1 if n < 4 else 0.8)
    rt, _, events = make(agent)
    feed = Feed(rt)
    rt.on_query("chair", stamp_s=0.0)
    feed.run(4.0)
    st = statuses(events)[-1]
    assert st.phase == "stopped" and st.reason == "fear_stop" and st.mu == pytest.approx(0.8)
    assert feed.commands[-1].is_zero
    assert len(agent.planner.calls) == 4


def test_fear_exactly_at_threshold_drives():
    rt, _, events = make(FakeAgent(mu=0.5))
    feed = Feed(rt)
    rt.on_query("chair", stamp_s=0.0)
    feed.run(1.0)
    assert statuses(events)[-1].phase == "driving"


def test_not_found_gives_no_motion():
    rt, agent, events = make(FakeAgent(status="not_found"))
    feed = Feed(rt)
    rt.on_query("a unicorn", stamp_s=0.0)
    cmds = feed.run(2.0)
    assert all(c.is_zero for c in cmds)
    st = statuses(events)[-1]
    assert st.phase == "stopped" and st.reason == "not_found"
    assert len(agent.grounded) == 1 and not agent.planner.calls


def test_no_valid_depth_grounds_again_then_stops():
    rt, agent, events = make(FakeAgent(status="no_valid_depth"))
    feed = Feed(rt)
    rt.on_query("chair", stamp_s=0.0)
    cmds = feed.run(1.0)
    assert all(c.is_zero for c in cmds)
    assert len(agent.grounded) == 2 and statuses(events)[-1].reason == "no_valid_depth"


def test_new_query_preempts_the_old_one():
    agent = FakeAgent()
    rt, _, events = make(agent)
    feed = Feed(rt)
    rt.on_query("chair", stamp_s=0.0)
    feed.run(1.0)
    assert not feed.commands[-1].is_zero
    agent.goal_world = np.array([0.0, -5.0, 0.0])
    rt.on_query("the door", stamp_s=feed.t)
    cmd = feed.step()
    assert cmd.is_zero or agent.grounded[-1]["query"] == "the door"
    assert agent.grounded[-1]["query"] == "the door" and agent.grounded[-1]["time_s"] >= 1.0
    assert statuses(events)[-1].query == "the door"
    assert statuses(events)[-1].goal_odom == [0.0, -5.0, 0.0]


def test_empty_query_cancels():
    rt, _, events = make()
    feed = Feed(rt)
    rt.on_query("chair", stamp_s=0.0)
    feed.run(1.0)
    rt.on_query("   ", stamp_s=feed.t)
    cmds = feed.run(0.5)
    assert all(c.is_zero for c in cmds)
    assert statuses(events)[-1].reason == "cancelled"


def test_shutdown_emits_zero_command():
    rt, _, events = make()
    feed = Feed(rt)
    rt.on_query("chair", stamp_s=0.0)
    feed.run(1.0)
    assert not feed.commands[-1].is_zero
    cmd = rt.shutdown(feed.t)
    assert cmd.is_zero and events[-2].kind == "command" and events[-2].data.is_zero
    assert statuses(events)[-1].phase == "shutdown"
    assert feed.step().is_zero


def test_nan_and_inf_depth_is_sanitised_before_the_model():
    rt, agent, _ = make()
    feed = Feed(rt)
    d = np.full((36, 64), 3.0, np.float32)
    d[0, :10] = np.nan
    d[1, :10] = np.inf
    d[2, :10] = -np.inf
    d[3, :10] = -1.0
    d[4, :10] = 50.0  # beyond max_depth
    feed.depth_override = d
    rt.on_query("chair", stamp_s=0.0)
    feed.run(0.5)
    seen = [agent.grounded[0]["depth"]] + [c["depth"] for c in agent.planner.calls]
    assert len(seen) >= 2
    for s in seen:
        assert np.isfinite(s).all() and (s >= 0).all() and (s <= 10.0).all()
        assert (s[:5, :10] == 0).all() and (s[5:] == 3.0).all()


def test_image_pose_is_interpolated_odometry_at_its_stamp():
    buf = OdometryBuffer(2.0)
    buf.add(OdometryPose(0.0, pose(0.0, 0.0, 0.0)))
    buf.add(OdometryPose(1.0, pose(1.0, 2.0, math.pi / 2)))
    T = buf.pose_at(0.5, 0.1)
    assert T[:3, 3] == pytest.approx([0.5, 1.0, 0.0])
    assert math.atan2(T[1, 0], T[0, 0]) == pytest.approx(math.pi / 4)
    assert buf.pose_at(1.05, 0.1) is not None and buf.pose_at(1.5, 0.1) is None and buf.pose_at(-0.5, 0.1) is None


def test_a_failing_subscriber_does_not_stop_the_loop():
    rt, _, _ = make()

    def broken(ev):
        raise RuntimeError("console crashed")

    rt.subscribe(broken)
    feed = Feed(rt)
    rt.on_query("chair", stamp_s=0.0)
    feed.run(1.0)
    assert not feed.commands[-1].is_zero


def test_planner_exception_stops():
    agent = FakeAgent()

    def boom(*a, **k):
        raise RuntimeError("CUDA out of memory")

    agent.planner.plan = boom
    rt, _, events = make(agent)
    feed = Feed(rt)
    rt.on_query("chair", stamp_s=0.0)
    cmds = feed.run(0.5)
    assert all(c.is_zero for c in cmds) and statuses(events)[-1].reason == "planner_error"


def test_status_record_is_json_ready():
    import json

    rt, _, events = make()
    feed = Feed(rt)
    rt.on_query("chair", stamp_s=0.0)
    feed.run(0.5)
    text = json.dumps([e.to_dict() for e in events if e.kind in ("status", "path", "command", "grounding")])
    assert '"phase": "driving"' in text and '"plan"' in text


@pytest.mark.parametrize("bad", [{"sensor_timeout_s": 0}, {"replan_distance": -1}, {"fear_threshold": 2},
                                 {"max_ground_attempts": 0}, {"control_rate_hz": float("nan")}])
def test_config_rejects_bad_values(bad):
    with pytest.raises(ConfigError):
        RuntimeConfig(**bad)


def _wall_ahead(feed, wall_x):
    """Depth of a wall across the way at world x = ``wall_x`` (the camera looks along +x)."""
    feed.depth_override = np.full((36, 64), max(wall_x - feed.x, 0.05), np.float32)


def _drive_towards(rt, feed, wall_x, seconds=12.0, dt=0.05):
    for _ in range(round(seconds / dt)):
        _wall_ahead(feed, wall_x)
        feed.step(dt)
        if rt.phase == "stopped":
            break


def test_the_depth_bumper_stops_before_an_obstacle_away_from_the_goal():
    rt, _, events = make()  # goal at x = 5
    feed = Feed(rt)
    rt.on_query("chair", stamp_s=0.0)
    _drive_towards(rt, feed, wall_x=2.0)
    st = statuses(events)[-1]
    assert st.phase == "stopped" and st.reason == "obstacle_stop", st
    # stopped when the front edge (0.41 m ahead of the base) came 0.3 m from the wall, give or take the one
    # control step (at most 0.06 m here) driven on the depth image taken before it
    assert abs((2.0 - feed.x - 0.41) - 0.3) <= 0.06, feed.x
    assert feed.commands[-1].is_zero and "ahead of the bumper" in st.message


def test_the_target_blocking_the_way_near_the_goal_is_success():
    # the goal lies 0.6 m inside what the depth image shows (the far side of a person lying across)
    rt, _, events = make()
    feed = Feed(rt)
    rt.on_query("the injured person", stamp_s=0.0)
    _drive_towards(rt, feed, wall_x=4.4)
    st = statuses(events)[-1]
    assert st.phase == "stopped" and st.reason == "success", st
    assert "short of the target" in st.message
    assert feed.x + 0.41 < 4.4  # the footprint never reached her
    assert math.hypot(feed.x - 5.0, feed.y) > 0.8  # the base origin is outside the success radius


def test_without_the_bumper_the_robot_drives_on():
    rt, _, events = make(stop_distance_m=None)
    feed = Feed(rt)
    rt.on_query("chair", stamp_s=0.0)
    _drive_towards(rt, feed, wall_x=2.0)
    st = statuses(events)[-1]
    assert st.reason == "success" and feed.x > 2.0  # through the (fake) wall: nothing else stops it


def test_the_bumper_refuses_the_first_forward_command_towards_a_wall_already_too_close():
    rt, _, _ = make()
    feed = Feed(rt)
    rt.on_query("chair", stamp_s=0.0)
    feed.step()  # ground
    _wall_ahead(feed, 0.5)  # a wall already 0.09 m from the front edge: standing, nothing happens
    for _ in range(5):
        feed.sensors()
        rt.tick(feed.t)
        feed.t += 0.05
        if rt.phase == "stopped":
            break
    assert rt.phase == "stopped"  # the first forward command is refused
    assert all(c.is_zero for c in feed.commands)


def test_stop_distance_must_be_non_negative():
    with pytest.raises(ConfigError):
        RuntimeConfig(stop_distance_m=-0.1)
    assert RuntimeConfig(bumper={"min_points": 3}).bumper.min_points == 3
