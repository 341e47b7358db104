"""RobotNode over real Zenoh sessions with a scripted agent: what it publishes, and the zero command when
the sensors stop and when it is stopped (what SIGINT/SIGTERM do in the CLI)."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

pytest.importorskip("zenoh")
pytest.importorskip("rosbags")
pytest.importorskip("xxhash")

from dearllava.control.vehicle import HunterSEConfig
from dearllava.robot import ros_messages as rm
from dearllava.robot.config import RobotRunConfig
from dearllava.robot.node import RobotNode
from dearllava.robot.runtime import AgentRuntime
from dearllava.robot.zenoh_node import ZenohNode, ZenohSessionConfig, open_session

from .helpers import CAMERA, T_BASE_CAMERA, FakeAgent, free_port, pose


def test_node_publishes_commands_path_status_debug_image_and_stops_with_zero():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cfg = RobotRunConfig.from_dict({"ros": {"domain_id": 7, "status_rate_hz": 50.0},
                                    "robot": {"angular_z": "steering_angle"}})
    robot_side = open_session(ZenohSessionConfig(connect=(), listen=(endpoint,)))
    agent_side = open_session(ZenohSessionConfig(connect=(endpoint,)))
    rt = AgentRuntime(FakeAgent(goal_world=(3.0, 2.0, 0.0)), HunterSEConfig(), T_BASE_CAMERA, cfg.runtime)
    node = RobotNode(cfg, rt, agent_side)
    robot = ZenohNode("fake_robot", robot_side, domain_id=7, own_session=False)
    c = robot.codec
    t = cfg.topics
    pubs = {k: robot.create_publisher(getattr(t, k).name, mt, getattr(t, k).qos)
            for k, mt in (("rgb", rm.IMAGE), ("depth", rm.IMAGE), ("camera_info", rm.CAMERA_INFO),
                          ("odometry", rm.ODOMETRY), ("query", rm.STRING))}
    got = {"cmd": [], "path": [], "status": [], "debug": []}
    lock = threading.Lock()

    def keep(name, f):
        def cb(msg, info):
            with lock:
                got[name].append(f(msg))
        return cb

    robot.create_subscription(t.cmd_vel.name, rm.TWIST, keep("cmd", rm.twist_values))
    robot.create_subscription(t.path.name, rm.PATH, keep("path", lambda m: len(m.poses)))
    robot.create_subscription(t.status.name, rm.STRING, keep("status", lambda m: json.loads(m.data)))
    robot.create_subscription(t.debug_image.name, rm.IMAGE, keep("debug", rm.rgb_from_image))
    spin = threading.Thread(target=node.spin, daemon=True)
    spin.start()
    send = {"odom": True}

    def sensors(now):
        if send["odom"]:
            pubs["odometry"].publish(c.odometry(pose(0.0, 0.0), now, "odom", "base_link"))
        pubs["depth"].publish(c.image_depth(np.full((36, 64), 3.0, np.float32), now, "cam"))
        pubs["rgb"].publish(c.image_rgb8(np.zeros((36, 64, 3), np.uint8), now, "cam"))
        pubs["camera_info"].publish(c.camera_info(CAMERA, now, "cam"))

    try:
        time.sleep(0.5)
        pubs["query"].publish(c.string("the red chair"))
        end = time.time() + 2.0
        while time.time() < end:
            sensors(time.time())
            time.sleep(0.05)
        with lock:
            moving = [cmd for cmd in got["cmd"] if cmd != (0.0, 0.0)]
            assert moving, got["status"][-1:]
            # angular_z: steering_angle -> angular.z is the steering angle, within the limit
            assert all(abs(z) <= 0.45 + 1e-9 for _, z in moving) and max(abs(z) for _, z in moving) > 0.1
            assert got["path"] and got["path"][0] > 2
            assert got["debug"] and (got["debug"][0] == [255, 40, 40]).all(axis=2).any()
            assert any(s["phase"] == "driving" for s in got["status"])
        send["odom"] = False  # odometry stops: zero command within the 0.5 s limit
        end = time.time() + 1.2
        while time.time() < end:
            sensors(time.time())
            time.sleep(0.05)
        with lock:
            assert got["cmd"][-1] == (0.0, 0.0)
            assert got["status"][-1]["phase"] == "holding" and got["status"][-1]["reason"] == "stale_odometry"
        send["odom"] = True
        end = time.time() + 1.0
        while time.time() < end:
            sensors(time.time())
            time.sleep(0.05)
        with lock:
            assert got["cmd"][-1] != (0.0, 0.0)
            n = len(got["cmd"])
        node.stop()
        spin.join(timeout=5)
        time.sleep(0.3)
        with lock:
            assert got["cmd"][n:] and got["cmd"][-1] == (0.0, 0.0)
            assert got["status"][-1]["phase"] == "shutdown"
    finally:
        node.stop()
        spin.join(timeout=5)
        node.shutdown()
        robot.close()
        robot_side.close()
        agent_side.close()


def test_build_agent_refines_the_plans_when_the_config_asks():
    from dearllava.refine import DepthRefinedPlanner
    from dearllava.robot.config import AgentSection
    from dearllava.robot.node import build_agent

    agent = build_agent(AgentSection(refine="trigger=always,iterations=20"))
    assert isinstance(agent.planner, DepthRefinedPlanner)
    assert agent.planner.config.trigger == "always" and agent.planner.config.solver.iterations == 20
    assert isinstance(build_agent(AgentSection()).planner, DepthRefinedPlanner)  # on by default
    assert not isinstance(build_agent(AgentSection(refine=None)).planner, DepthRefinedPlanner)


def test_build_agent_keeps_the_goal_clear_unless_the_config_says_no():
    from dearllava.errors import ConfigError
    from dearllava.robot.config import AgentSection
    from dearllava.robot.node import build_agent

    assert build_agent(AgentSection()).config.goal_clearance is True
    assert build_agent(AgentSection(goal_clearance=False)).config.goal_clearance is False
    with pytest.raises(ConfigError, match="goal_clearance"):
        AgentSection(goal_clearance="yes")


def test_build_agent_mirrors_the_plans_only_when_the_config_asks():
    from dearllava.errors import ConfigError
    from dearllava.refine import DepthRefinedPlanner
    from dearllava.refine.mirror import MirroredPlanner
    from dearllava.robot.config import AgentSection
    from dearllava.robot.node import build_agent

    agent = build_agent(AgentSection(mirror_plans="agree_m=0.7"))
    assert isinstance(agent.planner, DepthRefinedPlanner)  # the mirrored plan is refined as the plain one
    assert isinstance(agent.planner.inner, MirroredPlanner) and agent.planner.inner.config.agree_m == 0.7
    assert not isinstance(build_agent(AgentSection()).planner.inner, MirroredPlanner)  # off by default
    assert isinstance(build_agent(AgentSection(mirror_plans="", refine=None)).planner, MirroredPlanner)
    with pytest.raises(ConfigError, match="unknown option 'agree'"):
        AgentSection(mirror_plans="agree=1")


def test_build_agent_grounds_the_views_robot_yaml_names():
    from dearllava.agent.agent import AgentConfig
    from dearllava.errors import ConfigError
    from dearllava.robot.config import RobotRunConfig
    from dearllava.robot.node import build_agent

    default = build_agent(RobotRunConfig().agent).config.mirror
    assert default == AgentConfig().mirror and len(default.looks()) == 5  # the agent's six views
    cfg = RobotRunConfig.from_yaml_text("agent:\n  grounding_views:\n    not_found_votes: 6\n    fuse: first\n")
    mirror = build_agent(cfg.agent).config.mirror
    assert (mirror.not_found_votes, mirror.fuse, mirror.shift_px, mirror.shift_mirror) == (6, "first", 8, True)
    alone = RobotRunConfig.from_yaml_text("agent:\n  grounding_views: {mirror: false, shift_px: 0}\n")
    assert alone.agent.grounding_views.mirror_config().looks() == []  # the camera's view alone, as in the paper
    for bad, match in [("not_found_votes: 7", "number of views"), ("shift_px: eight", "shift_px must be an integer"),
                       ("mirror: 'yes'", "mirror must be true or false"), ("fuse: vote", "fuse must be one of"),
                       ("zoom: 2", "unknown key 'agent.grounding_views.zoom'")]:
        with pytest.raises(ConfigError, match=match) as err:
            RobotRunConfig.from_yaml_text(f"agent:\n  grounding_views:\n    {bad}\n")
        assert "agent.grounding_views" in str(err.value)



def test_build_agent_projects_the_box_by_the_rule_robot_yaml_names():
    from dearllava.errors import ConfigError
    from dearllava.models.grounding.projection import ProjectionConfig
    from dearllava.robot.config import RobotRunConfig
    from dearllava.robot.node import build_agent

    assert build_agent(RobotRunConfig().agent).config.projection == ProjectionConfig()
    cfg = RobotRunConfig.from_yaml_text('agent:\n  projection: "depth_mode[mode_fallback=widest]"\n')
    assert build_agent(cfg.agent).config.projection == ProjectionConfig(mode_fallback="widest")
    with pytest.raises(ConfigError, match="agent: unknown projection rule 'median'"):
        RobotRunConfig.from_yaml_text("agent:\n  projection: median\n")
