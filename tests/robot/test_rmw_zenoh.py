"""rmw_zenoh's wire format against golden strings and bytes.

Where each golden value comes from:

* DOC: ``docs/design.md`` of ros2/rmw_zenoh (the May 2025 rewrite), sections "Topic and Service name
  mapping to Zenoh key expressions" and "Graph Cache" (key and token examples, String's type hash) and
  "Publishers" (attachment layout).
* JAZZY: strings and bytes captured from ROS 2 Jazzy's demo nodes on rmw_zenoh_cpp 0.2.13 (talker on
  ``chatter``, listener, ``static_transform_publisher``, a talker sample's attachment and payload), as
  published in another project's test suite; they check each other: the gid inside the captured
  attachment is XXH3-128 of the captured publisher token, and the payload is the CDR of "Hello World: 3".
* LYRICAL: a publisher token and its gid captured from rmw_zenoh_cpp 0.10.6 (ROS 2 Lyrical, image_tools'
  cam2image), from the same source; it carries the 0.10 line's extra ``backends`` chunk.
* ROS2CLI: type hashes as printed by ``ros2 topic info --verbose`` on real ROS 2 installations (Image,
  Twist), as quoted in public pages; the rest of the table is rosbags' computation (identical in its
  Jazzy, Kilted and latest type stores), recorded here so a change in rosbags is noticed.
No real ROS 2 node was available on this machine.
"""

from __future__ import annotations

import pytest

pytest.importorskip("rosbags")
pytest.importorskip("xxhash")

from dearllava.errors import ConfigError, DataFormatError
from dearllava.robot import rmw_zenoh as rz

STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"  # DOC
ADD_TWO_INTS_HASH = "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"  # DOC

# Every message type the runtime and the simulator bridge use, with its RIHS01 hash.
TYPE_HASHES = {
    "std_msgs/msg/String": STRING_HASH,  # DOC
    "sensor_msgs/msg/Image": "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47",  # ROS2CLI
    "geometry_msgs/msg/Twist": "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",  # ROS2CLI
    "sensor_msgs/msg/CameraInfo": "RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275",
    "nav_msgs/msg/Odometry": "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    "nav_msgs/msg/Path": "RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b",
    "sensor_msgs/msg/CompressedImage": "RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a",
}

# JAZZY captures (domain 87)
TALKER_CHATTER = ("@ros2_lv/87/78cf7f7f723020cd89f943acf3eb2710/0/11/MP/%/%/talker/%chatter/std_msgs::msg::dds_::"
                  "String_/" + STRING_HASH + "/::,7:,:,:,,")
LISTENER_CHATTER = ("@ros2_lv/87/f54a4cdf922715d7d8be8d57bc314b9b/0/11/MS/%/%/listener/%chatter/std_msgs::msg::"
                    "dds_::String_/" + STRING_HASH + "/::,10:,:,:,,")
TALKER_NODE = "@ros2_lv/87/78cf7f7f723020cd89f943acf3eb2710/0/0/NN/%/%/talker"
STATIC_TF = ("@ros2_lv/87/35014fbe89d585c32f08f47d73e62323/0/11/MP/%/%/static_transform_publisher_QjRTOJWJVsBx8onc/"
             "%tf_static/tf2_msgs::msg::dds_::TFMessage_/RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5ab"
             "e85d020f087/:1:,1:,:,:,,")
TALKER_ROSOUT_QOS = ":1:,1000:,:10,0:,,"  # /rosout: transient local, depth 1000, lifespan 10 s
CHATTER_ATTACHMENT = bytes.fromhex("0300000000000000dca5f02d39ace8181031b1bb10e2fda68e3b7018e216540748")
CHATTER_PAYLOAD = bytes.fromhex("000100000f00000048656c6c6f20576f726c643a203300")  # "Hello World: 3"
# LYRICAL capture (domain 77)
LYRICAL_CAM2IMAGE = ("@ros2_lv/77/1b98790c445491809533e78cc3304fd5/0/10/MP/%/%/cam2image/%lyrg%image_raw/"
                     "sensor_msgs::msg::dds_::Image_/" + TYPE_HASHES["sensor_msgs/msg/Image"] + "/::2,10:,:,:,,"
                     "/backends:cpu:")
LYRICAL_CAM2IMAGE_GID = "3d71c655915d7801d6885bcb18590281"


@pytest.mark.parametrize("msgtype,expected", sorted(TYPE_HASHES.items()))
def test_type_hashes(msgtype, expected):
    for distro in ("jazzy", "kilted", "latest"):
        assert rz.type_hash(msgtype, distro) == expected


def test_dds_type_names():
    assert rz.dds_type_name("std_msgs/msg/String") == "std_msgs::msg::dds_::String_"  # DOC
    assert rz.dds_type_name("sensor_msgs/msg/Image") == "sensor_msgs::msg::dds_::Image_"
    with pytest.raises(ConfigError):
        rz.dds_type_name("sensor_msgs/Image")


def test_data_keys_from_the_design_document():
    assert rz.topic_key(0, "chatter", "std_msgs/msg/String") == (
        "0/chatter/std_msgs::msg::dds_::String_/" + STRING_HASH)  # DOC
    assert rz.topic_key(0, "chatter", "std_msgs/msg/String", namespace="/robot1") == (
        "0/robot1/chatter/std_msgs::msg::dds_::String_/" + STRING_HASH)  # DOC
    assert rz.topic_key(0, "/robot1/chatter", "std_msgs/msg/String") == rz.topic_key(
        0, "chatter", "std_msgs/msg/String", namespace="/robot1")
    assert rz.topic_key(87, "/chatter", "std_msgs/msg/String") == "87/chatter/std_msgs::msg::dds_::String_/" + STRING_HASH


def test_liveliness_tokens_from_the_design_document():
    # DOC "listener node" and its subscription, "talker" publisher (domain 2 in the document's examples)
    assert rz.node_token(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, "/", "listener") == (
        "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener")
    assert rz.entity_token(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, 10, rz.SUBSCRIPTION, "/", "listener", "/chatter",
                           "std_msgs/msg/String", rz.Qos(depth=10)) == (
        "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/std_msgs::msg::dds_::String_/"
        + STRING_HASH + "/::,10:,:,:,,")
    assert rz.entity_token(2, "8b20917502ee955ac4476e0266340d5c", 0, 10, rz.PUBLISHER, "/", "talker", "chatter",
                           "std_msgs/msg/String", rz.Qos(depth=7)) == (
        "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/"
        + STRING_HASH + "/::,7:,:,:,,")


def test_liveliness_tokens_captured_from_jazzy():
    zid = "78cf7f7f723020cd89f943acf3eb2710"
    assert rz.node_token(87, zid, 0, "/", "talker") == TALKER_NODE
    assert rz.entity_token(87, zid, 0, 11, rz.PUBLISHER, "/", "talker", "/chatter", "std_msgs/msg/String",
                           rz.Qos(depth=7)) == TALKER_CHATTER
    assert rz.entity_token(87, "f54a4cdf922715d7d8be8d57bc314b9b", 0, 11, rz.SUBSCRIPTION, "/", "listener", "chatter",
                           "std_msgs/msg/String", rz.Qos(depth=10)) == LISTENER_CHATTER
    tf_qos = rz.Qos(durability="transient_local", depth=1)
    assert rz.entity_token(87, "35014fbe89d585c32f08f47d73e62323", 0, 11, rz.PUBLISHER, "/",
                           "static_transform_publisher_QjRTOJWJVsBx8onc", "/tf_static", "tf2_msgs/msg/TFMessage",
                           tf_qos) == STATIC_TF


def test_qos_strings():
    assert rz.Qos(depth=7).keyexpr() == "::,7:,:,:,,"  # DOC / JAZZY talker
    assert rz.Qos(durability="transient_local", depth=1).keyexpr() == ":1:,1:,:,:,,"  # JAZZY tf_static
    assert rz.Qos(durability="transient_local", depth=1000, lifespan=(10, 0)).keyexpr() == TALKER_ROSOUT_QOS
    assert rz.Qos(history="keep_all", depth=10).keyexpr() == "::2,10:,:,:,,"  # LYRICAL cam2image
    # rmw_zenoh's own defaults are left out; system defaults and depth 0 are adapted first
    assert rz.Qos(depth=42).keyexpr() == "::,:,:,:,,"
    assert rz.Qos(reliability="system_default", durability="system_default", depth=0).keyexpr() == "::,:,:,:,,"
    assert rz.SENSOR_QOS.keyexpr() == "2::,5:,:,:,,"
    assert rz.Qos(deadline=(0, 0)).keyexpr() == "::,10:,:,:,,"  # RMW_DURATION_UNSPECIFIED -> infinite
    with pytest.raises(ConfigError):
        rz.Qos(reliability="sometimes")


def test_attachment_layout_and_the_captured_talker_sample():
    att = rz.Attachment.decode(CHATTER_ATTACHMENT)
    assert att.sequence_number == 3 and att.source_timestamp_ns == 1794873813091001820
    assert att.encode() == CHATTER_ATTACHMENT
    assert len(CHATTER_ATTACHMENT) == rz.ATTACHMENT_SIZE == 33
    assert att.gid == rz.gid(TALKER_CHATTER)  # the gid is XXH3-128 of the publisher's token
    # layout from DOC: int64 LE seq, int64 LE ns timestamp, length byte 16, 16-byte gid
    raw = rz.Attachment(1, 2, bytes(range(16))).encode()
    assert raw == (b"\x01" + b"\x00" * 7 + b"\x02" + b"\x00" * 7 + b"\x10" + bytes(range(16)))
    for bad in (b"", CHATTER_ATTACHMENT[:-1], CHATTER_ATTACHMENT[:16] + b"\x0f" + CHATTER_ATTACHMENT[17:]):
        with pytest.raises(DataFormatError):
            rz.Attachment.decode(bad)


def test_attachment_matches_zenoh_ext_serialisation():
    zenoh_ext = pytest.importorskip("zenoh.ext")
    att = rz.Attachment.decode(CHATTER_ATTACHMENT)
    ser = zenoh_ext.z_serialize((zenoh_ext.Int64(att.sequence_number), zenoh_ext.Int64(att.source_timestamp_ns),
                                 att.gid)).to_bytes()
    assert ser == CHATTER_ATTACHMENT


def test_gid_of_a_lyrical_token():
    assert rz.gid(LYRICAL_CAM2IMAGE).hex() == LYRICAL_CAM2IMAGE_GID


def test_cdr_payload_of_the_captured_sample():
    store = rz.typestore("jazzy")
    msg = store.deserialize_cdr(CHATTER_PAYLOAD, "std_msgs/msg/String")
    assert msg.data == "Hello World: 3"
    assert bytes(store.serialize_cdr(msg, "std_msgs/msg/String")) == CHATTER_PAYLOAD


@pytest.mark.parametrize("key", [TALKER_CHATTER, LISTENER_CHATTER, TALKER_NODE, STATIC_TF, LYRICAL_CAM2IMAGE])
def test_tokens_parse(key):
    t = rz.parse_token(key)
    assert t.kind in rz.ENTITY_KINDS and t.namespace == "/" and t.enclave == "/"
    if t.kind != rz.NODE:
        assert t.topic.startswith("/") and t.type_hash.startswith("RIHS01_")


def test_parse_token_rejects_malformed():
    for bad in ("@ros2_lv/87/x", TALKER_CHATTER.replace("/MP/", "/XX/"), TALKER_NODE + "/extra",
                "@ros2_lv/x/78cf/0/0/NN/%/%/talker"):
        with pytest.raises(DataFormatError):
            rz.parse_token(bad)
    assert rz.parse_token(LYRICAL_CAM2IMAGE).extra == ("backends:cpu:",)


def test_names_are_checked():
    assert rz.fully_qualified("cmd_vel", "/robot1") == "/robot1/cmd_vel"
    assert rz.fully_qualified("/zed/zed_node/odom") == "/zed/zed_node/odom"
    for bad in ("", "a//b", "3d/points", "x/", "a b", "~/private"):
        with pytest.raises(ConfigError):
            rz.fully_qualified(bad)
    with pytest.raises(ConfigError):
        rz.check_node_name("my-node")
    with pytest.raises(ConfigError):
        rz.type_hash("my_msgs/msg/Unknown")
