"""A ROS 2 node in pure Python over Zenoh, speaking rmw_zenoh's wire format (:mod:`.rmw_zenoh`).

:class:`ZenohNode` opens a Zenoh session (``eclipse-zenoh``), declares the node's liveliness token,
and creates publishers and subscriptions that ROS 2 nodes on rmw_zenoh see in their graph
(``ros2 node list``, ``ros2 topic info -v``) and exchange CDR messages with: each entity declares its
liveliness token, every published sample carries rmw_zenoh's attachment (sequence number, source
timestamp, gid). Volatile QoS uses plain Zenoh publishers/subscribers; transient-local uses zenoh-ext's
advanced publisher (a cache of ``depth`` samples, publisher detection) and subscriber (history of
late-detected publishers), as rmw_zenoh does.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from dataclasses import dataclass

from dearllava.errors import ConfigError, DataFormatError, echo
from dearllava.robot import rmw_zenoh as rz
from dearllava.robot.ros_messages import Codec

log = logging.getLogger(__name__)


@dataclass
class ZenohSessionConfig:
    """How to reach the Zenoh network.

    Attributes:
        connect: endpoints to connect to, e.g. ``["tcp/127.0.0.1:7447"]`` (rmw_zenoh's router default).
        listen: endpoints to listen on (``[]``: none; a peer of the loopback test listens on a free port).
        mode: ``peer`` (what rmw_zenoh's sessions are) or ``client`` (route everything via the router;
            use it where peer discovery through the router fails).
        multicast_scouting: UDP multicast discovery (off, as in rmw_zenoh's default configuration).
    """

    connect: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    listen: tuple[str, ...] = ()
    mode: str = "peer"
    multicast_scouting: bool = False

    def __post_init__(self) -> None:
        self.connect, self.listen = tuple(self.connect or ()), tuple(self.listen or ())
        if self.mode not in ("peer", "client"):
            raise ConfigError(f"zenoh mode must be 'peer' or 'client', got {echo(self.mode)}")
        for ep in self.connect + self.listen:
            if not isinstance(ep, str) or "/" not in ep:
                raise ConfigError(f"zenoh endpoint must look like 'tcp/HOST:PORT', got {echo(ep)}")
        if self.mode == "client" and not self.connect:
            raise ConfigError("zenoh client mode needs an endpoint to connect to")

    def to_zenoh(self):
        import zenoh

        c = zenoh.Config()
        c.insert_json5("mode", json.dumps(self.mode))
        c.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        if self.mode == "peer":
            c.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        c.insert_json5("scouting/multicast/enabled", json.dumps(bool(self.multicast_scouting)))
        # timestamped samples, as rmw_zenoh's session configuration has them: a transient-local topic's
        # publication cache (zenoh-ext's advanced publisher) refuses to start without them
        c.insert_json5("timestamping/enabled", json.dumps(True))
        return c


def open_session(config: ZenohSessionConfig):
    """Open a Zenoh session; ConfigError naming the endpoint when the library refuses it."""
    import zenoh

    try:
        return zenoh.open(config.to_zenoh())
    except Exception as exc:  # noqa: BLE001 - zenoh raises ZError for bad endpoints
        raise ConfigError(f"cannot open a zenoh session (mode {config.mode}, connect {list(config.connect)}, "
                          f"listen {list(config.listen)}): {exc}") from None


@dataclass
class SampleInfo:
    """What came with a received message: the decoded attachment (None if absent or malformed), the key,
    the receipt time (s, ``time.time``) and the time spent deserialising it (s)."""

    key: str
    attachment: rz.Attachment | None
    received_s: float
    decode_s: float


class RosPublisher:
    """Publishes one topic: CDR payload + attachment; ``publish(msg)`` takes a rosbags message object."""

    def __init__(self, node: ZenohNode, topic: str, msgtype: str, qos: rz.Qos, entity_id: int) -> None:
        import zenoh

        self.node, self.msgtype, self.qos = node, msgtype, qos.adapted()
        self.topic = rz.fully_qualified(topic, node.namespace)
        self.key = rz.topic_key(node.domain_id, self.topic, msgtype, distro_hash(node, msgtype))
        self.token_key = rz.entity_token(node.domain_id, node.zid, node.node_id, entity_id, rz.PUBLISHER,
                                         node.namespace, node.name, self.topic, msgtype, qos,
                                         distro_hash(node, msgtype), node.enclave)
        self.gid = rz.gid(self.token_key)
        self._seq = 1
        self._lock = threading.Lock()
        reliable = self.qos.reliability == "reliable"
        cc = zenoh.CongestionControl.BLOCK if reliable and self.qos.history == "keep_all" else \
            zenoh.CongestionControl.DROP
        rel = zenoh.Reliability.RELIABLE if reliable else zenoh.Reliability.BEST_EFFORT
        if self.qos.durability == "transient_local":
            from zenoh import ext

            self._pub = ext.declare_advanced_publisher(node.session, self.key, congestion_control=cc, reliability=rel,
                                                       cache=ext.CacheConfig(max_samples=max(self.qos.depth, 1)),
                                                       publisher_detection=True)
        else:
            self._pub = node.session.declare_publisher(self.key, congestion_control=cc, reliability=rel)
        self._token = node.session.liveliness().declare_token(self.token_key)
        self.last_encode_s = 0.0

    def publish(self, msg) -> None:
        t = time.perf_counter()
        payload = self.node.codec.encode(msg, self.msgtype)
        self.last_encode_s = time.perf_counter() - t
        self.publish_raw(payload)

    def publish_raw(self, payload: bytes) -> None:
        with self._lock:
            att = rz.Attachment(self._seq, time.time_ns(), self.gid).encode()
            self._seq += 1
            self._pub.put(payload, attachment=att)

    def close(self) -> None:
        for obj in (self._token, self._pub):
            try:
                obj.undeclare()
            except Exception as exc:  # noqa: BLE001 - closing twice, or after the session
                log.debug("undeclare/close: %s", exc)


class RosSubscription:
    """Calls ``callback(msg, SampleInfo)`` (in a Zenoh thread) for every message on one topic."""

    def __init__(self, node: ZenohNode, topic: str, msgtype: str, callback, qos: rz.Qos, entity_id: int,
                 raw: bool = False) -> None:
        self.node, self.msgtype, self.qos, self.callback, self.raw = node, msgtype, qos.adapted(), callback, raw
        self.topic = rz.fully_qualified(topic, node.namespace)
        self.key = rz.topic_key(node.domain_id, self.topic, msgtype, distro_hash(node, msgtype))
        self.token_key = rz.entity_token(node.domain_id, node.zid, node.node_id, entity_id, rz.SUBSCRIPTION,
                                         node.namespace, node.name, self.topic, msgtype, qos,
                                         distro_hash(node, msgtype), node.enclave)
        self.errors = 0
        if self.qos.durability == "transient_local":
            from zenoh import ext

            self._sub = ext.declare_advanced_subscriber(
                node.session, self.key, self._on_sample,
                history=ext.HistoryConfig(detect_late_publishers=True, max_samples=max(self.qos.depth, 1)))
        else:
            self._sub = node.session.declare_subscriber(self.key, self._on_sample)
        self._token = node.session.liveliness().declare_token(self.token_key)

    def _on_sample(self, sample) -> None:
        received = time.time()
        try:
            t = time.perf_counter()
            payload = sample.payload.to_bytes()
            msg = payload if self.raw else self.node.codec.decode(payload, self.msgtype)
            dt = time.perf_counter() - t
            att = None
            if sample.attachment is not None:
                try:
                    att = rz.Attachment.decode(sample.attachment.to_bytes())
                except DataFormatError:
                    att = None
            self.callback(msg, SampleInfo(str(sample.key_expr), att, received, dt))
        except Exception as exc:  # noqa: BLE001 - one bad message must not kill the subscription
            self.errors += 1
            if self.errors <= 3 or self.errors % 100 == 0:
                log.warning("%s on %s: %s (%d so far)", self.msgtype, self.topic, exc, self.errors)

    def close(self) -> None:
        for obj in (self._token, self._sub):
            try:
                obj.undeclare()
            except Exception as exc:  # noqa: BLE001 - closing twice, or after the session
                log.debug("undeclare/close: %s", exc)


def distro_hash(node: ZenohNode, msgtype: str) -> str:
    return rz.type_hash(msgtype, node.distro)


class ZenohNode:
    """One ROS 2 node on a Zenoh session (see module doc).

    Args:
        name: node name; namespace: ``/`` or ``/robot1``; domain_id: ``ROS_DOMAIN_ID``.
        session: an open Zenoh session (:func:`open_session`); closed by :meth:`close` when ``own_session``.
        distro: which ROS 2 distribution's message definitions give the type hashes (``jazzy``; identical for
            every type used here in ``kilted``).
    """

    def __init__(self, name: str, session, namespace: str = "/", domain_id: int = 0, enclave: str = "/",
                 distro: str = "jazzy", own_session: bool = True) -> None:
        self.name = rz.check_node_name(name)
        self.namespace = rz.check_namespace(namespace)
        self.domain_id = int(domain_id)
        if not 0 <= self.domain_id <= 232:
            raise ConfigError(f"ROS domain id must be in 0..232, got {domain_id}")
        self.enclave = enclave or "/"
        self.distro = distro
        self.session = session
        self.own_session = own_session
        self.codec = Codec(distro)
        self.zid = str(session.info.zid())
        self.node_id = 0
        self._next_entity = 1
        self.node_token_key = rz.node_token(self.domain_id, self.zid, self.node_id, self.namespace, self.name,
                                            self.enclave)
        self._node_token = session.liveliness().declare_token(self.node_token_key)
        self._entities: list = []
        self._closed = False

    def _entity_id(self) -> int:
        n = self._next_entity
        self._next_entity += 1
        return n

    def create_publisher(self, topic: str, msgtype: str, qos: rz.Qos | None = None) -> RosPublisher:
        pub = RosPublisher(self, topic, msgtype, qos or rz.DEFAULT_QOS, self._entity_id())
        self._entities.append(pub)
        return pub

    def create_subscription(self, topic: str, msgtype: str, callback, qos: rz.Qos | None = None,
                            raw: bool = False) -> RosSubscription:
        sub = RosSubscription(self, topic, msgtype, callback, qos or rz.DEFAULT_QOS, self._entity_id(), raw)
        self._entities.append(sub)
        return sub

    def tokens(self) -> list[str]:
        """This node's liveliness tokens (node first)."""
        return [self.node_token_key] + [e.token_key for e in self._entities]

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for e in reversed(self._entities):
            e.close()
        try:
            self._node_token.undeclare()
        except Exception as exc:  # noqa: BLE001 - closing twice, or after the session
            log.debug("undeclare/close: %s", exc)
        if self.own_session:
            try:
                self.session.close()
            except Exception as exc:  # noqa: BLE001 - closing twice, or after the session
                log.debug("undeclare/close: %s", exc)


def wait_for_tokens(session, pattern: str, predicate, timeout_s: float) -> list[str]:
    """Liveliness tokens matching ``pattern`` (e.g. ``@ros2_lv/0/**``) until ``predicate(tokens)`` holds
    or ``timeout_s`` passes; returns the tokens seen (to check a peer's publishers/subscriptions exist)."""
    seen: set[str] = set()
    deadline = time.time() + timeout_s
    while True:
        for reply in session.liveliness().get(pattern, timeout=1.0):
            try:
                seen.add(str(reply.ok.key_expr))
            except Exception as exc:  # noqa: BLE001 - closing twice, or after the session
                log.debug("undeclare/close: %s", exc)
        if predicate(seen) or time.time() > deadline:
            return sorted(seen)
        time.sleep(0.1)
