"""rmw_zenoh's wire format, written from its design document, without ROS: key expressions, liveliness
tokens, QoS strings, the sample attachment and the entity gid.

Source: ``docs/design.md`` of the ros2/rmw_zenoh repository (the May 2025 rewrite: sections "Topic and
Service name mapping to Zenoh key expressions", "Graph Cache", "Publishers") and the functions it names:
``TopicInfo``/``Entity`` (liveliness_utils.cpp: keys, tokens, ``mangle_name``, ``qos_to_keyexpr``, the gid
as XXH3-128 of the token), ``QoS`` (qos.cpp: rmw_zenoh's defaults and ``best_available_qos``) and
``AttachmentData`` (attachment_helpers.cpp). The formats were checked against the rmw_zenoh releases
listed in ``docs/robot.md``; no real ROS 2 node was available to test against here, so the golden values
in ``tests/robot/test_rmw_zenoh.py`` come from the design document's examples and from bytes captured
from ROS 2 nodes as others published them.

* Data key: ``<domain_id>/<fully qualified topic without leading '/'>/<DDS type name>/<RIHS01 hash>``,
  e.g. ``0/chatter/std_msgs::msg::dds_::String_/RIHS01_df66...``; the payload is the CDR message.
* Liveliness token of a node:
  ``@ros2_lv/<domain>/<zenoh id>/<node id>/<node id>/NN/<enclave>/<namespace>/<node name>``; of a
  publisher (``MP``) or subscription (``MS``): ``.../<node id>/<entity id>/MP/<enclave>/<namespace>/
  <node name>/<topic>/<type>/<hash>/<qos>``; in enclave, namespace, node name and topic every ``/``
  becomes ``%`` (an empty namespace or enclave is ``%``).
* QoS string ``R:D:H,depth:deadline_s,ns:lifespan_s,ns:liveliness,lease_s,lease_ns`` where a field equal
  to rmw_zenoh's default (reliable, volatile, keep-last 42, infinite durations, automatic) is left
  empty, after ``best_available_qos`` (system default -> rmw_zenoh's default; depth 0 -> 42).
* Attachment on every sample: sequence number (int64 LE, from 1), source timestamp (ns since the UNIX
  epoch, int64 LE), one byte 16 (the gid length, a zenoh-ext serialised sequence) and the 16-byte gid
  (XXH3-128 of the entity's liveliness token: low 64 bits then high 64 bits, little-endian).
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from functools import cache

from dearllava.errors import ConfigError, DataFormatError, echo

ADMIN_SPACE = "@ros2_lv"
NODE, PUBLISHER, SUBSCRIPTION, SERVICE, CLIENT = "NN", "MP", "MS", "SS", "SC"
ENTITY_KINDS = (NODE, PUBLISHER, SUBSCRIPTION, SERVICE, CLIENT)
GID_SIZE = 16
ATTACHMENT_SIZE = 8 + 8 + 1 + GID_SIZE

# rmw/types.h enum values (the numbers written in the QoS string)
RELIABILITY = {"system_default": 0, "reliable": 1, "best_effort": 2}
DURABILITY = {"system_default": 0, "transient_local": 1, "volatile": 2}
HISTORY = {"system_default": 0, "keep_last": 1, "keep_all": 2}
LIVELINESS = {"system_default": 0, "automatic": 1, "manual_by_topic": 3}
#: RMW_DURATION_INFINITE (rmw/time.h): seconds, nanoseconds.
DURATION_INFINITE = (9223372036, 854775807)
#: rmw_zenoh's defaults (qos.cpp), against which the QoS string is written.
ZENOH_DEFAULT_DEPTH = 42

_NAME_RE = re.compile(r"^/?[A-Za-z_~{}][A-Za-z0-9_~{}]*(/[A-Za-z_][A-Za-z0-9_]*)*$")
_NODE_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_TYPE_RE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/(msg|srv)/([A-Za-z][A-Za-z0-9_]*)$")


@dataclass(frozen=True)
class Qos:
    """A ROS 2 QoS profile (the fields rmw_zenoh encodes). Durations are ``(seconds, nanoseconds)``;
    ``None`` means the default (infinite)."""

    reliability: str = "reliable"
    durability: str = "volatile"
    history: str = "keep_last"
    depth: int = 10
    deadline: tuple[int, int] | None = None
    lifespan: tuple[int, int] | None = None
    liveliness: str = "automatic"
    liveliness_lease: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        for name, table in (("reliability", RELIABILITY), ("durability", DURABILITY), ("history", HISTORY),
                            ("liveliness", LIVELINESS)):
            if getattr(self, name) not in table:
                raise ConfigError(f"QoS {name} must be one of {sorted(table)}, got {echo(getattr(self, name))}")
        if not isinstance(self.depth, int) or self.depth < 0:
            raise ConfigError(f"QoS depth must be an integer >= 0, got {echo(self.depth)}")

    def adapted(self) -> Qos:
        """rmw_zenoh's ``best_available_qos``: system defaults become rmw_zenoh's defaults, depth 0 -> 42."""
        return Qos(
            reliability="reliable" if self.reliability == "system_default" else self.reliability,
            durability="volatile" if self.durability == "system_default" else self.durability,
            history="keep_last" if self.history == "system_default" else self.history,
            depth=ZENOH_DEFAULT_DEPTH if self.depth == 0 else self.depth,
            deadline=self.deadline, lifespan=self.lifespan,
            liveliness="automatic" if self.liveliness == "system_default" else self.liveliness,
            liveliness_lease=self.liveliness_lease,
        )

    def keyexpr(self) -> str:
        """The token's QoS chunk, as ``qos_to_keyexpr`` writes it (after :meth:`adapted`)."""
        q = self.adapted()

        def num(value: int, default: int) -> str:
            return "" if value == default else str(value)

        def dur(d: tuple[int, int] | None) -> tuple[str, str]:
            s, ns = DURATION_INFINITE if d is None or tuple(d) == (0, 0) else (int(d[0]), int(d[1]))
            return num(s, DURATION_INFINITE[0]), num(ns, DURATION_INFINITE[1])

        dl, ls, lease = dur(q.deadline), dur(q.lifespan), dur(q.liveliness_lease)
        return (f"{num(RELIABILITY[q.reliability], RELIABILITY['reliable'])}:"
                f"{num(DURABILITY[q.durability], DURABILITY['volatile'])}:"
                f"{num(HISTORY[q.history], HISTORY['keep_last'])},{num(q.depth, ZENOH_DEFAULT_DEPTH)}:"
                f"{dl[0]},{dl[1]}:{ls[0]},{ls[1]}:"
                f"{num(LIVELINESS[q.liveliness], LIVELINESS['automatic'])},{lease[0]},{lease[1]}")


#: rclpy's ``qos_profile_sensor_data`` (best effort, keep last 5): what camera drivers publish with.
SENSOR_QOS = Qos(reliability="best_effort", depth=5)
#: rclpy's default profile (reliable, volatile, keep last 10).
DEFAULT_QOS = Qos()


def mangle(name: str) -> str:
    """``mangle_name``: every ``/`` becomes ``%`` (the empty name becomes ``%``, as rcl's ``/``)."""
    return (name or "/").replace("/", "%")


def demangle(name: str) -> str:
    return name.replace("%", "/")


def check_type_name(msgtype: str) -> tuple[str, str, str]:
    """``"sensor_msgs/msg/Image"`` -> ``("sensor_msgs", "msg", "Image")``; ConfigError otherwise."""
    m = _TYPE_RE.match(msgtype or "")
    if not m:
        raise ConfigError(f"ROS type name must look like 'pkg/msg/Type', got {echo(msgtype)}")
    return m.group(1), m.group(2), m.group(3)


def dds_type_name(msgtype: str) -> str:
    """``"std_msgs/msg/String"`` -> ``"std_msgs::msg::dds_::String_"`` (the type as declared in DDS)."""
    pkg, kind, name = check_type_name(msgtype)
    return f"{pkg}::{kind}::dds_::{name}_"


@cache
def typestore(distro: str = "jazzy"):
    """rosbags' type store of a ROS 2 distribution (message classes, CDR, RIHS01 hashes)."""
    from rosbags.typesys import Stores, get_typestore

    stores = {"humble": Stores.ROS2_HUMBLE, "jazzy": Stores.ROS2_JAZZY, "kilted": Stores.ROS2_KILTED,
              "latest": Stores.LATEST}
    if distro not in stores:
        raise ConfigError(f"ROS 2 distribution must be one of {sorted(stores)}, got {echo(distro)}")
    return get_typestore(stores[distro])


@cache
def type_hash(msgtype: str, distro: str = "jazzy") -> str:
    """The RIHS01 type hash (REP-2016) of ``msgtype``, computed by rosbags from the message definitions."""
    check_type_name(msgtype)
    store = typestore(distro)
    if msgtype not in store.fielddefs:
        raise ConfigError(f"unknown ROS message type {echo(msgtype)} (not in rosbags' {distro} type store)")
    return store.hash_rihs01(msgtype)


def fully_qualified(name: str, namespace: str = "/") -> str:
    """A topic's fully qualified name: absolute names stay, relative ones go under ``namespace``.

    Raises ConfigError for a name ROS would refuse (empty chunks, a leading digit, odd characters)."""
    if not name or not _NAME_RE.match(name) or name.endswith("/") or "//" in name:
        raise ConfigError(f"invalid ROS topic name {echo(name)}")
    if name.startswith("~"):
        raise ConfigError(f"private topic names ('~') are not supported: {echo(name)}")
    if name.startswith("/"):
        return name
    ns = namespace.rstrip("/")
    return f"{ns}/{name}" if ns else f"/{name}"


def check_namespace(namespace: str) -> str:
    if namespace in ("", "/"):
        return "/"
    if not namespace.startswith("/") or not _NAME_RE.match(namespace) or namespace.endswith("/"):
        raise ConfigError(f"invalid ROS namespace {echo(namespace)} (absolute, like '/robot1')")
    return namespace


def check_node_name(name: str) -> str:
    if not _NODE_RE.match(name or ""):
        raise ConfigError(f"invalid ROS node name {echo(name)} (letters, digits, '_'; no leading digit)")
    return name


def topic_key(domain_id: int, topic: str, msgtype: str, hash_: str | None = None, namespace: str = "/") -> str:
    """The data key expression of a topic (``TopicInfo``): slashes at both ends of the name stripped."""
    fqn = fully_qualified(topic, namespace)
    return f"{int(domain_id)}/{fqn.strip('/')}/{dds_type_name(msgtype)}/{hash_ or type_hash(msgtype)}"


def node_token(domain_id: int, zid: str, node_id: int, namespace: str, node_name: str, enclave: str = "/") -> str:
    """Liveliness token of a node (kind ``NN``; its entity id is its node id)."""
    return "/".join([ADMIN_SPACE, str(int(domain_id)), str(zid), str(node_id), str(node_id), NODE, mangle(enclave),
                     mangle(check_namespace(namespace)), mangle(check_node_name(node_name))])


def entity_token(domain_id: int, zid: str, node_id: int, entity_id: int, kind: str, namespace: str, node_name: str,
                 topic: str, msgtype: str, qos: Qos, hash_: str | None = None, enclave: str = "/") -> str:
    """Liveliness token of a publisher (``MP``), subscription (``MS``), service (``SS``) or client (``SC``)."""
    if kind not in (PUBLISHER, SUBSCRIPTION, SERVICE, CLIENT):
        raise ConfigError(f"entity kind must be MP, MS, SS or SC, got {echo(kind)}")
    ns = check_namespace(namespace)
    fqn = fully_qualified(topic, ns)
    return "/".join([ADMIN_SPACE, str(int(domain_id)), str(zid), str(node_id), str(entity_id), kind, mangle(enclave),
                     mangle(ns), mangle(check_node_name(node_name)), mangle(fqn), mangle(dds_type_name(msgtype)),
                     mangle(hash_ or type_hash(msgtype)), qos.keyexpr()])


@dataclass(frozen=True)
class Token:
    """A liveliness token read back (:func:`parse_token`)."""

    domain_id: int
    zid: str
    node_id: str
    entity_id: str
    kind: str
    enclave: str
    namespace: str
    node_name: str
    topic: str | None = None
    dds_type: str | None = None
    type_hash: str | None = None
    qos: str | None = None
    extra: tuple[str, ...] = ()


def parse_token(key: str) -> Token:
    """Read a liveliness token (``Entity::make(keyexpr)``); DataFormatError names what is wrong.

    Tokens of newer rmw_zenoh releases may carry further chunks after the QoS (e.g. ``backends:cpu:``
    in the 0.10 line); they are kept in ``extra``."""
    parts = key.split("/")
    if len(parts) < 9 or parts[0] != ADMIN_SPACE or any(p == "" for p in parts):
        raise DataFormatError(f"not an rmw_zenoh liveliness token: {echo(key)}")
    kind = parts[5]
    if kind not in ENTITY_KINDS:
        raise DataFormatError(f"liveliness token with unknown entity kind {echo(kind)}: {echo(key)}")
    try:
        domain = int(parts[1])
    except ValueError:
        raise DataFormatError(f"liveliness token with a non-numeric domain id: {echo(key)}") from None
    base = {"domain_id": domain, "zid": parts[2], "node_id": parts[3], "entity_id": parts[4], "kind": kind,
            "enclave": demangle(parts[6]), "namespace": demangle(parts[7]), "node_name": demangle(parts[8])}
    if kind == NODE:
        if len(parts) != 9:
            raise DataFormatError(f"node liveliness token with extra chunks: {echo(key)}")
        return Token(**base)
    if len(parts) < 13:
        raise DataFormatError(f"entity liveliness token without topic, type, hash and QoS: {echo(key)}")
    return Token(**base, topic=demangle(parts[9]), dds_type=demangle(parts[10]), type_hash=parts[11], qos=parts[12],
                 extra=tuple(parts[13:]))


def gid(token: str) -> bytes:
    """The entity's 16-byte gid: XXH3-128 of its liveliness token, low 64 bits first, little-endian."""
    import xxhash

    return xxhash.xxh3_128_intdigest(token.encode()).to_bytes(GID_SIZE, "little")


@dataclass(frozen=True)
class Attachment:
    """The attachment of every published sample (``AttachmentData``)."""

    sequence_number: int
    source_timestamp_ns: int
    gid: bytes

    def encode(self) -> bytes:
        if len(self.gid) != GID_SIZE:
            raise ConfigError(f"gid must be {GID_SIZE} bytes, got {len(self.gid)}")
        return struct.pack("<qqB", self.sequence_number, self.source_timestamp_ns, GID_SIZE) + bytes(self.gid)

    @classmethod
    def decode(cls, data: bytes) -> Attachment:
        data = bytes(data)
        if len(data) != ATTACHMENT_SIZE or data[16] != GID_SIZE:
            raise DataFormatError(f"rmw_zenoh attachment must be {ATTACHMENT_SIZE} bytes (int64 seq, int64 "
                                  f"stamp, 0x10, 16-byte gid), got {len(data)} bytes: {data[:40].hex()}")
        seq, stamp, _ = struct.unpack("<qqB", data[:17])
        return cls(seq, stamp, data[17:])
