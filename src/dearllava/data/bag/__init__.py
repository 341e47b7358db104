"""ROS bags <-> iPlanner training data (needs the ``rosbags`` package).

* :func:`from_bag` (``dearllava data from-bag``): a recorded drive -> an iPlanner env folder.
* :class:`BagRecorder` and the ``make_*`` builders in :mod:`.messages`: write bags (ROS 1, ROS 2
  sqlite3, MCAP), e.g. a simulator drive.
"""

from dearllava.data.bag.ingest import BagTopics, FromBagConfig, FromBagResult, from_bag
from dearllava.data.bag.writer import BAG_STORAGES, BagRecorder

__all__ = ["BAG_STORAGES", "BagRecorder", "BagTopics", "FromBagConfig", "FromBagResult", "from_bag"]
