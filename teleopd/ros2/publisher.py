"""The daemon's ROS 2 side: one node, and per binding the four topics, published beside the teleop keys."""

from __future__ import annotations

import logging
import time
from collections import Counter

import zenoh

from ..config import BindingConfig, Config
from .messages import ROS_TYPES, encode
from .names import Attachment, Topic, entity_gid, liveliness_node, liveliness_publisher, topic_name

__all__ = ["BindingTopics", "Ros2Node", "RosPublisher"]

log = logging.getLogger("teleopd.ros2")

# teleop output name -> the ROS 2 topics it feeds, with the binding id their names carry.
FEEDS = {
    "joints": ("robot_id", ("joint_commands", "joint_trajectory")),
    "gripper": ("robot_id", ("gripper",)),
    "gesture": ("sensor_id", ("gesture",)),
}


class RosPublisher:
    """One ROS 2 publisher: its Zenoh publisher, liveliness token (rmw_zenoh mode) and sequence numbers."""

    def __init__(self, session: zenoh.Session, topic: Topic, config: Config, zid: str, node_id: int, entity_id: int):
        ros2 = config.ros2
        self.topic = topic
        self.rmw = ros2.mode == "rmw_zenoh"
        key = topic.rmw_key(ros2.domain_id) if self.rmw else topic.bridge_key()
        # As rmw_zenoh declares a reliable keep-last publisher (rmw_publisher_data.cpp): reliable, DROP under
        # congestion. No Zenoh encoding is set there either.
        self._pub = session.declare_publisher(key, reliability=zenoh.Reliability.RELIABLE,
                                              congestion_control=zenoh.CongestionControl.DROP)
        self.key = key
        self._token = None
        self.gid = b""
        if self.rmw:
            self.token_key = liveliness_publisher(ros2.domain_id, zid, node_id, entity_id, ros2.namespace,
                                                  ros2.node_name, topic)
            self.gid = entity_gid(self.token_key)
            self._token = session.liveliness().declare_token(self.token_key)
        self._seq = 1  # PublisherData starts its sequence numbers at 1

    def put(self, payload: bytes) -> None:
        if self.rmw:
            attachment = Attachment(self._seq, time.time_ns(), self.gid).to_bytes()
            self._seq += 1
            self._pub.put(payload, attachment=attachment)
        else:
            self._pub.put(payload)  # zenoh-bridge-ros2dds: the raw CDR sample, no attachment

    def undeclare(self) -> None:
        if self._token is not None:
            self._token.undeclare()
        self._pub.undeclare()


class BindingTopics:
    """The ROS 2 topics of one binding; `publish` never raises: a failure is counted and logged (rate-limited)."""

    def __init__(self, publishers: dict[str, RosPublisher], period_s: float):
        self.publishers = publishers
        self.period_s = period_s
        self.published: Counter[str] = Counter()
        self.failed: Counter[str] = Counter()
        self._last_log = 0.0

    def publish(self, outputs: list[tuple[str, dict]]) -> None:
        """Publish what `outputs` (the teleop messages just sent) map to."""
        for name, msg in outputs:
            feed = FEEDS.get(name)
            if feed is None:
                continue
            for leaf in feed[1]:
                try:
                    self.publishers[leaf].put(encode(leaf, msg, self.period_s))
                    self.published[leaf] += 1
                except Exception as e:  # a ROS-side failure must never reach the teleop publish path
                    self.failed[leaf] += 1
                    now = time.monotonic()
                    if now - self._last_log > 5.0:
                        self._last_log = now
                        log.warning("ROS 2 publish on %s failed (%s: %s); counted in Status bindings[].ros2",
                                    self.publishers[leaf].topic.name, type(e).__name__, e)

    def status(self) -> dict:
        return {"published": dict(self.published), "failed": dict(self.failed),
                "failed_total": sum(self.failed.values())}

    def undeclare(self) -> None:
        for pub in self.publishers.values():
            pub.undeclare()


class Ros2Node:
    """The daemon as one ROS 2 node (`ros2 node list`: /<namespace>/<node_name>), owning every binding's topics."""

    NODE_ID = 0

    def __init__(self, session: zenoh.Session, config: Config):
        self.session = session
        self.config = config
        self.zid = str(session.info.zid())  # what zenoh-cpp's Id::to_string gives rmw_zenoh for the token
        ros2 = config.ros2
        self._token = None
        self.token_key = ""
        if ros2.mode == "rmw_zenoh":
            self.token_key = liveliness_node(ros2.domain_id, self.zid, self.NODE_ID, ros2.namespace, ros2.node_name)
            self._token = session.liveliness().declare_token(self.token_key)
        self._next_id = self.NODE_ID + 1
        self.bindings: list[BindingTopics] = []

    def topics_for(self, binding: BindingConfig) -> BindingTopics:
        """Declare the four topics of `binding` (publishers and their tokens)."""
        ros2 = self.config.ros2
        publishers = {}
        for id_field, leaves in FEEDS.values():
            for leaf in leaves:
                topic = Topic(topic_name(ros2.namespace, getattr(binding, id_field), leaf), ROS_TYPES[leaf])
                publishers[leaf] = RosPublisher(self.session, topic, self.config, self.zid, self.NODE_ID, self._next_id)
                self._next_id += 1
        # One frame period: the rate the daemon answers frames and holds at (30 Hz for a Kinect).
        topics = BindingTopics(publishers, 1.0 / binding.safety.publish_rate_hz)
        self.bindings.append(topics)
        return topics

    def undeclare(self) -> None:
        for topics in self.bindings:
            topics.undeclare()
        if self._token is not None:
            self._token.undeclare()
