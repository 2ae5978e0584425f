"""ROS 2 CDR of teleop messages, checked with an independent decoder (pycdr2), and the pinned type hashes."""

import math
import struct
from dataclasses import dataclass

import pytest
from pycdr2 import IdlStruct
from pycdr2.types import float64, int32, sequence, uint32

from teleopd import messages
from teleopd.ros2 import ROS_TYPES, RosMessageError, decode_joint_state, encode
from teleopd.ros2.messages import typestore


# The ROS 2 message definitions (sensor_msgs, trajectory_msgs, std_msgs, builtin_interfaces) as pycdr2 IDL.
@dataclass
class Time(IdlStruct, typename="builtin_interfaces/msg/Time"):
    sec: int32
    nanosec: uint32


@dataclass
class Duration(IdlStruct, typename="builtin_interfaces/msg/Duration"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs/msg/Header"):
    stamp: Time
    frame_id: str


@dataclass
class JointState(IdlStruct, typename="sensor_msgs/msg/JointState"):
    header: Header
    name: sequence[str]
    position: sequence[float64]
    velocity: sequence[float64]
    effort: sequence[float64]


@dataclass
class JointTrajectoryPoint(IdlStruct, typename="trajectory_msgs/msg/JointTrajectoryPoint"):
    positions: sequence[float64]
    velocities: sequence[float64]
    accelerations: sequence[float64]
    effort: sequence[float64]
    time_from_start: Duration


@dataclass
class JointTrajectory(IdlStruct, typename="trajectory_msgs/msg/JointTrajectory"):
    header: Header
    joint_names: sequence[str]
    points: sequence[JointTrajectoryPoint]


@dataclass
class Float64(IdlStruct, typename="std_msgs/msg/Float64"):
    data: float64


@dataclass
class String(IdlStruct, typename="std_msgs/msg/String"):
    data: str


SOURCE = {"sensor_id": "kinect0", "seq": 7, "stamp_ns": 1_700_000_000_123_456_789}


def joint_command(**over) -> dict:
    fields = dict(robot_id="arm0", seq=7, stamp_ns=1_700_000_000_123_456_789, source=SOURCE,
                  names=["joint_1", "joint_2", "joint_3"], positions=[0.1, -1.25, 2.5], velocities=[0.0, 0.5, -0.25],
                  target=[0.3, 0.0, 0.4], reachable=True, ik_error_m=0.0001, mode="mirror", state="tracking")
    fields.update(over)
    return messages.make("teleop.JointCommand", **fields)


def test_type_hashes_are_pinned():
    """The RIHS01 hashes computed from the message definitions are those ROS 2 Jazzy publishes under."""
    assert {k: v.hash for k, v in ROS_TYPES.items()} == {
        "joint_commands": "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
        "joint_trajectory": "RIHS01_179b33eba59d676f6d967ac71fe35e7ca2f64b2f3928f4a018cec115e213796e",
        "gripper": "RIHS01_705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a",
        # rmw_zenoh's docs/design.md gives this one for the chatter demo:
        "gesture": "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    }


def test_dds_type_names():
    """Key and token carry the DDS type name rmw_zenoh derives (<pkg>::msg::dds_::<Name>_)."""
    assert ROS_TYPES["joint_commands"].dds_name == "sensor_msgs::msg::dds_::JointState_"
    assert ROS_TYPES["joint_trajectory"].dds_name == "trajectory_msgs::msg::dds_::JointTrajectory_"
    assert ROS_TYPES["gripper"].dds_name == "std_msgs::msg::dds_::Float64_"
    assert ROS_TYPES["gesture"].dds_name == "std_msgs::msg::dds_::String_"


def test_cdr_starts_with_the_little_endian_encapsulation_header():
    """Every payload opens with CDR_LE's 00 01 00 00."""
    for topic, msg in (("joint_commands", joint_command()), ("gripper", gripper_command("open"))):
        assert encode(topic, msg, 1 / 30)[:4] == b"\x00\x01\x00\x00"


def test_joint_state_decodes_with_pycdr2():
    """A JointCommand's JointState, read by pycdr2, carries its stamp, names, positions and velocities."""
    cmd = joint_command()
    got = JointState.deserialize(encode("joint_commands", cmd, 1 / 30))
    assert (got.header.stamp.sec, got.header.stamp.nanosec) == (1_700_000_000, 123_456_789)
    assert got.header.frame_id == ""
    assert got.name == cmd["names"]
    assert got.position == cmd["positions"]
    assert got.velocity == cmd["velocities"]
    assert got.effort == []


def test_joint_state_bytes_equal_pycdr2s_encoding():
    """Byte for byte the CDR pycdr2 writes for the same message."""
    cmd = joint_command()
    ours = encode("joint_commands", cmd, 1 / 30)
    theirs = JointState(Header(Time(1_700_000_000, 123_456_789), ""), cmd["names"], cmd["positions"],
                        cmd["velocities"], []).serialize()
    assert ours == theirs


def test_joint_trajectory_has_one_point_one_frame_ahead():
    """One point with the command's positions and velocities, time_from_start = one frame period, stamp 0."""
    cmd = joint_command()
    got = JointTrajectory.deserialize(encode("joint_trajectory", cmd, 1 / 30))
    assert got.joint_names == cmd["names"]
    assert (got.header.stamp.sec, got.header.stamp.nanosec) == (0, 0)
    assert len(got.points) == 1
    point = got.points[0]
    assert point.positions == cmd["positions"] and point.velocities == cmd["velocities"]
    assert (point.time_from_start.sec, point.time_from_start.nanosec) == (0, 33_333_333)


def gripper_command(command: str) -> dict:
    return messages.make("teleop.GripperCommand", robot_id="arm0", seq=7, stamp_ns=1, source=SOURCE,
                         command=command, p_closed=0.9 if command == "closed" else 0.1, state="tracking")


@pytest.mark.parametrize(("command", "value"), [("open", 0.0), ("closed", 1.0)])
def test_gripper_is_zero_open_one_closed(command, value):
    """std_msgs/Float64: 0 open, 1 closed."""
    assert Float64.deserialize(encode("gripper", gripper_command(command), 1 / 30)).data == value


def test_gesture_is_its_label():
    """std_msgs/String carries the gesture label."""
    event = messages.make("teleop.GestureEvent", sensor_id="kinect0", seq=3, stamp_ns=1, body_id=1, label="stop",
                          confidence=0.99, scores={"stop": 0.99})
    assert String.deserialize(encode("gesture", event, 1 / 30)).data == "stop"


def test_decode_joint_state_reads_pycdr2s_bytes():
    """decode_joint_state reads a JointState another encoder wrote."""
    payload = JointState(Header(Time(12, 5), "base_link"), ["a", "b"], [0.5, -0.5], [], [1.0, 2.0]).serialize()
    assert decode_joint_state(payload) == {"stamp_ns": 12_000_000_005, "frame_id": "base_link", "names": ["a", "b"],
                                           "positions": [0.5, -0.5], "velocities": [], "efforts": [1.0, 2.0]}


@pytest.mark.parametrize(("payload", "why"), [
    (b"", "encapsulation header"),
    (b"\x00\x01\x00\x00\x01", "does not decode"),
    (JointState(Header(Time(0, 0), ""), ["a", "b"], [0.5], [], []).serialize(), "1 values for 2 names"),
    (JointState(Header(Time(0, 0), ""), ["a"], [math.nan], [], []).serialize(), "NaN"),
    (JointState(Header(Time(0, 0), ""), ["a", "a"], [1.0, 2.0], [], []).serialize(), "named twice"),
    (JointState(Header(Time(0, 0), ""), ["a"], [1.0], [0.0, 1.0], []).serialize(), "velocity: 2 values"),
])
def test_decode_joint_state_rejects_bad_samples(payload, why):
    """A short, garbled or inconsistent JointState is a RosMessageError saying what is wrong."""
    with pytest.raises(RosMessageError, match=why):
        decode_joint_state(payload)


def test_big_endian_joint_state_decodes():
    """A big-endian CDR sample (header 00 00) decodes too."""
    le = encode("joint_commands", joint_command(), 1 / 30)
    js = typestore().deserialize_cdr(le, "sensor_msgs/msg/JointState")
    be = typestore().serialize_cdr(js, "sensor_msgs/msg/JointState", little_endian=False)
    assert be[:2] == b"\x00\x00"
    assert decode_joint_state(be)["positions"] == joint_command()["positions"]
    assert struct.unpack(">i", be[4:8])[0] == 1_700_000_000
