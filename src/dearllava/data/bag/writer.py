"""Write ROS bags (ROS 1 ``.bag``, ROS 2 sqlite3, ROS 2 MCAP) with rosbags' writers.

Used to record a simulator drive as a bag (the tests of ``dearllava data from-bag`` do this)::

    with BagRecorder(path, "mcap") as bag:
        ts = bag.typestore
        bag.write("/odom", ODOMETRY, make_odometry(ts, T, stamp), stamp)

Message types are the ROS 2 names (``sensor_msgs/msg/Image``); ROS 1 bags store them as
``sensor_msgs/Image`` with ROS 1 definitions (``tf2_msgs/TFMessage`` is registered from its
``.msg`` text, which rosbags' ROS 1 type store lacks).
"""

from __future__ import annotations

from pathlib import Path

from dearllava.data.bag.messages import TF_MESSAGE, TF_MESSAGE_MSG
from dearllava.errors import ConfigError

BAG_STORAGES = ("rosbag1", "sqlite3", "mcap")


def _rosbags():
    try:
        import rosbags  # noqa: F401
    except ImportError:
        raise ConfigError("ROS bags need the 'rosbags' package: pip install rosbags") from None


class BagRecorder:
    """Context manager writing one bag.

    Args:
        path: ``.bag`` file (``storage="rosbag1"``) or ROS 2 bag directory (``"sqlite3"``, ``"mcap"``);
            must not exist yet.
        storage: ``"rosbag1"``, ``"sqlite3"`` or ``"mcap"``.
        distro: ROS 2 type store used for definitions and hashes (``"jazzy"`` default).
    """

    def __init__(self, path, storage: str = "mcap", distro: str = "jazzy"):
        _rosbags()
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        if storage not in BAG_STORAGES:
            raise ConfigError(f"bag storage must be one of {', '.join(BAG_STORAGES)}, got {storage!r}")
        self.path = Path(path)
        self.storage = storage
        if storage == "rosbag1":
            self.typestore = get_typestore(Stores.ROS1_NOETIC)
            self.typestore.register(get_types_from_msg(TF_MESSAGE_MSG, TF_MESSAGE))
        else:
            store = getattr(Stores, f"ROS2_{distro.upper()}", None)
            if store is None:
                raise ConfigError(f"unknown ROS 2 distribution {distro!r}")
            self.typestore = get_typestore(store)
        self._writer = None
        self._connections: dict[str, object] = {}

    def __enter__(self) -> BagRecorder:  # noqa: PYI034 - typing.Self needs Python 3.11
        if self.storage == "rosbag1":
            from rosbags.rosbag1 import Writer

            self._writer = Writer(self.path)
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer

            plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
            self._writer = Writer(self.path, version=Writer.VERSION_LATEST, storage_plugin=plugin)
        self._writer.open()
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        self._writer.close()
        return False

    def write(self, topic: str, msgtype: str, msg, timestamp_ns: int) -> None:
        """Serialise ``msg`` (built with :attr:`typestore`) and append it with bag time ``timestamp_ns``."""
        conn = self._connections.get(topic)
        if conn is None:
            kwargs = {"latching": 1} if self.storage == "rosbag1" and topic.endswith("tf_static") else {}
            conn = self._writer.add_connection(topic, msgtype, typestore=self.typestore, **kwargs)
            self._connections[topic] = conn
        if self.storage == "rosbag1":
            data = self.typestore.serialize_ros1(msg, msgtype)
        else:
            data = self.typestore.serialize_cdr(msg, msgtype)
        self._writer.write(conn, int(timestamp_ns), data)
