"""teleop messages as ROS 2 messages: CDR with its encapsulation header (rosbags' serializer), and back."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np
from rosbags.typesys import Stores, get_typestore

__all__ = ["ROS_TYPES", "RosMessageError", "RosType", "decode_joint_state", "encode", "typestore"]


@dataclass(frozen=True)
class RosType:
    """One ROS 2 message type: its name, its DDS name (rmw_zenoh's key chunk) and its RIHS01 hash."""

    name: str  # e.g. "sensor_msgs/msg/JointState"
    dds_name: str  # e.g. "sensor_msgs::msg::dds_::JointState_"
    hash: str  # "RIHS01_<sha256 hex>" (REP-2016), computed from the message definitions


@cache
def typestore():
    """The message definitions of ROS 2 Jazzy (type hashes exist from Iron on; Humble has none)."""
    return get_typestore(Stores.ROS2_JAZZY)


def _ros_type(name: str) -> RosType:
    package, kind, short = name.split("/")
    # The DDS name rosidl_typesupport_fastrtps gives a message, as rmw_zenoh puts it in its keys
    # (rmw_zenoh_cpp/src/detail/type_support_common.cpp: <pkg>::<msg>::dds_::<Name>_).
    return RosType(name, f"{package}::{kind}::dds_::{short}_", typestore().hash_rihs01(name))


# Output name (as the daemon's stages emit it) -> ROS 2 type of its topic.
ROS_TYPES = {
    "joint_commands": _ros_type("sensor_msgs/msg/JointState"),
    "joint_trajectory": _ros_type("trajectory_msgs/msg/JointTrajectory"),
    "gripper": _ros_type("std_msgs/msg/Float64"),
    "gesture": _ros_type("std_msgs/msg/String"),
}


class RosMessageError(ValueError):
    """A ROS 2 payload that does not decode, or decodes to values a robot state must not have."""


def _types():
    return typestore().types


def _time(stamp_ns: int):
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return _types()["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def _header(stamp_ns: int, frame_id: str = ""):
    return _types()["std_msgs/msg/Header"](stamp=_time(stamp_ns), frame_id=frame_id)


def _f64(values) -> np.ndarray:
    return np.asarray(values, dtype=np.float64)


def joint_state(cmd: dict):
    """sensor_msgs/JointState of a JointCommand: names, positions, velocities; no efforts."""
    return _types()["sensor_msgs/msg/JointState"](
        header=_header(cmd["stamp_ns"]), name=list(cmd["names"]), position=_f64(cmd["positions"]),
        velocity=_f64(cmd["velocities"]), effort=_f64([]))


def joint_trajectory(cmd: dict, period_s: float):
    """trajectory_msgs/JointTrajectory with one point, reached one frame period from receipt.

    header.stamp is zero: a trajectory controller then starts it on arrival (a past stamp would have the point
    already expired by the time it lands, and the controller would skip it).
    """
    t = _types()
    sec, nanosec = divmod(round(period_s * 1e9), 1_000_000_000)
    point = t["trajectory_msgs/msg/JointTrajectoryPoint"](
        positions=_f64(cmd["positions"]), velocities=_f64(cmd["velocities"]), accelerations=_f64([]),
        effort=_f64([]), time_from_start=t["builtin_interfaces/msg/Duration"](sec=sec, nanosec=nanosec))
    return t["trajectory_msgs/msg/JointTrajectory"](header=_header(0), joint_names=list(cmd["names"]),
                                                    points=[point])


def gripper(cmd: dict):
    """std_msgs/Float64 of a GripperCommand: 0.0 open, 1.0 closed."""
    return _types()["std_msgs/msg/Float64"](data=1.0 if cmd["command"] == "closed" else 0.0)


def gesture(event: dict):
    """std_msgs/String of a GestureEvent: its label."""
    return _types()["std_msgs/msg/String"](data=event["label"])


def encode(topic: str, msg: dict, period_s: float) -> bytes:
    """The CDR bytes (little-endian, with the 4-byte encapsulation header) of `topic` for teleop message `msg`."""
    ros = ROS_TYPES[topic]
    if topic == "joint_commands":
        value = joint_state(msg)
    elif topic == "joint_trajectory":
        value = joint_trajectory(msg, period_s)
    elif topic == "gripper":
        value = gripper(msg)
    else:
        value = gesture(msg)
    return bytes(typestore().serialize_cdr(value, ros.name))


def decode_joint_state(payload: bytes) -> dict:
    """A sensor_msgs/JointState CDR sample as {stamp_ns, frame_id, names, positions, velocities, efforts}.

    Positions, velocities and efforts are lists of floats; velocities and efforts may be empty (ROS allows it),
    positions must match names. Raises RosMessageError naming what is wrong.
    """
    if len(payload) < 4 or payload[0] != 0 or payload[1] not in (0, 1):
        raise RosMessageError(f"not a CDR sample (encapsulation header {bytes(payload[:4]).hex() or 'missing'})")
    try:
        msg = typestore().deserialize_cdr(bytes(payload), "sensor_msgs/msg/JointState")
    except Exception as e:  # rosbags raises several kinds on short or garbled buffers
        raise RosMessageError(f"sensor_msgs/JointState does not decode ({type(e).__name__}: {e})") from None
    names = list(msg.name)
    out = {"stamp_ns": msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
           "frame_id": msg.header.frame_id, "names": names}
    for field, key in (("position", "positions"), ("velocity", "velocities"), ("effort", "efforts")):
        values = [float(v) for v in getattr(msg, field)]
        if values and len(values) != len(names):
            raise RosMessageError(f"JointState.{field}: {len(values)} values for {len(names)} names")
        if not all(math.isfinite(v) for v in values):
            raise RosMessageError(f"JointState.{field}: NaN or infinite value")
        out[key] = values
    if len(out["positions"]) != len(names):
        raise RosMessageError(f"JointState.position: {len(out['positions'])} values for {len(names)} names")
    if len(set(names)) != len(names):
        raise RosMessageError("JointState.name: a joint is named twice")
    return out
