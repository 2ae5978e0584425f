"""A ROS 2 publish that fails is counted and logged, never raised into the teleop publish path."""

from __future__ import annotations

from teleopd.config import BindingConfig, Config, Ros2Config
from teleopd.loopback import open_session
from teleopd.ros2 import Ros2Node

from .test_ros2_messages import joint_command


def test_failed_publish_is_counted_not_raised():
    """An undeclared Zenoh publisher under one topic: that topic counts failures, the others still publish."""
    session = open_session()
    try:
        node = Ros2Node(session, Config(ros2=Ros2Config(enabled=True)))
        topics = node.topics_for(BindingConfig())
        topics.publishers["joint_trajectory"]._pub.undeclare()  # its next put fails inside Zenoh
        topics.publish([("joints", joint_command()), ("joints", joint_command())])
        assert topics.status() == {"published": {"joint_commands": 2}, "failed": {"joint_trajectory": 2},
                                   "failed_total": 2}
        topics.publish([("joints", joint_command(positions=["not", "a", "number"]))])  # fails to encode
        assert topics.status()["failed"]["joint_commands"] == 1
    finally:
        session.close()
