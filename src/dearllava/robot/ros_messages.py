"""ROS 2 messages <-> the runtime's records, with rosbags' message classes and CDR (no ROS install).

Decoding (robot -> runtime): ``sensor_msgs/msg/Image`` (``rgb8``, ``bgr8``, ``rgba8``, ``bgra8`` (the
ZED wrapper's colour encoding), ``mono8``; depth ``16UC1`` / ``mono16`` millimetres or ``32FC1`` metres;
row padding (``step``) and big-endian data handled), ``sensor_msgs/msg/CameraInfo`` (``k``, else ``p``),
``nav_msgs/msg/Odometry`` (``pose.pose`` -> 4x4). Encoding (runtime -> robot): ``geometry_msgs/msg/Twist``,
``nav_msgs/msg/Path``, ``std_msgs/msg/String`` (the status as JSON), ``sensor_msgs/msg/Image`` (the debug
image, ``rgb8``); and, for the simulator bridge, Image / CameraInfo / Odometry out and Twist in.

Every decoder raises :class:`~dearllava.errors.DataFormatError` naming the topic's type and field
when a message cannot be used (unknown encoding, a data size that does not match width x height).
"""

from __future__ import annotations

import math

import numpy as np

from dearllava.data.bag import messages as bag_messages
from dearllava.errors import DataFormatError, echo
from dearllava.robot.rmw_zenoh import typestore

IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
ODOMETRY = "nav_msgs/msg/Odometry"
TWIST = "geometry_msgs/msg/Twist"
PATH = "nav_msgs/msg/Path"
STRING = "std_msgs/msg/String"

DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")


class Codec:
    """CDR (de)serialisation of the message types above for one ROS 2 distribution's definitions."""

    def __init__(self, distro: str = "jazzy") -> None:
        self.store = typestore(distro)
        self.types = self.store.types

    def decode(self, data: bytes, msgtype: str):
        try:
            return self.store.deserialize_cdr(bytes(data), msgtype)
        except Exception as exc:  # noqa: BLE001 - rosbags raises several kinds on truncated or foreign data
            raise DataFormatError(f"{msgtype}: cannot deserialise {len(data)} bytes of CDR ({exc})") from None

    def encode(self, msg, msgtype: str) -> bytes:
        return bytes(self.store.serialize_cdr(msg, msgtype))

    # ------------------------------------------------------------------ builders
    def time(self, stamp_s: float):
        sec = math.floor(stamp_s)
        return self.types["builtin_interfaces/msg/Time"](sec=int(sec), nanosec=round((stamp_s - sec) * 1e9) % 10**9)

    def header(self, stamp_s: float, frame_id: str):
        return self.types["std_msgs/msg/Header"](stamp=self.time(stamp_s), frame_id=frame_id)

    def twist(self, v: float, angular_z: float):
        V = self.types["geometry_msgs/msg/Vector3"]
        return self.types[TWIST](linear=V(x=float(v), y=0.0, z=0.0), angular=V(x=0.0, y=0.0, z=float(angular_z)))

    def string(self, text: str):
        return self.types[STRING](data=text)

    def pose(self, T: np.ndarray):
        from scipy.spatial.transform import Rotation

        q = Rotation.from_matrix(np.asarray(T)[:3, :3]).as_quat()  # x, y, z, w
        P, Q = self.types["geometry_msgs/msg/Point"], self.types["geometry_msgs/msg/Quaternion"]
        t = np.asarray(T)[:3, 3]
        return self.types["geometry_msgs/msg/Pose"](position=P(x=float(t[0]), y=float(t[1]), z=float(t[2])),
                                                    orientation=Q(x=float(q[0]), y=float(q[1]), z=float(q[2]),
                                                                  w=float(q[3])))

    def path(self, points: np.ndarray, stamp_s: float, frame_id: str):
        """``nav_msgs/Path`` through ``points [M, 3]`` (metres, ``frame_id``), each pose facing along the path."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if len(pts) > 1:
            d = np.gradient(pts[:, :2], axis=0)
            yaw = np.where(np.hypot(d[:, 0], d[:, 1]) > 1e-9, np.arctan2(d[:, 1], d[:, 0]), 0.0)
        else:
            yaw = np.zeros(len(pts))
        T = self.types
        P, Q = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
        Pose, PoseStamped = T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/PoseStamped"]
        header = self.header(stamp_s, frame_id)
        poses = [PoseStamped(header=header, pose=Pose(position=P(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                                                      orientation=Q(x=0.0, y=0.0, z=float(math.sin(a / 2)),
                                                                    w=float(math.cos(a / 2)))))
                 for p, a in zip(pts, yaw)]
        return T[PATH](header=header, poses=poses)

    def image_rgb8(self, rgb: np.ndarray, stamp_s: float, frame_id: str):
        rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
        h, w = rgb.shape[:2]
        return self.types[IMAGE](header=self.header(stamp_s, frame_id), height=h, width=w, encoding="rgb8",
                                 is_bigendian=0, step=w * 3, data=rgb.reshape(-1))

    def image_depth(self, depth_m: np.ndarray, stamp_s: float, frame_id: str, encoding: str = "32FC1"):
        """Depth in metres as ``32FC1`` (metres) or ``16UC1`` (millimetres, 0 = no return)."""
        d = np.asarray(depth_m, dtype=np.float32)
        h, w = d.shape
        if encoding == "32FC1":
            data, step = np.ascontiguousarray(d, dtype="<f4").view(np.uint8).reshape(-1), w * 4
        elif encoding == "16UC1":
            mm = np.where(np.isfinite(d) & (d > 0), np.round(d * 1000.0), 0).clip(0, 65535).astype("<u2")
            data, step = mm.view(np.uint8).reshape(-1), w * 2
        else:
            raise DataFormatError(f"depth encoding must be 32FC1 or 16UC1, got {echo(encoding)}")
        return self.types[IMAGE](header=self.header(stamp_s, frame_id), height=h, width=w, encoding=encoding,
                                 is_bigendian=0, step=step, data=data)

    def camera_info(self, camera, stamp_s: float, frame_id: str):
        K = np.asarray(camera.K, dtype=np.float64)
        P = np.zeros((3, 4))
        P[:3, :3] = K
        return self.types[CAMERA_INFO](
            header=self.header(stamp_s, frame_id), height=int(camera.height), width=int(camera.width),
            distortion_model="plumb_bob", d=np.zeros(5), k=K.reshape(-1), r=np.eye(3).reshape(-1), p=P.reshape(-1),
            binning_x=0, binning_y=0,
            roi=self.types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                               do_rectify=False))

    def odometry(self, T_odom_base: np.ndarray, stamp_s: float, frame_id: str, child_frame_id: str,
                 v: float = 0.0, yaw_rate: float = 0.0):
        types = self.types
        V = types["geometry_msgs/msg/Vector3"]
        return types[ODOMETRY](
            header=self.header(stamp_s, frame_id), child_frame_id=child_frame_id,
            pose=types["geometry_msgs/msg/PoseWithCovariance"](pose=self.pose(T_odom_base), covariance=np.zeros(36)),
            twist=types["geometry_msgs/msg/TwistWithCovariance"](
                twist=types[TWIST](linear=V(x=float(v), y=0.0, z=0.0), angular=V(x=0.0, y=0.0, z=float(yaw_rate))),
                covariance=np.zeros(36)))


# ---------------------------------------------------------------------- decoders
def stamp_of(msg) -> float:
    """``header.stamp`` in seconds."""
    st = msg.header.stamp
    return float(st.sec) + 1e-9 * float(st.nanosec)


def rgb_from_image(msg) -> np.ndarray:
    """``uint8 [H, W, 3]`` RGB from a colour (or mono) Image (the bag reader's decoder)."""
    return bag_messages.decode_rgb(msg, IMAGE, IMAGE)


def depth_from_image(msg) -> np.ndarray:
    """``float32 [H, W]`` metres from a ``16UC1``/``mono16`` (mm) or ``32FC1`` (m) Image (NaN/inf kept:
    the runtime sanitises them)."""
    enc = str(msg.encoding)
    if enc not in DEPTH_ENCODINGS:
        raise DataFormatError(f"{IMAGE}: depth encoding {echo(enc)} not supported (16UC1 millimetres or 32FC1 metres)")
    arr = bag_messages.image_to_array(msg, IMAGE)
    return arr.astype(np.float32) / np.float32(1000.0) if arr.dtype == np.uint16 else arr.astype(np.float32)


def camera_from_info(msg):
    """:class:`~dearllava.geometry.camera.PinholeCamera` from a CameraInfo (``k``; ``p`` when ``k`` is zero)."""
    return bag_messages.camera_from_info(msg, CAMERA_INFO)


def matrix_from_pose(p) -> np.ndarray:
    """4x4 from a ``geometry_msgs/Pose`` (a zero quaternion is rejected)."""
    return bag_messages.transform_matrix(p.position, p.orientation, ODOMETRY)


def pose_from_odometry(msg) -> np.ndarray:
    """``T_odom_child`` (4x4, metres) of an Odometry message."""
    return matrix_from_pose(msg.pose.pose)


def twist_values(msg) -> tuple[float, float]:
    """``(linear.x, angular.z)`` of a Twist."""
    return float(msg.linear.x), float(msg.angular.z)


def draw_box(rgb: np.ndarray, box, colour=(255, 40, 40), width: int = 2) -> np.ndarray:
    """A copy of ``rgb`` with the normalised box ``[x1, y1, x2, y2]`` drawn (for the debug image)."""
    img = np.array(rgb, dtype=np.uint8, copy=True)
    if box is None:
        return img
    h, w = img.shape[:2]
    x1, y1, x2, y2 = round(box[0] * w), round(box[1] * h), round(box[2] * w) - 1, round(box[3] * h) - 1
    x1, x2 = sorted((min(max(x1, 0), w - 1), min(max(x2, 0), w - 1)))
    y1, y2 = sorted((min(max(y1, 0), h - 1), min(max(y2, 0), h - 1)))
    c = np.array(colour, dtype=np.uint8)
    img[y1:min(y1 + width, y2 + 1), x1:x2 + 1] = c
    img[max(y2 - width + 1, y1):y2 + 1, x1:x2 + 1] = c
    img[y1:y2 + 1, x1:min(x1 + width, x2 + 1)] = c
    img[y1:y2 + 1, max(x2 - width + 1, x1):x2 + 1] = c
    return img
