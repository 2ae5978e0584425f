"""The bus over the Foxglove WebSocket protocol: Zenoh subscribers -> Converter -> foxglove-sdk channels."""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter

import foxglove
import zenoh

from .. import keys, messages
from .convert import Converter, FoxgloveOut, serialized

__all__ = ["BusView", "INPUTS"]

log = logging.getLogger("teleopd.foxglove")

# Key (under the prefix, any sensor/robot/daemon) -> its teleop message type. Crops are left out: subscribing
# would make the daemon publish them (hand.publish_crop = "auto").
INPUTS = {
    "sensor/*/depth": "teleop.DepthFrame",
    "sensor/*/skeleton": "teleop.SkeletonFrame",
    "sensor/*/hand": "teleop.HandState",
    "sensor/*/gesture": "teleop.GestureEvent",
    "robot/*/joints": "teleop.JointCommand",
    "robot/*/gripper": "teleop.GripperCommand",
    "robot/*/state": "teleop.RobotState",
    "daemon/*/status": "teleop.Status",
}
STATIC_PERIOD_S = 2.0  # camera placement and robot models again, for viewers that join late


class BusView:
    """Zenoh side of `teleopd foxglove`: logs every converted message on a foxglove-sdk channel of its own."""

    def __init__(self, session: zenoh.Session, prefix: str, converter: Converter,
                 context: foxglove.Context | None = None):
        self.session = session
        self.prefix = prefix
        self.converter = converter
        self.context = context
        self.received: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self._channels: dict[tuple[str, str], foxglove.Channel] = {}
        self._lock = threading.Lock()
        self._entities: list = []
        self._urdf_wanted = threading.Event()
        self._robots: set[str] = set()  # robot ids seen on the bus (their URDF is queried by id)
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._background, name="foxglove-static", daemon=True)

    def start(self) -> None:
        for suffix, schema in INPUTS.items():
            self._entities.append(self.session.declare_subscriber(f"{self.prefix}/{suffix}", self._handler(schema)))
        self._entities.append(self.session.liveliness().declare_subscriber(
            f"{self.prefix}/daemon/*", lambda s: self._on_daemon(), history=True))
        self._thread.start()

    def _on_daemon(self) -> None:
        """A daemon came or went: it may serve other arms now."""
        self.converter.forget_models()
        self._urdf_wanted.set()

    def close(self) -> None:
        self._closing.set()
        for entity in reversed(self._entities):
            entity.undeclare()
        self._thread.join(timeout=5)

    def _handler(self, schema: str):
        def on_sample(sample: zenoh.Sample) -> None:
            recv_ns = time.time_ns()
            if schema == "teleop.DepthFrame" and not self._wanted(f"/{str(sample.key_expr).split('/')[-2]}/depth"):
                return  # nobody watches this depth stream: skip decoding 600 kB
            try:
                msg = messages.decode(sample.payload.to_bytes(), expect=schema)
                out = self.converter.convert(schema, msg, recv_ns)
            except (messages.MessageError, ValueError, KeyError, TypeError) as e:
                self.rejected[getattr(e, "kind", type(e).__name__)] += 1
                return
            self.received[schema] += 1
            for robot_id in _robot_ids(schema, msg):
                if robot_id not in self._robots:
                    self._robots.add(robot_id)
                    self._urdf_wanted.set()
            for topic, payload in out:
                self.log(topic, payload, recv_ns)

        return on_sample

    def _wanted(self, topic: str) -> bool:
        """False only for a channel that exists and has no subscriber (a new one must be advertised first)."""
        with self._lock:
            channels = [c for (t, _), c in self._channels.items() if t == topic]
        return not channels or any(c.has_sinks() for c in channels)

    def log(self, topic: str, payload: FoxgloveOut, log_time_ns: int) -> None:
        """Log one converted message, declaring its channel on first use."""
        name, schema_encoding, schema_data, message_encoding, data = serialized(payload)
        with self._lock:
            channel = self._channels.get((topic, name))
            if channel is None:
                channel = foxglove.Channel(topic, message_encoding=message_encoding, context=self.context,
                                           schema=foxglove.Schema(name=name, encoding=schema_encoding,
                                                                  data=schema_data))
                self._channels[(topic, name)] = channel
        channel.log(data, log_time=log_time_ns)

    def _background(self) -> None:
        """Fetch URDFs when a daemon appears (and until one answers); re-send the static scene periodically."""
        next_static = 0.0
        while not self._closing.wait(0.2):
            if self._urdf_wanted.is_set():
                if self._fetch_urdfs():
                    self._urdf_wanted.clear()
            if time.monotonic() >= next_static:
                next_static = time.monotonic() + STATIC_PERIOD_S
                for topic, payload in self.converter.static(time.time_ns()):
                    self.log(topic, payload, time.time_ns())

    def _fetch_urdfs(self) -> bool:
        """Query the URDF of every robot seen without a model; True when none is missing any more."""
        missing = sorted(self._robots - self.converter.robot_ids())
        for robot_id in missing:
            key = keys.urdf(self.prefix, robot_id)
            try:
                replies = [r.ok for r in self.session.get(key, timeout=2.0) if r.ok is not None]
            except zenoh.ZError as e:  # the session is closing
                log.debug("URDF query on %s failed: %s", key, e)
                return False
            if not replies:
                continue
            try:
                out = self.converter.set_urdf(robot_id, replies[0].payload.to_bytes().decode("utf-8"), time.time_ns())
            except (ValueError, UnicodeDecodeError) as e:
                log.warning("URDF on %s unusable: %s", key, e)
                continue
            for topic, payload in out:
                self.log(topic, payload, time.time_ns())
        return not (self._robots - self.converter.robot_ids())


def _robot_ids(schema: str, msg: dict) -> list[str]:
    """The robots a message names: its own robot_id, or every binding's in a Status."""
    if schema == "teleop.Status":
        return [b["robot_id"] for b in msg.get("bindings", []) if isinstance(b, dict) and "robot_id" in b]
    return [msg["robot_id"]] if "robot_id" in msg else []
