"""rmw_zenoh's names on the wire: topic keys, liveliness tokens, entity GIDs and the sample attachment.

Every layout here follows rmw_zenoh_cpp (ros2/rmw_zenoh, docs/design.md and the sources named below).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import xxhash
import zenoh
from zenoh.ext import Int64, z_deserialize, z_serialize

from .messages import ROS_TYPES, RosType

__all__ = ["ADMIN_SPACE", "Attachment", "QOS", "Topic", "entity_gid", "joint_states_keyexpr", "liveliness_node",
           "liveliness_publisher", "mangle", "topic_name"]

ADMIN_SPACE = "@ros2_lv"  # liveliness_utils.cpp ADMIN_SPACE
# qos_to_keyexpr() (liveliness_utils.cpp) writes only what differs from rmw_zenoh's defaults (qos.cpp: reliable,
# volatile, keep-last 42, infinite deadline/lifespan/lease, automatic liveliness) as
# "<reliability>:<durability>:<history>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:<liveliness>,<lease s>,<ns>".
# Ours: reliable, volatile, keep-last 1 (commands are latest-value) -> only the depth is written.
QOS = "::,1:,:,:,,"


def mangle(name: str) -> str:
    """mangle_name() of liveliness_utils.cpp: every '/' becomes '%'."""
    return name.replace("/", "%")


def topic_name(namespace: str, ident: str, leaf: str) -> str:
    """The fully qualified ROS 2 topic name /<namespace>/<ident>/<leaf> (no namespace: /<ident>/<leaf>)."""
    ns = namespace.strip("/")
    return "/" + "/".join(p for p in (ns, ident, leaf) if p)


def node_namespace(namespace: str) -> str:
    """The node's namespace as rcl gives it: "/" when empty, else with one leading slash."""
    return "/" + namespace.strip("/")


@dataclass(frozen=True)
class Topic:
    """One ROS 2 topic of one type, and its Zenoh key in either mode."""

    name: str  # fully qualified, e.g. /teleop/arm0/joint_commands
    type: RosType

    def rmw_key(self, domain_id: int) -> str:
        """TopicInfo::TopicInfo (liveliness_utils.cpp): <domain>/<name, end slashes stripped>/<type>/<hash>."""
        return f"{domain_id}/{self.name.strip('/')}/{self.type.dds_name}/{self.type.hash}"

    def bridge_key(self) -> str:
        """zenoh-bridge-ros2dds' key of a topic (no bridge namespace): the name without its leading '/'."""
        return self.name.strip("/")


def liveliness_node(domain_id: int, zid: str, node_id: int, namespace: str, node: str, enclave: str = "/") -> str:
    """The NN token of a node: @ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<namespace>/<node>.

    Entity::Entity in liveliness_utils.cpp joins the parts with '/'; rmw_node_data.cpp passes the node id as both
    the node id and the entity id; enclave and namespace are mangled ("/" -> "%").
    """
    return "/".join([ADMIN_SPACE, str(domain_id), zid, str(node_id), str(node_id), "NN", mangle(enclave),
                     mangle(node_namespace(namespace)), mangle(node)])


def liveliness_publisher(domain_id: int, zid: str, node_id: int, entity_id: int, namespace: str, node: str,
                         topic: Topic, qos: str = QOS, enclave: str = "/") -> str:
    """The MP token of a publisher: the node's parts, then <mangled topic>/<type>/<hash>/<qos>."""
    return "/".join([ADMIN_SPACE, str(domain_id), zid, str(node_id), str(entity_id), "MP", mangle(enclave),
                     mangle(node_namespace(namespace)), mangle(node), mangle(topic.name),
                     mangle(topic.type.dds_name), mangle(topic.type.hash), qos])


def entity_gid(liveliness_key: str) -> bytes:
    """An entity's 16-byte GID: XXH3-128 of its liveliness key, low 64 bits then high, little-endian.

    liveliness_utils.cpp, Entity::Entity: simplified_XXH3_128bits(keyexpr) -> memcpy(low64), memcpy(high64).
    """
    return xxhash.xxh3_128_intdigest(liveliness_key.encode()).to_bytes(16, "little")


@dataclass(frozen=True)
class Attachment:
    """rmw_zenoh's attachment on every sample (attachment_helpers.cpp, AttachmentData::serialize_to_zbytes).

    zenoh-ext serialization of (int64 sequence number, int64 source timestamp ns, uint8[16] GID): 8 + 8 bytes
    little-endian, a LEB128 length (16) and the GID: 33 bytes. Subscribers drop samples without it.
    """

    sequence_number: int
    source_timestamp_ns: int
    gid: bytes

    SIZE = 33

    def to_bytes(self) -> bytes:
        return z_serialize((Int64(self.sequence_number), Int64(self.source_timestamp_ns), bytes(self.gid))).to_bytes()

    @classmethod
    def from_bytes(cls, data: bytes) -> "Attachment":
        """Parse one; raises ValueError if it is not rmw_zenoh's layout."""
        if len(data) != cls.SIZE or data[16] != 16:
            raise ValueError(f"not an rmw_zenoh attachment ({len(data)} bytes, expected {cls.SIZE} with a 16-byte GID)")
        seq, stamp, gid = z_deserialize(tuple[Int64, Int64, bytes], zenoh.ZBytes(data))
        return cls(int(seq), int(stamp), bytes(gid))


def joint_states_keyexpr(domain_id: int, namespace: str, robot_id: str, mode: str) -> str:
    """Where measured robot state arrives: /<namespace>/<robot_id>/joint_states as rmw_zenoh or the bridge keys it.

    The hash chunk is a wildcard: a Humble publisher writes "TypeHashNotSupported" there, Jazzy and later RIHS01.
    """
    any_hash = dataclasses.replace(ROS_TYPES["joint_commands"], hash="*")  # sensor_msgs/JointState
    topic = Topic(topic_name(namespace, robot_id, "joint_states"), any_hash)
    return topic.rmw_key(domain_id) if mode == "rmw_zenoh" else topic.bridge_key()

