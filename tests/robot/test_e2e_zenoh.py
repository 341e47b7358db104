"""End to end over real Zenoh sessions on 127.0.0.1 (peer mode, a free port): the simulator publishes its
sensor stream as ROS 2 CDR messages in rmw_zenoh's format (this process, a thread); ``dearllava robot run``
(a second process, the shipped tiny checkpoints) grounds the query sent on the query topic and drives the
simulated Hunter SE through ``/cmd_vel`` alone to its goal; SIGTERM then makes it publish a zero command
and exit.

Two trials: the demo's (realworld trial 20, campus:1000, "injured person", entity 26; the runtime's depth
bumper may stop the base in front of her before its origin is within 0.8 m of the goal, which counts as
reached) and realworld trial 30 (campus:1010, entity 31, whose goal lands within
0.3 m of the person). About 15-30 s each on 2 CPU cores.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

pytest.importorskip("zenoh")
pytest.importorskip("rosbags")
pytest.importorskip("xxhash")

from dearllava.cli.demo import DEMO_QUERY, DEMO_START, DEMO_TARGET, DEMO_WORLD
from dearllava.robot import rmw_zenoh as rz
from dearllava.robot import ros_messages as rm
from dearllava.robot.config import DEFAULT_CONFIG_YAML, RobotRunConfig
from dearllava.robot.simbridge import SimRobotBridge, target_position
from dearllava.robot.zenoh_node import ZenohNode, ZenohSessionConfig, open_session, wait_for_tokens

from .helpers import free_port

TIMEOUT_S = 120.0  # to drive there once the query is sent (about 10 s alone; a loaded machine is slower)
# (world, query, target entity, world-frame start x, y (m), yaw (rad)); the second is realworld trial 30
# (dearllava.eval.suites_realworld.realworld_trials()[30])
TRIALS = {
    "demo": (DEMO_WORLD, DEMO_QUERY, DEMO_TARGET, DEMO_START),
    "realworld-30": ("campus:1010", "injured person", 31, (8.520656208173357, 24.559315455698638, 0.3014288069983101)),
}


@pytest.mark.slow
@pytest.mark.parametrize("trial", list(TRIALS))
def test_agent_drives_the_simulated_hunter_to_the_goal_through_zenoh(tmp_path, trial):
    WORLD, QUERY, TARGET, START = TRIALS[trial]
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    cfg_text = DEFAULT_CONFIG_YAML.replace("domain_id: 0 ", "domain_id: 42 ").replace("torch_threads: null",
                                                                                     "torch_threads: 1")
    cfg_path = tmp_path / "robot.yaml"
    cfg_path.write_text(cfg_text)
    cfg = RobotRunConfig.from_yaml(cfg_path)
    assert cfg.ros.domain_id == 42

    session = open_session(ZenohSessionConfig(connect=(), listen=(endpoint,), mode="peer"))
    bridge = SimRobotBridge(cfg, WORLD, START, session)
    test_node = ZenohNode("e2e_test", session, domain_id=42, own_session=False)
    query_pub = test_node.create_publisher(cfg.topics.query.name, rm.STRING, cfg.topics.query.qos)
    statuses, cmds = [], []
    lock = threading.Lock()

    def on_status(msg, info):
        with lock:
            statuses.append(json.loads(msg.data))

    def on_cmd(msg, info):
        with lock:
            cmds.append((rm.twist_values(msg), info.attachment, info.key))

    test_node.create_subscription(cfg.topics.status.name, rm.STRING, on_status)
    test_node.create_subscription(cfg.topics.cmd_vel.name, rm.TWIST, on_cmd)
    bridge.start()

    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1", PYTHONFAULTHANDLER="1")
    proc = subprocess.Popen([sys.executable, "-m", "dearllava.cli.main", "robot", "run", "--zenoh", endpoint,
                             "--config", str(cfg_path)], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    out = ""
    try:
        # the agent's node announces its subscriptions: wait for the query subscription's token (it comes
        # once the backbone and both adapters are loaded: seconds alone, over 40 s on a loaded 2-core machine)
        query_key = rz.mangle(cfg.topics.query.name)
        tokens = wait_for_tokens(session, "@ros2_lv/42/**",
                                 lambda ts: any(f"/MS/%/%/dearllava_agent/{query_key}/" in t for t in ts), 120.0)
        agent_tokens = [t for t in tokens if "/dearllava_agent" in t]
        assert any(f"/MS/%/%/dearllava_agent/{query_key}/" in t for t in agent_tokens), (tokens, proc.poll())
        node_tok = [rz.parse_token(t) for t in agent_tokens if "/NN/" in t]
        assert node_tok and node_tok[0].node_name == "dearllava_agent"
        cmd_tok = next(t for t in agent_tokens if "/MP/" in t and rz.mangle(cfg.topics.cmd_vel.name) + "/" in t)
        assert rz.parse_token(cmd_tok).qos == cfg.topics.cmd_vel.qos.keyexpr()

        query_pub.publish(test_node.codec.string(QUERY))
        deadline = time.time() + TIMEOUT_S
        final = None
        # The subscription's token can arrive before zenoh routes the publisher to it (a loaded machine): a
        # query sent into that gap is lost, so it is sent again, as an operator would, while the agent still
        # reports only "idle" (every 10 s, longer than a loaded tick that grounds; once taken, never again).
        sent_at = time.time()
        while time.time() < deadline and proc.poll() is None:
            with lock:
                final = next((s for s in statuses if s["phase"] == "stopped"), None)
                taken = any(s["phase"] != "idle" for s in statuses)
            if final is not None or bridge.state.collided:
                break
            if not taken and time.time() - sent_at > 10.0:
                query_pub.publish(test_node.codec.string(QUERY))
                sent_at = time.time()
            time.sleep(0.2)
        assert final is not None, (statuses[-1:] if statuses else None, bridge.state)
        assert final["reason"] == "success", final
        assert not bridge.state.collided
        goal = np.asarray(final["goal_odom"][:2])
        pose = bridge.state.pose
        # within the success radius, or stopped by the bumper in front of the target (then the goal lies
        # within the success radius of what blocked, straight ahead: at most 0.41 + 0.3 + 0.8 m away)
        bumper = "short of the target" in final["message"]
        reach = cfg.runtime.success_radius + (0.41 + cfg.runtime.stop_distance_m if bumper else 0.0)
        assert math.hypot(pose.x - goal[0], pose.y - goal[1]) <= reach + 0.1, final
        # it drove there on /cmd_vel: the bridge stops the base on a command older than cmd_timeout_s, so each
        # command moved it at most max_speed x cmd_timeout_s (how many came depends on the agent's tick, slower on a
        # loaded machine; a drive of 1.4 m once took 18)
        assert bridge.state.driven_m > 1.0
        assert bridge.state.commands >= bridge.state.driven_m / (cfg.robot.max_speed * bridge.bridge.cmd_timeout_s)
        # the goal is the person the query names (the grounding found the right one)
        assert np.hypot(*(goal - target_position(WORLD, TARGET))) < 1.5
        # every command carried rmw_zenoh's attachment: increasing sequence numbers, the publisher's gid
        with lock:
            atts = [a for _, a, _ in cmds]
        assert atts and all(a is not None for a in atts)
        seqs = [a.sequence_number for a in atts]
        assert seqs == sorted(seqs) and all(a.gid == rz.gid(cmd_tok) for a in atts)
        assert cmds[0][2] == rz.topic_key(42, cfg.topics.cmd_vel.name, rm.TWIST)

        n_before = len(cmds)
        proc.send_signal(signal.SIGTERM)
        try:  # a loaded 2-core machine (the suite beside it) has once taken longer than 20 s to close
            out, _ = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGABRT)  # PYTHONFAULTHANDLER: every thread's stack goes to its output
            out, _ = proc.communicate(timeout=20)
            pytest.fail(f"the agent did not exit within 60 s of SIGTERM; where its threads were:\n{out[-8000:]}")
        assert proc.returncode == 0, out
        time.sleep(0.3)
        with lock:
            after = [c for c, _, _ in cmds[n_before:]]
        assert after and after[-1] == (0.0, 0.0), out
    finally:
        if proc.poll() is None:
            proc.kill()
            out += proc.communicate()[0] or ""
        bridge.close()
        test_node.close()
        session.close()
    assert "zero" in out
