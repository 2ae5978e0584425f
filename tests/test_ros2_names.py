"""rmw_zenoh's names, pinned: topic keys, liveliness tokens, QoS string, GIDs and the 33-byte attachment."""

from __future__ import annotations

import struct

import pytest

from teleopd.ros2 import ROS_TYPES, Attachment, Topic, joint_states_keyexpr, liveliness_node, liveliness_publisher
from teleopd.ros2.names import QOS, entity_gid, topic_name

JOINTS = Topic("/teleop/arm0/joint_commands", ROS_TYPES["joint_commands"])
STRING = ROS_TYPES["gesture"]


def test_topic_names():
    """/<namespace>/<id>/<leaf>; no namespace gives /<id>/<leaf>."""
    assert topic_name("teleop", "arm0", "joint_commands") == "/teleop/arm0/joint_commands"
    assert topic_name("/cell3/teleop/", "arm0", "gripper") == "/cell3/teleop/arm0/gripper"
    assert topic_name("", "kinect0", "gesture") == "/kinect0/gesture"


def test_rmw_key_is_domain_topic_type_hash():
    """<domain_id>/<topic without leading slash>/<DDS type name>/<RIHS01 hash>."""
    assert JOINTS.rmw_key(0) == ("0/teleop/arm0/joint_commands/sensor_msgs::msg::dds_::JointState_/"
                                 "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e")


def test_rmw_key_matches_the_design_doc_example():
    """rmw_zenoh's docs/design.md: the chatter topic under the /robot1 namespace."""
    assert Topic("/robot1/chatter", STRING).rmw_key(0) == (
        "0/robot1/chatter/std_msgs::msg::dds_::String_/"
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18")


def test_bridge_key_is_the_bare_topic():
    """zenoh-bridge-ros2dds: the topic name without its leading slash."""
    assert JOINTS.bridge_key() == "teleop/arm0/joint_commands"


def test_node_token():
    """NN token: node id twice, enclave and namespace mangled."""
    assert liveliness_node(0, "aac3178e146ba6f1fc6e6a4085e77f21", 0, "teleop", "teleopd") == (
        "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%teleop/teleopd")


def test_node_token_without_namespace_matches_the_design_doc():
    """design.md's listener node token (an empty namespace is '%')."""
    assert liveliness_node(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, "", "listener") == (
        "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener")


def test_publisher_token_matches_the_design_doc():
    """design.md's talker publisher token, rebuilt with its QoS string (depth 7)."""
    talker = Topic("/chatter", STRING)
    assert liveliness_publisher(2, "8b20917502ee955ac4476e0266340d5c", 0, 10, "", "talker", talker,
                                qos="::,7:,:,:,,") == (
        "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/"
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,")


def test_publisher_token_of_joint_commands():
    """Our MP token: topic mangled, reliable volatile keep-last 1."""
    assert QOS == "::,1:,:,:,,"
    assert liveliness_publisher(0, "0123abcd", 0, 3, "teleop", "teleopd", JOINTS) == (
        "@ros2_lv/0/0123abcd/0/3/MP/%/%teleop/teleopd/%teleop%arm0%joint_commands/"
        "sensor_msgs::msg::dds_::JointState_/"
        "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e/::,1:,:,:,,")


@pytest.mark.parametrize(("key", "gid"), [
    # Expected values printed by rmw_zenoh's own simplified_xxhash3.cpp (low64 then high64, as Entity::Entity
    # copies them), compiled with g++ from ros2/rmw_zenoh.
    ("@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/"
     "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,",
     "ac170f31eadcd9ff0cd86d7a17907d1c"),
    ("@ros2_lv/0/0123abcd/0/3/MP/%/%teleop/teleopd/%teleop%arm0%joint_commands/sensor_msgs::msg::dds_::JointState_/"
     "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e/::,1:,:,:,,",
     "86924210a78e61c28e35c9c445bc0a70"),
    ("a" * 300, "217eebd88175d1c105208db22c3f565e"),  # past 240 bytes: XXH3's long-input path
])
def test_gid_is_rmw_zenohs_hash_of_the_token(key, gid):
    """The 16-byte GID equals the one rmw_zenoh computes from the same liveliness key."""
    assert entity_gid(key).hex() == gid


def test_attachment_layout():
    """33 bytes: int64 LE sequence, int64 LE source timestamp, 0x10, the 16-byte GID."""
    gid = bytes(range(16))
    data = Attachment(5, 1_700_000_000_123_456_789, gid).to_bytes()
    assert len(data) == 33
    assert data == struct.pack("<qqB16s", 5, 1_700_000_000_123_456_789, 16, gid)


def test_attachment_round_trip():
    """from_bytes reads what to_bytes writes."""
    a = Attachment(2**40, -3, b"\xff" * 16)
    assert Attachment.from_bytes(a.to_bytes()) == a


@pytest.mark.parametrize("data", [b"", b"\x00" * 32, struct.pack("<qqB24s", 1, 2, 24, b"\x00" * 24)])
def test_attachment_rejects_other_layouts(data):
    """Anything but 33 bytes with a 16-byte GID (e.g. the older string-keyed attachment) is refused."""
    with pytest.raises(ValueError, match="not an rmw_zenoh attachment"):
        Attachment.from_bytes(data)


def test_joint_states_keyexpr():
    """Measured state: any type hash in rmw_zenoh mode (Humble writes none), the bare topic in bridge mode."""
    assert joint_states_keyexpr(0, "teleop", "arm0", "rmw_zenoh") == (
        "0/teleop/arm0/joint_states/sensor_msgs::msg::dds_::JointState_/*")
    assert joint_states_keyexpr(0, "teleop", "arm0", "bridge") == "teleop/arm0/joint_states"


def test_joint_states_keyexpr_matches_jazzy_and_humble_publishers():
    """The wildcard hash chunk matches a Jazzy key (RIHS01) and a Humble one (TypeHashNotSupported), nothing else."""
    import zenoh

    sub = zenoh.KeyExpr(joint_states_keyexpr(0, "teleop", "arm0", "rmw_zenoh"))
    jazzy = Topic("/teleop/arm0/joint_states", ROS_TYPES["joint_commands"]).rmw_key(0)
    humble = "0/teleop/arm0/joint_states/sensor_msgs::msg::dds_::JointState_/TypeHashNotSupported"
    assert sub.intersects(zenoh.KeyExpr(jazzy)) and sub.intersects(zenoh.KeyExpr(humble))
    assert not sub.intersects(zenoh.KeyExpr(Topic("/teleop/arm1/joint_states", ROS_TYPES["joint_commands"]).rmw_key(0)))
    assert not sub.intersects(zenoh.KeyExpr(Topic("/teleop/arm0/joint_states", STRING).rmw_key(0)))
