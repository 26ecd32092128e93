"""rmw_zenoh's wire format against its documented known answers (rmw_zenoh ``docs/design.md``)."""

from __future__ import annotations

import math
import struct

import pytest

from swarm.errors import MessageError
from swarm.ros2 import wire
from swarm.ros2.names import Topics, mangle, ros_name

STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"


def test_topic_keys_are_the_documented_ones() -> None:
    assert wire.type_hash("std_msgs/msg/String") == STRING_HASH
    assert wire.topic_key(0, "/chatter", "std_msgs/msg/String") == f"0/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
    assert (wire.topic_key(0, "/robot1/chatter", "std_msgs/msg/String")
            == f"0/robot1/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}")
    assert wire.type_hash(wire.POSE_COV) == "RIHS01_26432f9803e43727d3c8f668d1fdb3c630f548af631e2f4e31382371bfea3b6e"
    assert wire.dds_type(wire.ODOMETRY) == "nav_msgs::msg::dds_::Odometry_"


def test_liveliness_tokens_are_the_documented_ones() -> None:
    listener = wire.NodeId(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, "/", "listener")
    assert listener.token() == "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
    talker = wire.NodeId(2, "8b20917502ee955ac4476e0266340d5c", 0, "/", "talker")
    assert (talker.publisher_token(10, "/chatter", "std_msgs/msg/String", "::,7:,:,:,,")
            == "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/"
               f"{STRING_HASH}/::,7:,:,:,,")
    ours = wire.NodeId(0, "ab", 0, "/NS2", "r0").publisher_token(3, Topics("NS2").neighbor("r0", "r1"), wire.POSE_COV)
    assert ours.split("/")[5:10] == ["MP", "%", "%NS2", "r0", "%NS2%r0%neighbors%r1"]
    assert mangle("/a/b") == "%a%b" and ros_name("paper-3robots") == "paper_3robots" and ros_name("3x") == "swarm_3x"


def test_attachment_is_seq_stamp_and_a_length_prefixed_gid() -> None:
    gid = wire.gid("@ros2_lv/0/x")
    raw = wire.attachment(7, 123456789, gid)
    assert len(raw) == 33 == wire.ATTACHMENT_BYTES
    assert raw == struct.pack("<qq", 7, 123456789) + bytes([16]) + gid
    assert wire.parse_attachment(raw) == (7, 123456789, gid)
    with pytest.raises(MessageError, match="33 bytes"):
        wire.parse_attachment(raw[:-1])
    with pytest.raises(MessageError, match="16-byte gid"):
        wire.parse_attachment(raw[:16] + bytes([15]) + gid)


def test_zenoh_ext_serializer_writes_the_same_attachment() -> None:
    """rmw_zenoh writes it with zenoh-cpp's ext::Serializer; zenoh-python's is the same format."""
    from zenoh.ext import Int64, z_serialize

    gid = wire.gid("t")
    ext = z_serialize(Int64(5)).to_bytes() + z_serialize(Int64(99)).to_bytes() + z_serialize(gid).to_bytes()
    assert ext == wire.attachment(5, 99, gid)


def test_cdr_round_trip_header_and_covariance_layout() -> None:
    m = wire.pose_cov(wire.stamp_ns_of(1.5), "r0/odom", 1.25, -2.5, (0.3, 0.1, 0.2))
    raw = wire.encode(m, wire.POSE_COV)
    assert raw[:4] == wire.CDR_HEADER
    back = wire.decode(raw, wire.POSE_COV)
    assert (back.header.stamp.sec, back.header.stamp.nanosec, back.header.frame_id) == (1, 500_000_000, "r0/odom")
    c = back.pose.covariance.reshape(6, 6)
    assert c[0, 0] == 0.3 and c[0, 1] == c[1, 0] == 0.1 and c[1, 1] == 0.2
    assert list(c.diagonal()[2:]) == [wire.UNKNOWN_VAR] * 4
    odom = wire.decode(wire.encode(wire.odometry(0, "r1", 1.0, 2.0, 2.5), wire.ODOMETRY), wire.ODOMETRY)
    assert math.isclose(wire.yaw_of(odom.pose.pose.orientation), 2.5)
    assert (odom.header.frame_id, odom.child_frame_id) == ("r1/odom", "r1/base_link")


@pytest.mark.parametrize("payload", [b"", b"\x00\x01\x00\x00", b"\x00\x01\x00\x00\x01", b"garbage!", b"\x00\x00\x00\x00" * 9])
def test_decode_rejects_what_is_not_the_type(payload: bytes) -> None:
    with pytest.raises(MessageError):
        wire.decode(payload, wire.ODOMETRY)
