"""``dearllava console --zenoh ENDPOINT``: the same console on a robot. The robot is the simulator as a
ROS 2 robot (``SimRobotBridge``, listening on a free 127.0.0.1 port in this process); the console's session
connects to it over Zenoh, exactly as ``robot run`` does, and the page's status, plan and driven path come
from the same runtime events. The demo's trial; about 30 s on 2 CPU cores."""

from __future__ import annotations

import math
import time

import pytest

pytest.importorskip("viser")
pytest.importorskip("zenoh")
pytest.importorskip("rosbags")
pytest.importorskip("xxhash")

from dearllava.cli.demo import DEMO_QUERY, DEMO_START, DEMO_WORLD

from .helpers import free_port, sim_config


@pytest.mark.slow
def test_robot_console_drives_a_zenoh_robot_to_the_goal():
    from dearllava.console.app import OperatorConsole
    from dearllava.console.session import robot_session
    from dearllava.robot.config import ZenohSection
    from dearllava.robot.simbridge import SimRobotBridge
    from dearllava.robot.zenoh_node import ZenohSessionConfig, open_session

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    robot_side = open_session(ZenohSessionConfig(connect=(), listen=(endpoint,), mode="peer"))
    cfg = sim_config()
    bridge = SimRobotBridge(cfg, DEMO_WORLD, DEMO_START, robot_side)
    bridge.start()
    cfg.zenoh = ZenohSection(connect=(endpoint,), listen=(), mode="peer")
    session = robot_session(cfg)
    console = OperatorConsole(session, port=free_port())
    try:
        assert session.kind == "robot" and endpoint in session.description
        assert session.world_map() is None and session.scenarios == ()
        console.start()
        deadline = time.monotonic() + 30
        while session.runtime.latest_inputs()[2] is None and time.monotonic() < deadline:
            time.sleep(0.1)  # odometry over Zenoh
        session.start(DEMO_QUERY)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            st = session.feed.snapshot().status
            if st is not None and st.phase == "stopped":
                break
            time.sleep(0.1)
        assert st.reason == "success", st
        assert not bridge.state.collided and bridge.state.commands > 20  # driven over /cmd_vel
        p = bridge.state.pose
        # within the success radius, or the bumper stopped the base in front of the target
        bumper = "short of the target" in st.message
        reach = cfg.runtime.success_radius + (0.41 + cfg.runtime.stop_distance_m if bumper else 0.0)
        assert math.hypot(p.x - st.goal_odom[0], p.y - st.goal_odom[1]) <= reach + 0.1, st
        time.sleep(0.5)
        f = console.compose()
        assert "goal reached" in f.status_md and f.rgb is not None and f.depth is not None
        assert len(f.track) >= 5 and f.world is None  # recorded with no browser open
    finally:
        console.close()  # zero command, the node leaves
        bridge.close()
        robot_side.close()
    assert bridge.state.last_command == (0.0, 0.0)
