"""ROS 2 message conversion through real CDR bytes (rosbags), and robot.yaml."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rosbags")

from dearllava.errors import ConfigError, DataFormatError
from dearllava.geometry.camera import PinholeCamera
from dearllava.geometry.frames import camera_mount
from dearllava.robot import ros_messages as rm
from dearllava.robot.config import DEFAULT_CONFIG_YAML, FramesConfig, RobotRunConfig

codec = rm.Codec("jazzy")


def roundtrip(msg, msgtype):
    return codec.decode(codec.encode(msg, msgtype), msgtype)


def test_depth_32fc1_and_16uc1_roundtrip_in_metres():
    d = np.array([[0.0, 1.2345, 9.5], [np.nan, np.inf, 0.5]], np.float32)
    m = roundtrip(codec.image_depth(d, 12.5, "cam", "32FC1"), rm.IMAGE)
    out = rm.depth_from_image(m)
    assert out.dtype == np.float32 and np.array_equal(out, d, equal_nan=True)
    assert rm.stamp_of(m) == pytest.approx(12.5)
    mm = rm.depth_from_image(roundtrip(codec.image_depth(d, 0.0, "cam", "16UC1"), rm.IMAGE))
    assert mm == pytest.approx(np.array([[0.0, 1.234, 9.5], [0.0, 0.0, 0.5]]), abs=1e-6)  # NaN/inf -> 0 (no return)


def test_colour_encodings_step_padding_and_big_endian():
    rgb = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    assert np.array_equal(rm.rgb_from_image(roundtrip(codec.image_rgb8(rgb, 0, "c"), rm.IMAGE)), rgb)
    Image = codec.types[rm.IMAGE]
    bgra = np.concatenate([rgb[..., ::-1], np.full((2, 3, 1), 255, np.uint8)], axis=2)
    padded = np.zeros((2, 16), np.uint8)  # step 16 > 3 * 4
    padded[:, :12] = bgra.reshape(2, 12)
    m = Image(header=codec.header(0, "c"), height=2, width=3, encoding="bgra8", is_bigendian=0, step=16,
              data=padded.reshape(-1))
    assert np.array_equal(rm.rgb_from_image(roundtrip(m, rm.IMAGE)), rgb)
    be = np.array([[1000, 2500]], dtype=">u2")
    m = Image(header=codec.header(0, "c"), height=1, width=2, encoding="16UC1", is_bigendian=1, step=4,
              data=be.view(np.uint8).reshape(-1))
    assert rm.depth_from_image(m) == pytest.approx(np.array([[1.0, 2.5]]))


def test_bad_images_name_the_problem():
    Image = codec.types[rm.IMAGE]
    m = Image(header=codec.header(0, "c"), height=4, width=4, encoding="32FC1", is_bigendian=0, step=16,
              data=np.zeros(10, np.uint8))
    with pytest.raises(DataFormatError, match="32FC1 image 4x4 .step 16. needs 64 bytes, has 10"):
        rm.depth_from_image(m)
    m = Image(header=codec.header(0, "c"), height=1, width=1, encoding="yuv422", is_bigendian=0, step=2,
              data=np.zeros(2, np.uint8))
    with pytest.raises(DataFormatError, match="yuv422"):
        rm.rgb_from_image(m)
    with pytest.raises(DataFormatError, match="depth encoding"):
        rm.depth_from_image(m)
    with pytest.raises(DataFormatError, match="cannot deserialise"):
        codec.decode(b"\x00\x01\x00\x00\x05", rm.IMAGE)


def test_camera_info_and_odometry_roundtrip():
    cam = PinholeCamera(320, 180, 102.7, 101.0, 160.0, 90.0)
    back = rm.camera_from_info(roundtrip(codec.camera_info(cam, 1.0, "c"), rm.CAMERA_INFO))
    assert (back.width, back.height, back.fx, back.fy, back.cx, back.cy) == (320, 180, 102.7, 101.0, 160.0, 90.0)
    T = camera_mount(1.0, 0.3, 0.2)
    T[:3, 3] += [3.0, -2.0, 0.1]
    m = roundtrip(codec.odometry(T, 5.0, "odom", "base_link", 0.5, 0.1), rm.ODOMETRY)
    assert rm.pose_from_odometry(m) == pytest.approx(T, abs=1e-9)
    assert m.child_frame_id == "base_link"


def test_twist_path_string():
    assert rm.twist_values(roundtrip(codec.twist(0.7, -0.2), rm.TWIST)) == (0.7, -0.2)
    pts = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0]])
    p = roundtrip(codec.path(pts, 3.0, "odom"), rm.PATH)
    assert p.header.frame_id == "odom" and len(p.poses) == 3
    assert [p.poses[i].pose.position.y for i in range(3)] == [0.0, 0.0, 1.0]
    assert roundtrip(codec.string('{"phase": "idle"}'), rm.STRING).data == '{"phase": "idle"}'


def test_draw_box():
    img = rm.draw_box(np.zeros((10, 20, 3), np.uint8), [0.25, 0.2, 0.75, 0.8], width=1)
    assert (img[2, 5:15] == [255, 40, 40]).all() and (img[5, 7] == 0).all()


def test_default_yaml_is_the_dataclass_defaults():
    assert RobotRunConfig.from_yaml_text(DEFAULT_CONFIG_YAML) == RobotRunConfig()
    assert RobotRunConfig.from_yaml_text("") == RobotRunConfig()
    assert np.allclose(FramesConfig.matrix(RobotRunConfig().frames.T_base_camera), camera_mount(0.5, 0.0))


def test_yaml_overrides_and_errors(tmp_path):
    c = RobotRunConfig.from_yaml_text("topics:\n  rgb: /cam/image\n  depth: {qos: {depth: 1}}\nrobot: {angular_z: "
                                      "steering_angle}\nruntime: {sensor_timeout_s: 0.3}\n")
    assert c.topics.rgb.name == "/cam/image" and c.topics.rgb.qos.reliability == "best_effort"
    assert c.topics.depth.qos.depth == 1 and c.topics.depth.name.endswith("depth_registered")
    assert c.robot.angular_z == "steering_angle" and c.runtime.sensor_timeout_s == 0.3
    assert RobotRunConfig().agent.refine == ""  # on, with the agent's defaults
    assert RobotRunConfig.from_yaml_text("agent: {refine: 'iterations=30'}").agent.refine == "iterations=30"
    assert RobotRunConfig.from_yaml_text("agent: {refine: null}").agent.refine is None
    for text, where in [("topics: {rgbb: x}", "topics.rgbb"), ("runtime: {sensor_timeout_s: -1}", "sensor_timeout_s"),
                        ("frames: {T_base_camera: [1, 2]}", "T_base_camera"), ("robot: {kind: tank}", "tank"),
                        ("ros: {domain_id: 300}", "domain_id"), ("- a\n- b", "mapping"), ("a: [", "YAML"),
                        ("topics: {cmd_vel: 'a//b'}", "a//b"), ("agent: {refine: 'colour=red'}", "colour")]:
        with pytest.raises(ConfigError, match=where):
            cfg = RobotRunConfig.from_yaml_text(text, "robot.yaml")
            from dearllava.robot import rmw_zenoh as rz

            rz.fully_qualified(cfg.topics.cmd_vel.name)
    with pytest.raises(ConfigError, match="does not exist"):
        RobotRunConfig.from_yaml(tmp_path / "missing.yaml")
