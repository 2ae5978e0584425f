"""ROS 2 topics over Zenoh without a ROS install: rmw_zenoh's wire format, or zenoh-bridge-ros2dds' plain keys."""

from .messages import ROS_TYPES, RosMessageError, decode_joint_state, encode
from .names import Attachment, Topic, joint_states_keyexpr, liveliness_node, liveliness_publisher
from .publisher import BindingTopics, Ros2Node

__all__ = [
    "ROS_TYPES", "Attachment", "BindingTopics", "Ros2Node", "RosMessageError", "Topic", "decode_joint_state",
    "encode", "joint_states_keyexpr", "liveliness_node", "liveliness_publisher",
]
