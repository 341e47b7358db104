"""``from_bag``: turn a recorded drive (ROS 1 ``.bag``, ROS 2 sqlite3 or MCAP) into an iPlanner env folder.

What it reads (topic names in :class:`BagTopics`, defaults = the ZED ROS 2 wrapper's):

* depth images (``sensor_msgs/Image`` 16UC1 / mono16 millimetres or 32FC1 metres, or
  ``sensor_msgs/CompressedImage`` ``compressedDepth`` PNG), stamped by ``header.stamp``;
* the depth camera's ``sensor_msgs/CameraInfo`` (K and the image size of the first message);
* odometry ``nav_msgs/Odometry`` (or ``PoseStamped`` / ``PoseWithCovarianceStamped``) = ``T_odom_child``;
* TF (``/tf_static`` by default) for ``T_base_camera``: the chain from the base frame (the odometry's
  ``child_frame_id`` unless ``base_frame`` is given) to the depth image's ``header.frame_id``
  (which must be the optical frame, as REP 103 requires of image frames);
* optionally colour images (``topics.rgb``) of the same size as the depth images.

What it writes (:class:`~dearllava.data.iplanner_format.EnvFolderWriter`, the layout ``collect``
writes and the trainer reads): ``depth/<i>.png`` (uint16 mm), ``camera/<i>.png`` (with ``rgb``),
``odom_ground_truth.txt`` (``T_odom_base`` at each frame's stamp), ``depth_intrinsic.txt``,
``camera_extrinsic.txt``, ``maps/*/tsdf1_*`` and ``from_bag.json`` (this run's report).

Synchronisation: a depth frame at stamp ``t`` is matched when the nearest odometry stamp lies
within ``sync_tolerance_s``; its pose is the odometry pose at exactly ``t`` when one is stamped so,
else interpolated (linear position, slerp rotation) between the odometry messages just before and
after ``t`` when they are at most ``2 * sync_tolerance_s`` apart, else the nearest pose. Frames
without a match are dropped and listed in the report, never paired with a far pose.

Frame spacing (as ``collect``'s ``frame_spacing_m``): a matched frame is kept when the base has
moved ``frame_spacing_m`` in the plane since the last kept frame (or turned ``frame_rotation_rad``,
when > 0); ``frame_spacing_m = 0`` keeps every matched frame.

Cost map: the depth of the kept frames (``map_frames="all"``: every matched frame), valid and no
farther than ``map_max_depth_m``, is back-projected, moved to the odom frame with the frame's pose
and the extrinsic, voxel-filtered and split into obstacle / ground points by height
(:func:`~dearllava.costmap.build.split_terrain`); :func:`~dearllava.costmap.build.costmap_from_point_clouds`
then builds the ESDF cost map (cells never seen count as obstacles, as in iPlanner).
"""

from __future__ import annotations

import json
import logging
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from dearllava.costmap import CostMapConfig
from dearllava.data.bag import messages as M
from dearllava.data.iplanner_format import IPLANNER_MAP_NAME, RGB_DIR, EnvFolderWriter
from dearllava.errors import ConfigError, DataFormatError, DearLlavaError

log = logging.getLogger(__name__)

REPORT_FILE = "from_bag.json"
MAX_LISTED = 5  # unmatched stamps named in the one-line summary


@dataclass
class BagTopics:
    """Topic names read from the bag; the same defaults as ``robot.yaml`` (:mod:`dearllava.robot.config`).

    Camera topics are the ZED ROS 2 wrapper's (``zed`` camera, ``zed_node``); odometry is the base's
    ``/odom``. A ZED-only recording has the camera's own odometry instead: ``/zed/zed_node/odom`` of
    ``zed_camera_link`` (use ``base_frame="base_link"`` to move it to the base through TF). Colour:
    ``/zed/zed_node/rgb/color/rect/image`` (wrapper 5.x) or ``/zed/zed_node/rgb/image_rect_color`` (4.x).
    Check ``ros2 bag info``.
    """

    depth: str = "/zed/zed_node/depth/depth_registered"
    camera_info: str = "/zed/zed_node/depth/camera_info"
    odometry: str = "/odom"
    tf: tuple[str, ...] = ("/tf_static",)
    rgb: str | None = None


@dataclass
class FromBagConfig:
    """Options of :func:`from_bag` (seconds, metres, radians).

    Attributes:
        topics: topic names.
        sync_tolerance_s: largest odometry-to-depth stamp difference accepted.
        frame_spacing_m, frame_rotation_rad: keep a frame after this planar motion / turn (see module doc).
        base_frame: the robot base frame of the odometry (default: the odometry's ``child_frame_id``;
            another name composes the odometry with TF ``child -> base``).
        camera_frame: the depth camera's optical frame (default: the depth images' ``header.frame_id``).
        extrinsic: ``T_base_camera`` as iPlanner's ``[qx, qy, qz, qw, tx, ty, tz]``; skips TF.
        map_max_depth_m: farthest depth used for the map (stereo depth is poor far away).
        map_frames: ``"kept"`` or ``"all"`` matched frames feed the map.
        map_pixel_stride: use every n-th pixel row/column for the map.
        cloud_voxel_m: voxel filter of the accumulated cloud (default half the map resolution).
        cloud_points: points stored in ``maps/cloud`` (a random subset; visualisation only).
        costmap: cost-map settings (ground height ``ground_z`` is in the odom frame).
        map_name: map name under ``maps/`` (iPlanner's trainer reads ``tsdf1``).
        track_free_radius_m: the floor within this radius of every odometry pose (the base frame's
            origin, on the floor) counts as seen ground: the robot drove there. A forward-looking camera
            never sees the floor under and just in front of the robot, which would otherwise be
            unknown, i.e. obstacle, at the start of the drive. 0 disables (iPlanner's rule only).
    """

    topics: BagTopics = field(default_factory=BagTopics)
    sync_tolerance_s: float = 0.05
    frame_spacing_m: float = 0.4
    frame_rotation_rad: float = 0.0
    base_frame: str | None = None
    camera_frame: str | None = None
    extrinsic: tuple[float, ...] | None = None
    map_max_depth_m: float = 10.0
    map_frames: str = "kept"
    map_pixel_stride: int = 1
    cloud_voxel_m: float | None = None
    cloud_points: int = 50000
    costmap: CostMapConfig = field(default_factory=CostMapConfig)
    map_name: str = IPLANNER_MAP_NAME
    track_free_radius_m: float = 0.3

    def __post_init__(self) -> None:
        if not self.sync_tolerance_s > 0:
            raise ConfigError(f"sync_tolerance_s must be > 0, got {self.sync_tolerance_s}")
        if self.frame_spacing_m < 0 or self.frame_rotation_rad < 0:
            raise ConfigError("frame_spacing_m and frame_rotation_rad must be >= 0")
        if self.map_frames not in ("kept", "all"):
            raise ConfigError(f"map_frames must be 'kept' or 'all', got {self.map_frames!r}")
        if self.map_pixel_stride < 1 or not self.map_max_depth_m > 0 or self.track_free_radius_m < 0:
            raise ConfigError("need map_pixel_stride >= 1, map_max_depth_m > 0 and track_free_radius_m >= 0")
        if self.extrinsic is not None and len(self.extrinsic) != 7:
            raise ConfigError(f"extrinsic must be 7 values [qx, qy, qz, qw, tx, ty, tz], got {self.extrinsic}")


@dataclass
class FromBagResult:
    """What :func:`from_bag` did; saved as ``from_bag.json`` in the output folder."""

    path: str
    bag: str
    frames: int
    depth_messages: int
    matched: int
    unmatched_stamps: list[str]
    duplicate_stamps: int
    skipped_by_spacing: int
    interpolated: int
    odometry_messages: int
    odometry_span: tuple[str, str]
    depth_span: tuple[str, str]
    base_frame: str
    camera_frame: str
    odom_frame: str
    image_size: tuple[int, int]
    intrinsics: tuple[float, float, float, float]
    extrinsic: list[float]
    rgb: bool
    rgb_note: str
    map_shape: tuple[int, int]
    map_resolution: float
    map_frames: int
    cloud_points: int
    config: dict

    def to_dict(self) -> dict:
        return asdict(self)

    def summary(self) -> str:
        """One or two lines for the terminal."""
        text = (f"wrote {self.frames} frames to {self.path} from {self.depth_messages} depth messages "
                f"({self.matched} with odometry, {self.skipped_by_spacing} skipped by spacing); cost map "
                f"{self.map_shape[0]}x{self.map_shape[1]} at {self.map_resolution:g} m from {self.map_frames} frames")
        if self.unmatched_stamps:
            shown = ", ".join(self.unmatched_stamps[:MAX_LISTED])
            more = f" and {len(self.unmatched_stamps) - MAX_LISTED} more" if len(self.unmatched_stamps) > MAX_LISTED else ""
            text += (f"\n{len(self.unmatched_stamps)} depth frames had no odometry within "
                     f"{self.config['sync_tolerance_s']:g} s and were dropped: stamps {shown}{more}")
        if self.rgb_note:
            text += f"\n{self.rgb_note}"
        return text


# ------------------------------------------------------------------------------------ bag access
def resolve_bag(path) -> Path:
    """The path AnyReader opens: a ``.bag`` file or a ROS 2 bag folder (a ``.db3``/``.mcap`` inside one is accepted)."""
    p = Path(path)
    if not p.exists():
        raise DataFormatError(f"{p}: bag not found")
    if p.is_file() and p.suffix in (".db3", ".mcap"):
        if (p.parent / "metadata.yaml").is_file():
            return p.parent
        raise DataFormatError(f"{p}: a ROS 2 bag needs its folder with metadata.yaml (found none next to the file)")
    if p.is_dir() and not (p / "metadata.yaml").is_file():
        raise DataFormatError(f"{p}: not a ROS 2 bag folder (metadata.yaml missing)")
    if p.is_file() and p.suffix != ".bag":
        raise DataFormatError(f"{p}: not a ROS bag (expected a .bag file or a ROS 2 bag folder)")
    return p


_RECOVER = {"rosbag1": "; `rosbag reindex` rebuilds a missing index", "mcap": "; `mcap recover` rewrites an unfinished file"}


def _storage(path: Path) -> str:
    if path.suffix == ".bag":
        return "rosbag1"
    return "mcap" if any(path.glob("*.mcap")) else "sqlite3"


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


class _Bag:
    """AnyReader with every library error turned into one DataFormatError naming the bag (and where it stopped)."""

    def __init__(self, path: Path):
        try:
            from rosbags.highlevel import AnyReader
            from rosbags.typesys import Stores, get_typestore
        except ImportError:
            raise ConfigError("from-bag needs the 'rosbags' package: pip install rosbags") from None
        self.path = path
        try:
            self.reader = AnyReader([path], default_typestore=get_typestore(Stores.LATEST))
            self.reader.open()
        except DearLlavaError:
            raise
        except Exception as exc:  # noqa: BLE001 - rosbags raises many types for a broken file (ReaderError, sqlite, ...)
            raise DataFormatError(f"{path}: unreadable bag (truncated or corrupt?{_RECOVER.get(_storage(path), '')}): "
                                  f"{_one_line(exc)}") from None
        self.topics: dict[str, list] = {}
        for c in self.reader.connections:
            self.topics.setdefault(c.topic, []).append(c)

    def close(self) -> None:
        try:
            self.reader.close()
        except Exception as exc:  # noqa: BLE001 - closing a broken reader must not mask the first error
            log.debug("closing %s: %s", self.path, exc)

    def msgtype(self, topic: str) -> str:
        return M.normalise_msgtype(self.topics[topic][0].msgtype)

    def messages(self, topics):
        """Yield ``(topic, bag_time_ns, msg)`` in bag order; reading errors name the last good message."""
        conns = [c for t in topics for c in self.topics.get(t, [])]
        last = None
        it = self.reader.messages(connections=conns)
        while True:
            try:
                item = next(it)
            except StopIteration:
                return
            except Exception as exc:  # noqa: BLE001 - a truncated file fails in the storage layer (any type)
                raise DataFormatError(f"{self.path}: unreadable bag{self._after(last)}: {_one_line(exc)}") from None
            conn, t, raw = item
            try:
                msg = self.reader.deserialize(raw, conn.msgtype)
            except Exception as exc:  # noqa: BLE001 - a cut message fails inside the CDR/ROS 1 decoder
                raise DataFormatError(f"{self.path}: undecodable message on {conn.topic} at bag time "
                                      f"{M.fmt_stamp(t)}: {_one_line(exc)}") from None
            last = (conn.topic, t)
            yield conn.topic, t, msg

    @staticmethod
    def _after(last) -> str:
        return "" if last is None else f" (truncated or corrupt after {last[0]} at bag time {M.fmt_stamp(last[1])})"


def _stamp(msg, bag_time: int) -> int:
    """``header.stamp`` in ns; a zero stamp (some drivers) falls back to the bag time."""
    ns = M.stamp_ns(msg)
    return ns if ns > 0 else int(bag_time)


# -------------------------------------------------------------------------------- synchronisation
@dataclass
class Match:
    index: int  # position in the depth stamp list
    stamp: int
    T_odom_base: np.ndarray
    interpolated: bool


def interpolate_pose(T0: np.ndarray, T1: np.ndarray, s: float) -> np.ndarray:
    """Pose a fraction ``s`` from ``T0`` to ``T1``: linear translation, slerp rotation."""
    from scipy.spatial.transform import Rotation

    r0 = Rotation.from_matrix(T0[:3, :3])
    rel = (r0.inv() * Rotation.from_matrix(T1[:3, :3])).as_rotvec()
    T = np.eye(4)
    T[:3, :3] = (r0 * Rotation.from_rotvec(s * rel)).as_matrix()
    T[:3, 3] = (1.0 - s) * T0[:3, 3] + s * T1[:3, 3]
    return T


def synchronise(depth_stamps: list[int], odom_stamps: np.ndarray, odom_poses: np.ndarray,
                tolerance_s: float) -> tuple[list[Match], list[int]]:
    """Match depth stamps (ns) to odometry (sorted unique stamps ``[N]`` ns, poses ``[N, 4, 4]``).

    Returns ``(matches, unmatched depth indices)``; the rule is in the module docstring.
    """
    tol = round(tolerance_s * 1e9)
    n = len(odom_stamps)
    matches, unmatched = [], []
    for i, t in enumerate(depth_stamps):
        k = int(np.searchsorted(odom_stamps, t))
        if k < n and odom_stamps[k] == t:
            matches.append(Match(i, t, odom_poses[k], False))
            continue
        before = k - 1 if k > 0 else None
        after = k if k < n else None
        gaps = [abs(t - int(odom_stamps[j])) for j in (before, after) if j is not None]
        if not gaps or min(gaps) > tol:
            unmatched.append(i)
            continue
        if before is not None and after is not None and int(odom_stamps[after] - odom_stamps[before]) <= 2 * tol:
            t0, t1 = int(odom_stamps[before]), int(odom_stamps[after])
            T = interpolate_pose(odom_poses[before], odom_poses[after], (t - t0) / (t1 - t0))
            matches.append(Match(i, t, T, True))
        else:
            j = before if after is None or (before is not None and t - odom_stamps[before] <= odom_stamps[after] - t) \
                else after
            matches.append(Match(i, t, odom_poses[j], False))
    return matches, unmatched


def select_spaced(matches: list[Match], spacing_m: float, rotation_rad: float = 0.0) -> list[Match]:
    """Matched frames (in stamp order) at least ``spacing_m`` apart in the plane (or turned ``rotation_rad``)."""
    if spacing_m <= 0 and rotation_rad <= 0:
        return list(matches)
    kept: list[Match] = []
    for m in matches:
        if not kept:
            kept.append(m)
            continue
        last = kept[-1].T_odom_base
        moved = float(np.hypot(*(m.T_odom_base[:2, 3] - last[:2, 3])))
        turned = 0.0
        if rotation_rad > 0:
            R = last[:3, :3].T @ m.T_odom_base[:3, :3]
            turned = float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
        if (spacing_m > 0 and moved >= spacing_m) or (rotation_rad > 0 and turned >= rotation_rad):
            kept.append(m)
    return kept


# ------------------------------------------------------------------------------------------- TF
def transform_chain(edges: dict[tuple[str, str], np.ndarray], source: str, target: str) -> np.ndarray | None:
    """``T_source_target`` through the TF tree (edges ``(parent, child) -> T_parent_child``), or None."""
    from dearllava.geometry.frames import invert_transform

    if source == target:
        return np.eye(4)
    adj: dict[str, list[tuple[str, np.ndarray]]] = {}
    for (parent, child), T in edges.items():
        adj.setdefault(parent, []).append((child, T))
        adj.setdefault(child, []).append((parent, invert_transform(T)))
    seen = {source: np.eye(4)}
    queue = deque([source])
    while queue:
        f = queue.popleft()
        for g, T in adj.get(f, []):
            if g not in seen:
                seen[g] = seen[f] @ T
                if g == target:
                    return seen[g]
                queue.append(g)
    return None


# ---------------------------------------------------------------------------------------- clouds
class CloudAccumulator:
    """World points voxel-filtered as they arrive (one point, the first, per voxel)."""

    def __init__(self, voxel_m: float, merge_every: int = 20):
        self.voxel = float(voxel_m)
        self._parts: list[np.ndarray] = []
        self._merged = np.zeros((0, 3))
        self._merge_every = merge_every

    def _filter(self, p: np.ndarray) -> np.ndarray:
        if len(p) == 0:
            return p
        k = np.floor(p / self.voxel).astype(np.int64) + (1 << 20)
        key = (k[:, 0] << 42) | (k[:, 1] << 21) | k[:, 2]
        _, first = np.unique(key, return_index=True)
        return p[np.sort(first)]

    def add(self, points: np.ndarray) -> None:
        self._parts.append(self._filter(points))
        if len(self._parts) >= self._merge_every:
            self._merge()

    def _merge(self) -> None:
        if self._parts:
            self._merged = self._filter(np.concatenate([self._merged, *self._parts]))
            self._parts = []

    def points(self) -> np.ndarray:
        self._merge()
        return self._merged


def depth_to_world_points(depth: np.ndarray, camera, T_odom_camera: np.ndarray, max_depth: float,
                          stride: int = 1) -> np.ndarray:
    """Valid depth pixels (0 < z <= max_depth) back-projected and moved to the odom frame, ``[N, 3]``."""
    from dearllava.geometry.frames import transform_points

    d = depth[::stride, ::stride]
    v, u = np.nonzero((d > 0) & (d <= max_depth))
    pts = camera.backproject_pixels(u * stride, v * stride, d[v, u])
    return transform_points(T_odom_camera, pts)


def track_points(poses: np.ndarray, radius: float, resolution: float) -> np.ndarray:
    """Floor points on a disc of ``radius`` around each pose ``[N, 4, 4]`` (at the pose's z), ``[M, 3]``."""
    if len(poses) == 0:
        return np.zeros((0, 3))
    xyz = poses[:, :3, 3]
    keep = [0]
    for i in range(1, len(xyz)):  # thin the track to poses half a cell apart
        if np.linalg.norm(xyz[i, :2] - xyz[keep[-1], :2]) >= resolution / 2:
            keep.append(i)
    xyz = xyz[keep]
    step = resolution / 2
    g = np.arange(-radius, radius + 1e-9, step)
    dx, dy = np.meshgrid(g, g, indexing="ij")
    disc = np.stack([dx.ravel(), dy.ravel()], 1)
    disc = disc[np.hypot(disc[:, 0], disc[:, 1]) <= radius]
    pts = np.repeat(xyz, len(disc), axis=0)
    pts[:, :2] += np.tile(disc, (len(xyz), 1))
    return pts


# ------------------------------------------------------------------------------------------ main
def _require_topic(bag: _Bag, topic: str, role: str, types: tuple[str, ...], hint: str = "") -> None:
    if topic not in bag.topics:
        have = sorted(bag.topics)
        listed = ", ".join(have[:12]) + (f" and {len(have) - 12} more" if len(have) > 12 else "")
        raise DataFormatError(f"{bag.path}: no topic {topic} ({role}){hint}; the bag has: {listed or 'no topics'}")
    mt = bag.msgtype(topic)
    if mt not in types:
        raise DataFormatError(f"{topic}: {role} topic has type {mt}, expected {' or '.join(types)}")
    if sum(c.msgcount for c in bag.topics[topic]) == 0:
        raise DataFormatError(f"{topic}: {role} topic has no messages in {bag.path}")


def from_bag(bag_path, out_dir, config: FromBagConfig | None = None) -> FromBagResult:
    """Read ``bag_path`` and write an iPlanner env folder to ``out_dir`` (see the module docstring).

    Raises :class:`DataFormatError` (one line naming the topic or stamp) for a missing topic, an
    unknown encoding, no odometry overlap, a missing transform or an unreadable (truncated) bag.
    """
    from dearllava.costmap.build import costmap_from_point_clouds, split_terrain
    from dearllava.geometry.frames import extrinsic7_to_matrix, matrix_to_extrinsic7, matrix_to_pose7

    config = config or FromBagConfig()
    tp = config.topics
    path = resolve_bag(bag_path)
    bag = _Bag(path)
    try:
        _require_topic(bag, tp.depth, "depth", M.DEPTH_TYPES)
        _require_topic(bag, tp.camera_info, "camera info", (M.CAMERA_INFO,))
        _require_topic(bag, tp.odometry, "odometry", M.POSE_TYPES)
        if tp.rgb:
            _require_topic(bag, tp.rgb, "colour", M.RGB_TYPES)
        tf_topics = [t for t in tp.tf if t in bag.topics]
        if config.extrinsic is None:
            if not tp.tf:
                raise ConfigError("no TF topic and no extrinsic given: T_base_camera is unknown")
            if not tf_topics:
                _require_topic(bag, tp.tf[0], "TF", (M.TF_MESSAGE,), " (for the camera extrinsic; or pass --extrinsic)")
            for t in tf_topics:
                _require_topic(bag, t, "TF", (M.TF_MESSAGE,))
        depth_type, odom_type = bag.msgtype(tp.depth), bag.msgtype(tp.odometry)

        # ---- pass 1: stamps, odometry, camera info, TF
        depth_stamps: list[int] = []
        rgb_stamps: list[int] = []
        odom: list[tuple[int, np.ndarray]] = []
        odom_frames: tuple[str, str] | None = None
        info_msg = None
        camera_frame_msg = None
        edges: dict[tuple[str, str], np.ndarray] = {}
        wanted = [tp.depth, tp.camera_info, tp.odometry, *tf_topics, *([tp.rgb] if tp.rgb else [])]
        for topic, t, msg in bag.messages(wanted):
            if topic == tp.depth:
                depth_stamps.append(_stamp(msg, t))
                if camera_frame_msg is None:
                    camera_frame_msg = M.frame_name(msg.header.frame_id)
            elif topic == tp.odometry:
                frame, child, T = M.pose_from_message(msg, odom_type, topic)
                odom.append((_stamp(msg, t), T))
                if odom_frames is None:
                    odom_frames = (frame, child)
            elif topic == tp.camera_info:
                if info_msg is None:
                    info_msg = msg
            elif tp.rgb and topic == tp.rgb:
                rgb_stamps.append(_stamp(msg, t))
            else:
                for parent, child, T in M.tf_edges(msg, topic):
                    edges[(parent, child)] = T
        if not depth_stamps or info_msg is None or not odom:
            missing = tp.depth if not depth_stamps else (tp.camera_info if info_msg is None else tp.odometry)
            raise DataFormatError(f"{missing}: no messages could be read from {path}")
        camera = M.camera_from_info(info_msg, tp.camera_info)
        odom_frame, odom_child = odom_frames

        # ---- frames and extrinsic
        base = config.base_frame or odom_child
        if not base:
            raise DataFormatError(f"{tp.odometry}: odometry has no child_frame_id; pass --base-frame")
        cam_frame = config.camera_frame or camera_frame_msg
        T_child_base = np.eye(4)
        if odom_child and base != odom_child:
            chain = transform_chain(edges, odom_child, base)
            if chain is None:
                raise DataFormatError(f"{', '.join(tp.tf)}: no transform from the odometry's child frame "
                                      f"'{odom_child}' to base frame '{base}'")
            T_child_base = chain
        if config.extrinsic is not None:
            T_base_camera = extrinsic7_to_matrix(np.asarray(config.extrinsic, dtype=np.float64))
        else:
            if not cam_frame:
                raise DataFormatError(f"{tp.depth}: depth images have no header.frame_id; pass --camera-frame")
            T_base_camera = transform_chain(edges, base, cam_frame)
            if T_base_camera is None:
                frames = sorted({f for e in edges for f in e})
                raise DataFormatError(f"{', '.join(tf_topics)}: no transform chain from base frame '{base}' to camera "
                                      f"frame '{cam_frame}' (frames: {', '.join(frames[:12]) or 'none'})")
            if T_base_camera[2, 2] > 0.7:  # optical z (viewing direction) points up: a body frame, not optical
                log.warning("camera frame '%s' looks up (its z axis is the base's +z): depth images must be in "
                            "the optical frame (z forward, x right, y down); see --camera-frame", cam_frame)

        # ---- synchronise and space
        order = sorted(range(len(odom)), key=lambda j: odom[j][0])
        o_stamps, o_poses, last = [], [], None
        for j in order:
            if odom[j][0] != last:
                o_stamps.append(odom[j][0])
                o_poses.append(odom[j][1] @ T_child_base)
                last = odom[j][0]
        o_stamps_arr = np.asarray(o_stamps, dtype=np.int64)
        o_poses_arr = np.stack(o_poses)
        seen: set[int] = set()
        unique_idx = []
        for i in sorted(range(len(depth_stamps)), key=lambda i: depth_stamps[i]):
            if depth_stamps[i] not in seen:
                seen.add(depth_stamps[i])
                unique_idx.append(i)
        duplicates = len(depth_stamps) - len(unique_idx)
        matches_u, unmatched_u = synchronise([depth_stamps[i] for i in unique_idx], o_stamps_arr, o_poses_arr,
                                             config.sync_tolerance_s)
        matches = [Match(unique_idx[m.index], m.stamp, m.T_odom_base, m.interpolated) for m in matches_u]
        unmatched = [unique_idx[i] for i in unmatched_u]
        d_span = (M.fmt_stamp(min(depth_stamps)), M.fmt_stamp(max(depth_stamps)))
        o_span = (M.fmt_stamp(o_stamps[0]), M.fmt_stamp(o_stamps[-1]))
        if not matches:
            raise DataFormatError(
                f"{tp.odometry}: no odometry within {config.sync_tolerance_s:g} s of any depth stamp on {tp.depth} "
                f"(depth {d_span[0]}..{d_span[1]} s, odometry {o_span[0]}..{o_span[1]} s)")
        tol_ns = round(config.sync_tolerance_s * 1e9)
        kept = select_spaced(matches, config.frame_spacing_m, config.frame_rotation_rad)
        # Messages are identified by stamp in the later passes (unique after dropping duplicates), not
        # by position: a storage may order equal bag times differently when asked for fewer topics.
        map_set = {m.stamp for m in (kept if config.map_frames == "kept" else matches)}
        kept_pos = {m.stamp: k for k, m in enumerate(kept)}
        match_of = {m.stamp: m for m in matches}

        # ---- pass 2: decode depth, write frames, accumulate the cloud
        writer = None
        pending: dict[int, np.ndarray] = {}
        next_k = 0
        done: set[int] = set()
        voxel = config.cloud_voxel_m or config.costmap.resolution / 2.0
        cloud = CloudAccumulator(voxel)
        for topic, t, msg in bag.messages([tp.depth]):
            st = _stamp(msg, t)
            if st in done or (st not in map_set and st not in kept_pos):
                continue
            done.add(st)
            depth = M.decode_depth(msg, depth_type, topic)
            if (depth.shape[1], depth.shape[0]) != (camera.width, camera.height):
                camera = _camera_for_image(camera, depth.shape, tp, st)
            if writer is None:
                writer = EnvFolderWriter(out_dir, config.map_name, camera, T_base_camera)
            if st in map_set:
                T_oc = match_of[st].T_odom_base @ T_base_camera
                cloud.add(depth_to_world_points(depth, camera, T_oc, config.map_max_depth_m, config.map_pixel_stride))
            if st in kept_pos:
                pending[kept_pos[st]] = depth
                while next_k in pending:
                    writer.add_frame(pending.pop(next_k), matrix_to_pose7(kept[next_k].T_odom_base))
                    next_k += 1
        if writer is None or next_k != len(kept):
            raise DataFormatError(f"{tp.depth}: {len(kept) - next_k} selected depth frames could not be read back")

        # ---- pass 3 (optional): colour images
        has_rgb, rgb_note = False, ""
        if tp.rgb:
            has_rgb, rgb_note = _write_rgb(bag, tp.rgb, rgb_stamps, kept, camera, writer.path, config.sync_tolerance_s)
        rgb_dir = writer.path / RGB_DIR
        if not has_rgb and rgb_dir.is_dir() and not any(rgb_dir.iterdir()):
            rgb_dir.rmdir()  # an empty camera/ left by an earlier run would fail read_env_folder

        # ---- cost map
        points = cloud.points()
        obstacle, free = split_terrain(points, config.costmap)
        if config.track_free_radius_m > 0:
            span = (o_stamps_arr >= min(depth_stamps) - tol_ns) & (o_stamps_arr <= max(depth_stamps) + tol_ns)
            free = np.concatenate([free, track_points(o_poses_arr[span], config.track_free_radius_m,
                                                      config.costmap.resolution)])
        if len(obstacle) + len(free) == 0:
            raise DataFormatError(f"{tp.depth}: no valid depth within {config.map_max_depth_m:g} m near the ground "
                                  "band to build a cost map from")
        costmap = costmap_from_point_clouds(obstacle, free, config.costmap)
        stored = points
        if config.cloud_points and len(points) > config.cloud_points:
            sel = np.random.default_rng(0).choice(len(points), config.cloud_points, replace=False)
            stored = points[np.sort(sel)]
        out = writer.finish(costmap, cloud=stored if config.cloud_points and len(stored) else None)
    finally:
        bag.close()

    cfg = asdict(config)
    result = FromBagResult(
        path=str(out), bag=str(path), frames=len(kept), depth_messages=len(depth_stamps), matched=len(matches),
        unmatched_stamps=[M.fmt_stamp(depth_stamps[i]) for i in sorted(unmatched, key=lambda i: depth_stamps[i])],
        duplicate_stamps=duplicates, skipped_by_spacing=len(matches) - len(kept),
        interpolated=sum(m.interpolated for m in kept), odometry_messages=len(odom), odometry_span=o_span,
        depth_span=d_span, base_frame=base, camera_frame=cam_frame or "", odom_frame=odom_frame,
        image_size=(camera.height, camera.width), intrinsics=(camera.fx, camera.fy, camera.cx, camera.cy),
        extrinsic=[float(v) for v in matrix_to_extrinsic7(T_base_camera)], rgb=has_rgb, rgb_note=rgb_note,
        map_shape=tuple(int(s) for s in costmap.cost.shape), map_resolution=float(costmap.resolution),
        map_frames=len(map_set), cloud_points=len(points), config=cfg,
    )
    (Path(out) / REPORT_FILE).write_text(json.dumps(result.to_dict(), indent=2) + "\n", encoding="utf-8")
    if unmatched:
        log.warning("%d depth frames on %s had no odometry within %g s (dropped)", len(unmatched), tp.depth,
                    config.sync_tolerance_s)
    return result


def _camera_for_image(camera, shape, tp: BagTopics, ns: int):
    """CameraInfo of another size than the images: rescale K when the aspect ratio matches, else refuse."""
    h, w = shape
    if abs(w / camera.width - h / camera.height) > 1e-3 * max(w / camera.width, 1.0):
        raise DataFormatError(f"{M.where(tp.depth, ns)}: depth image {w}x{h} does not match {tp.camera_info} "
                              f"({camera.width}x{camera.height}, other aspect ratio)")
    log.warning("depth images are %dx%d, %s says %dx%d: intrinsics rescaled", w, h, tp.camera_info,
                camera.width, camera.height)
    return camera.resized(w, h)


def _write_rgb(bag: _Bag, topic: str, stamps: list[int], kept: list[Match], camera, out: Path,
               tolerance_s: float) -> tuple[bool, str]:
    """Write ``camera/<k>.png`` for every kept frame, or nothing (with a note) when one has no colour image."""
    from PIL import Image

    if not stamps:
        return False, f"no colour images on {topic}: camera/ not written"
    tol = round(tolerance_s * 1e9)
    s_sorted = np.unique(np.asarray(stamps, dtype=np.int64))
    need: dict[int, list[int]] = {}  # colour stamp -> kept frame numbers
    missing = []
    for k, m in enumerate(kept):
        j = int(np.searchsorted(s_sorted, m.stamp))
        best = min((c for c in (j - 1, j) if 0 <= c < len(s_sorted)), key=lambda c: abs(int(s_sorted[c]) - m.stamp))
        if abs(int(s_sorted[best]) - m.stamp) > tol:
            missing.append(m.stamp)
        else:
            need.setdefault(int(s_sorted[best]), []).append(k)
    if missing:
        return False, (f"{len(missing)} kept frames have no colour image on {topic} within {tolerance_s:g} s "
                       f"(first at stamp {M.fmt_stamp(missing[0])}): camera/ not written")
    mtype = bag.msgtype(topic)
    (out / RGB_DIR).mkdir(exist_ok=True)
    for t, bag_time, msg in bag.messages([topic]):
        st = _stamp(msg, bag_time)
        if st not in need:
            continue
        rgb = M.decode_rgb(msg, mtype, t)
        if rgb.shape[:2] != (camera.height, camera.width):
            raise DataFormatError(f"{M.where(topic, st)}: colour image {rgb.shape[1]}x{rgb.shape[0]} "
                                  f"differs from the depth images ({camera.width}x{camera.height})")
        for k in need.pop(st):
            Image.fromarray(rgb).save(out / RGB_DIR / f"{k}.png")
    return True, ""
