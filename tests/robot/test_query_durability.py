"""The query topic's durability, as robot.yaml sets it, over real Zenoh sessions on loopback: by default
(volatile) a query published before the agent subscribes is not delivered; with ``durability:
transient_local`` the agent that subscribes later (started, or restarted) receives the last query."""

from __future__ import annotations

import threading
import time

import pytest

pytest.importorskip("zenoh")
pytest.importorskip("rosbags")
pytest.importorskip("xxhash")

from dearllava.robot import ros_messages as rm
from dearllava.robot.config import RobotRunConfig
from dearllava.robot.zenoh_node import ZenohNode, ZenohSessionConfig, open_session

from .helpers import free_port


def _late_subscriber_gets(config: dict, wait_s: float) -> list[str]:
    cfg = RobotRunConfig.from_dict(config)
    q = cfg.topics.query
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    user_side = open_session(ZenohSessionConfig(connect=(), listen=(endpoint,)))
    agent_side = open_session(ZenohSessionConfig(connect=(endpoint,)))
    user = ZenohNode("console", user_side, domain_id=3, own_session=False)
    agent = ZenohNode("dearllava", agent_side, domain_id=3, own_session=False)
    got, seen = [], threading.Event()
    try:
        pub = user.create_publisher(q.name, rm.STRING, q.qos)
        time.sleep(0.3)
        pub.publish(user.codec.string("the injured person"))
        time.sleep(0.3)  # the query is out before the agent subscribes

        def keep(msg, info):
            got.append(msg.data)
            seen.set()

        agent.create_subscription(q.name, rm.STRING, keep, q.qos)
        seen.wait(wait_s)
        return got
    finally:
        agent.close()
        user.close()
        agent_side.close()
        user_side.close()


def test_a_volatile_query_is_not_delivered_to_a_late_agent():
    assert RobotRunConfig.from_dict({}).topics.query.qos.durability == "volatile"
    assert _late_subscriber_gets({}, wait_s=1.0) == []


def test_a_transient_local_query_reaches_an_agent_that_subscribes_later():
    config = {"topics": {"query": {"name": "/dearllava/query", "qos": {"durability": "transient_local"}}}}
    q = RobotRunConfig.from_dict(config).topics.query.qos
    assert (q.durability, q.reliability, q.depth) == ("transient_local", "reliable", 10)  # other keys kept
    assert _late_subscriber_gets(config, wait_s=5.0) == ["the injured person"]
