"""ROS message <-> numpy for the bag tools: depth and colour images, CameraInfo, odometry, TF.

Messages are rosbags' dataclasses (the same for ROS 1 and ROS 2 bags, except ROS 1's ``CameraInfo``
spells ``D, K, R, P`` in capitals and its ``Header`` has a ``seq``); nothing here imports ROS.

Depth conventions (REP 118 and ``compressed_depth_image_transport``):

* ``sensor_msgs/Image`` ``16UC1`` (or ``mono16``): uint16 millimetres, 0 = no return;
  ``32FC1``: float32 metres, NaN / inf / 0 = no return.
* ``sensor_msgs/CompressedImage`` with ``format`` ``"<enc>; compressedDepth[ png]"``: ``data`` is a
  12-byte header (int32 format, float32 ``depthQuantA``, float32 ``depthQuantB``) then a PNG. For
  ``16UC1`` the PNG holds the millimetres; for ``32FC1`` it holds quantised inverse depth
  ``q = uint16(A / depth + B)`` (0 = no return), decoded as ``depth = A / (q - B)``; with the
  publisher's defaults (``depth_quantization`` 100, ``depth_max`` 10 m) one step is ``depth^2 / A``
  metres: 0.9 mm at 3 m, 9.9 mm at 10 m. ``compressedDepth rvl`` is not supported.

Every decoding error is a :class:`~dearllava.errors.DataFormatError` naming the topic and the stamp.
"""

from __future__ import annotations

import io
import struct
from typing import Any

import numpy as np
from PIL import Image, UnidentifiedImageError

from dearllava.errors import DataFormatError

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"

DEPTH_TYPES = (IMAGE, COMPRESSED_IMAGE)
RGB_TYPES = (IMAGE, COMPRESSED_IMAGE)
POSE_TYPES = (ODOMETRY, POSE_STAMPED, POSE_COV_STAMPED)

COMPRESSED_DEPTH_HEADER = struct.Struct("<iff")
"""``compressed_depth_image_transport``'s ``ConfigHeader``: int32 format, float32 depthParam[2]."""

# ROS 1's tf2_msgs/TFMessage is missing from rosbags' ROS 1 type store; its definition:
TF_MESSAGE_MSG = "geometry_msgs/TransformStamped[] transforms\n"


def normalise_msgtype(msgtype: str) -> str:
    """``sensor_msgs/Image`` (ROS 1 spelling) -> ``sensor_msgs/msg/Image``."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else msgtype


def stamp_ns(msg) -> int:
    """``header.stamp`` in integer nanoseconds."""
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def fmt_stamp(ns: int) -> str:
    """A stamp as seconds with nanosecond digits, e.g. ``1700000000.123456789``."""
    return f"{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}"


def where(topic: str, ns: int | None) -> str:
    return f"{topic} at stamp {fmt_stamp(ns)}" if ns is not None else topic


def frame_name(name: str) -> str:
    """TF frame id without ROS 1's leading slash."""
    return name.lstrip("/")


# ------------------------------------------------------------------------------------------ images
_RAW_IMAGE = {  # encoding -> (numpy dtype char, channels)
    "16uc1": ("u2", 1), "mono16": ("u2", 1), "32fc1": ("f4", 1),
    "mono8": ("u1", 1), "8uc1": ("u1", 1), "rgb8": ("u1", 3), "bgr8": ("u1", 3), "8uc3": ("u1", 3),
    "rgba8": ("u1", 4), "bgra8": ("u1", 4), "8uc4": ("u1", 4),
}


def image_to_array(msg, topic: str) -> np.ndarray:
    """``sensor_msgs/Image`` -> ``[H, W]`` or ``[H, W, C]`` array in its own dtype (row padding removed)."""
    ns = stamp_ns(msg)
    enc = msg.encoding.strip().lower()
    if enc not in _RAW_IMAGE:
        raise DataFormatError(f"{where(topic, ns)}: unknown image encoding {msg.encoding!r}")
    kind, channels = _RAW_IMAGE[enc]
    dtype = np.dtype(("<" if not msg.is_bigendian else ">") + kind)
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    row = w * channels * dtype.itemsize
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    if h <= 0 or w <= 0 or step < row or data.size < h * step:
        raise DataFormatError(
            f"{where(topic, ns)}: {msg.encoding} image {w}x{h} (step {step}) needs {h * step} bytes, has {data.size}"
        )
    rows = data[: h * step].reshape(h, step)[:, :row]
    arr = np.ascontiguousarray(rows).view(dtype).reshape(h, w, channels) if channels > 1 else \
        np.ascontiguousarray(rows).view(dtype).reshape(h, w)
    return arr.astype(dtype.newbyteorder("="), copy=False)


def _decode_png(data: bytes, topic: str, ns: int) -> np.ndarray:
    try:
        with Image.open(io.BytesIO(bytes(data))) as im:
            im.load()
            return np.array(im)
    except (OSError, UnidentifiedImageError, ValueError, SyntaxError) as exc:
        raise DataFormatError(f"{where(topic, ns)}: undecodable image data ({exc})") from None


def decode_depth(msg, msgtype: str, topic: str) -> np.ndarray:
    """A depth message -> float32 metres ``[H, W]``, 0 where there is no return (NaN/inf/<= 0)."""
    msgtype = normalise_msgtype(msgtype)
    ns = stamp_ns(msg)
    if msgtype == IMAGE:
        arr = image_to_array(msg, topic)
        enc = msg.encoding.strip().lower()
        if enc in ("16uc1", "mono16"):
            depth = arr.astype(np.float32) / 1000.0
        elif enc == "32fc1":
            depth = arr.astype(np.float32)
        else:
            raise DataFormatError(f"{where(topic, ns)}: depth encoding {msg.encoding!r} is not 16UC1, mono16 or 32FC1")
    elif msgtype == COMPRESSED_IMAGE:
        depth = decode_compressed_depth(msg, topic)
    else:
        raise DataFormatError(f"{topic}: depth topic has type {msgtype}, expected {' or '.join(DEPTH_TYPES)}")
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)
    return depth


def decode_compressed_depth(msg, topic: str) -> np.ndarray:
    """``compressedDepth`` CompressedImage -> float32 metres (NaN where there is no return)."""
    ns = stamp_ns(msg)
    fmt = msg.format.strip()
    enc, _, rest = fmt.partition(";")
    enc, rest = enc.strip().lower(), rest.strip().lower()
    if "compresseddepth" not in rest:
        raise DataFormatError(f"{where(topic, ns)}: unknown depth encoding {fmt!r} (expected '<16UC1|32FC1>; "
                              "compressedDepth png')")
    if rest not in ("compresseddepth", "compresseddepth png"):
        raise DataFormatError(f"{where(topic, ns)}: unsupported depth compression {fmt!r} (only compressedDepth png)")
    data = bytes(np.asarray(msg.data, dtype=np.uint8))
    if len(data) <= COMPRESSED_DEPTH_HEADER.size:
        raise DataFormatError(f"{where(topic, ns)}: compressedDepth message of {len(data)} bytes has no image")
    _, quant_a, quant_b = COMPRESSED_DEPTH_HEADER.unpack_from(data)
    img = _decode_png(data[COMPRESSED_DEPTH_HEADER.size:], topic, ns)
    if img.ndim != 2:
        raise DataFormatError(f"{where(topic, ns)}: compressedDepth PNG must be single-channel, got {img.shape}")
    if enc in ("16uc1", "mono16"):
        return img.astype(np.float32) / 1000.0
    if enc == "32fc1":
        q = img.astype(np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = np.float32(quant_a) / (q - np.float32(quant_b))
        return np.where(q > 0, depth, np.nan).astype(np.float32)
    raise DataFormatError(f"{where(topic, ns)}: unknown depth encoding {fmt!r} (expected 16UC1 or 32FC1)")


def decode_rgb(msg, msgtype: str, topic: str) -> np.ndarray:
    """A colour image message (raw rgb8/bgr8/rgba8/bgra8/mono8, or JPEG/PNG CompressedImage) -> uint8 ``[H, W, 3]``."""
    msgtype = normalise_msgtype(msgtype)
    ns = stamp_ns(msg)
    if msgtype == COMPRESSED_IMAGE:
        try:
            with Image.open(io.BytesIO(bytes(np.asarray(msg.data, dtype=np.uint8)))) as im:
                return np.array(im.convert("RGB"))
        except (OSError, UnidentifiedImageError, ValueError, SyntaxError) as exc:
            raise DataFormatError(f"{where(topic, ns)}: undecodable {msg.format!r} image ({exc})") from None
    if msgtype != IMAGE:
        raise DataFormatError(f"{topic}: colour topic has type {msgtype}, expected {' or '.join(RGB_TYPES)}")
    arr = image_to_array(msg, topic)
    enc = msg.encoding.strip().lower()
    if arr.dtype != np.uint8:
        raise DataFormatError(f"{where(topic, ns)}: colour encoding {msg.encoding!r} is not 8-bit")
    if arr.ndim == 2:
        return np.repeat(arr[..., None], 3, axis=2)
    if enc.startswith("bgr"):
        arr = arr[..., [2, 1, 0]]
    return np.ascontiguousarray(arr[..., :3])


# ----------------------------------------------------------------------------------- camera / poses
def _field(msg, *names):
    for n in names:
        if hasattr(msg, n):
            return getattr(msg, n)
    raise AttributeError(names[0])


def camera_from_info(msg, topic: str):
    """``sensor_msgs/CameraInfo`` -> :class:`~dearllava.geometry.camera.PinholeCamera` (K, width, height).

    Distortion is ignored (depth images are rectified); a zero K (uncalibrated) falls back on the
    projection matrix P; neither usable is an error.
    """
    from dearllava.geometry.camera import PinholeCamera

    ns = stamp_ns(msg)
    K = np.asarray(_field(msg, "k", "K"), dtype=np.float64).reshape(-1)
    if K.size != 9 or not np.isfinite(K).all() or K[0] <= 0 or K[4] <= 0:
        P = np.asarray(_field(msg, "p", "P"), dtype=np.float64).reshape(-1)
        if P.size != 12 or not np.isfinite(P).all() or P[0] <= 0 or P[5] <= 0:
            raise DataFormatError(f"{where(topic, ns)}: CameraInfo has no usable K or P (fx, fy must be > 0): "
                                  f"{K.tolist()}")
        K = np.array([P[0], P[1], P[2], P[4], P[5], P[6], P[8], P[9], P[10]])
    w, h = int(msg.width), int(msg.height)
    if w <= 0 or h <= 0:
        raise DataFormatError(f"{where(topic, ns)}: CameraInfo image size {w}x{h} is not positive")
    return PinholeCamera(width=w, height=h, fx=float(K[0]), fy=float(K[4]), cx=float(K[2]), cy=float(K[5]))


def transform_matrix(translation, rotation, what: str) -> np.ndarray:
    """4x4 (metres) from a ROS translation + quaternion (a zero or non-finite one: DataFormatError naming ``what``)."""
    from scipy.spatial.transform import Rotation

    q = np.array([rotation.x, rotation.y, rotation.z, rotation.w], dtype=np.float64)
    t = np.array([translation.x, translation.y, translation.z], dtype=np.float64)
    if not (np.isfinite(q).all() and np.isfinite(t).all()) or np.linalg.norm(q) < 1e-9:
        raise DataFormatError(f"{what}: non-finite pose or zero quaternion")
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()
    T[:3, 3] = t
    return T


def pose_from_message(msg, msgtype: str, topic: str) -> tuple[str, str, np.ndarray]:
    """Odometry / PoseStamped / PoseWithCovarianceStamped -> ``(frame_id, child_frame_id, T_frame_child)``.

    ``child_frame_id`` is ``""`` for the pose types that carry none.
    """
    msgtype = normalise_msgtype(msgtype)
    ns = stamp_ns(msg)
    if msgtype == ODOMETRY:
        pose, child = msg.pose.pose, frame_name(msg.child_frame_id)
    elif msgtype == POSE_COV_STAMPED:
        pose, child = msg.pose.pose, ""
    elif msgtype == POSE_STAMPED:
        pose, child = msg.pose, ""
    else:
        raise DataFormatError(f"{topic}: odometry topic has type {msgtype}, expected {' or '.join(POSE_TYPES)}")
    T = transform_matrix(pose.position, pose.orientation, where(topic, ns))
    return frame_name(msg.header.frame_id), child, T


def tf_edges(msg, topic: str) -> list[tuple[str, str, np.ndarray]]:
    """``tf2_msgs/TFMessage`` -> ``[(parent, child, T_parent_child)]``."""
    out = []
    for tr in msg.transforms:
        ns = stamp_ns(tr)
        T = transform_matrix(tr.transform.translation, tr.transform.rotation, where(topic, ns))
        out.append((frame_name(tr.header.frame_id), frame_name(tr.child_frame_id), T))
    return out


# --------------------------------------------------------------------------------- message builders
def _is_ros1(typestore) -> bool:
    return "seq" in {f[0] for f in typestore.fielddefs["std_msgs/msg/Header"][1]}


def make_header(typestore, stamp: int, frame_id: str):
    t = typestore.types
    time = t["builtin_interfaces/msg/Time"](sec=int(stamp) // 1_000_000_000, nanosec=int(stamp) % 1_000_000_000)
    if _is_ros1(typestore):
        return t["std_msgs/msg/Header"](seq=0, stamp=time, frame_id=frame_id)
    return t["std_msgs/msg/Header"](stamp=time, frame_id=frame_id)


def make_image(typestore, array: np.ndarray, encoding: str, stamp: int, frame_id: str):
    """``sensor_msgs/Image`` from an ``[H, W]`` / ``[H, W, C]`` array already in ``encoding``'s dtype."""
    arr = np.ascontiguousarray(array)
    h, w = arr.shape[:2]
    row = arr.nbytes // h
    return typestore.types[IMAGE](
        header=make_header(typestore, stamp, frame_id), height=h, width=w, encoding=encoding,
        is_bigendian=0, step=row, data=arr.reshape(-1).view(np.uint8).copy(),
    )


def make_depth_image(typestore, depth_m: np.ndarray, stamp: int, frame_id: str, encoding: str = "16UC1"):
    """Depth (float metres, 0/NaN = none) as ``16UC1`` millimetres or ``32FC1`` metres (0 -> NaN)."""
    from dearllava.data.iplanner_format import depth_to_mm

    d = np.asarray(depth_m, dtype=np.float32)
    if encoding.upper() == "16UC1":
        return make_image(typestore, depth_to_mm(d), "16UC1", stamp, frame_id)
    if encoding.upper() == "32FC1":
        return make_image(typestore, np.where(d > 0, d, np.nan).astype(np.float32), "32FC1", stamp, frame_id)
    raise ValueError(f"depth encoding must be 16UC1 or 32FC1, got {encoding!r}")


def encode_compressed_depth(depth_m: np.ndarray, encoding: str = "16UC1", depth_max: float = 10.0,
                            depth_quantization: float = 100.0) -> tuple[str, bytes]:
    """``(format, data)`` as ``compressed_depth_image_transport``'s PNG publisher writes them."""
    from dearllava.data.iplanner_format import depth_to_mm

    d = np.asarray(depth_m, dtype=np.float32)
    buf = io.BytesIO()
    if encoding.upper() == "16UC1":
        mm = depth_to_mm(d)
        mm[mm.astype(np.int64) > int(depth_max * 1000.0)] = 0  # the publisher's max-depth filter
        header = COMPRESSED_DEPTH_HEADER.pack(0, 0.0, 0.0)
        Image.fromarray(mm).save(buf, format="PNG")
    elif encoding.upper() == "32FC1":
        a = np.float32(depth_quantization) * (np.float32(depth_quantization) + np.float32(1.0))
        b = np.float32(1.0) - a / np.float32(depth_max)
        ok = np.isfinite(d) & (d > 0) & (d < depth_max)
        with np.errstate(divide="ignore"):
            q = np.where(ok, a / np.where(ok, d, 1.0) + b, 0.0)
        header = COMPRESSED_DEPTH_HEADER.pack(0, float(a), float(b))
        Image.fromarray(np.clip(q, 0, 65535).astype(np.uint16)).save(buf, format="PNG")  # truncates like C
    else:
        raise ValueError(f"compressedDepth encoding must be 16UC1 or 32FC1, got {encoding!r}")
    return f"{encoding.upper()}; compressedDepth png", header + buf.getvalue()


def make_compressed_image(typestore, fmt: str, data: bytes, stamp: int, frame_id: str):
    return typestore.types[COMPRESSED_IMAGE](
        header=make_header(typestore, stamp, frame_id), format=fmt, data=np.frombuffer(data, dtype=np.uint8).copy()
    )


def make_camera_info(typestore, camera, stamp: int, frame_id: str):
    """``sensor_msgs/CameraInfo`` of a rectified pinhole camera (no distortion)."""
    K = np.asarray(camera.K, dtype=np.float64).reshape(3, 3)
    P = np.zeros((3, 4))
    P[:, :3] = K
    t = typestore.types
    roi = t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    arrays = {"d": np.zeros(5), "k": K.reshape(-1), "r": np.eye(3).reshape(-1), "p": P.reshape(-1)}
    if _is_ros1(typestore):
        arrays = {k.upper(): v for k, v in arrays.items()}
    return t[CAMERA_INFO](header=make_header(typestore, stamp, frame_id), height=int(camera.height),
                          width=int(camera.width), distortion_model="plumb_bob", binning_x=0, binning_y=0,
                          roi=roi, **arrays)


def _pose_fields(typestore, T: np.ndarray) -> tuple[Any, Any]:
    from scipy.spatial.transform import Rotation

    t = typestore.types
    T = np.asarray(T, dtype=np.float64)
    q = Rotation.from_matrix(T[:3, :3]).as_quat()
    return (t["geometry_msgs/msg/Point"](x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
            t["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))


def make_odometry(typestore, T_odom_base: np.ndarray, stamp: int, frame_id: str = "odom",
                  child_frame_id: str = "base_link"):
    t = typestore.types
    position, orientation = _pose_fields(typestore, T_odom_base)
    pose = t["geometry_msgs/msg/PoseWithCovariance"](pose=t["geometry_msgs/msg/Pose"](
        position=position, orientation=orientation), covariance=np.zeros(36))
    zero = t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    twist = t["geometry_msgs/msg/TwistWithCovariance"](twist=t["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
                                                        covariance=np.zeros(36))
    return t[ODOMETRY](header=make_header(typestore, stamp, frame_id), child_frame_id=child_frame_id,
                       pose=pose, twist=twist)


def make_tf_message(typestore, transforms: list[tuple[str, str, np.ndarray]], stamp: int):
    """``tf2_msgs/TFMessage`` of ``[(parent, child, T_parent_child)]``."""
    t = typestore.types
    items = []
    for parent, child, T in transforms:
        position, q = _pose_fields(typestore, T)
        tr = t["geometry_msgs/msg/Transform"](
            translation=t["geometry_msgs/msg/Vector3"](x=position.x, y=position.y, z=position.z), rotation=q)
        items.append(t["geometry_msgs/msg/TransformStamped"](header=make_header(typestore, stamp, parent),
                                                              child_frame_id=child, transform=tr))
    return t[TF_MESSAGE](transforms=items)
