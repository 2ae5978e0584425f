"""Foxglove channels for `teleopd record`: each teleop sample also as well-known schemas, beside the original."""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter

import zenoh

from .. import keys, messages
from .convert import Converter, serialized

__all__ = ["DERIVED", "FoxgloveDerivation"]

log = logging.getLogger("teleopd.foxglove")

DERIVED = "foxglove"  # channel metadata "derived" of these channels: `teleopd replay` leaves them alone

Derived = tuple[str, tuple[str, str, bytes, str, bytes]]  # topic, serialized()


class FoxgloveDerivation:
    """`Recorder(derive=...)`: the Foxglove messages of one recorded sample; fetches each robot's URDF once."""

    def __init__(self, session: zenoh.Session | None, prefix: str = "teleop", converter: Converter | None = None):
        self.session = session
        self.prefix = prefix
        self.converter = converter or Converter()
        self.failed: Counter[str] = Counter()
        self._pending: list[Derived] = []
        self._lock = threading.Lock()
        self._asked: set[str] = set()

    def __call__(self, key: str, schema: str, payload: bytes, recv_ns: int) -> list[Derived]:
        """Called by the recorder's writer thread for every sample it writes."""
        with self._lock:
            out, self._pending = self._pending, []
        if not schema:
            return out
        try:
            msg = messages.decode(payload, expect=schema)
            converted = self.converter.convert(schema, msg, recv_ns)
            out += [(topic, serialized(p)) for topic, p in converted]
        except (messages.MessageError, ValueError, KeyError, TypeError) as e:
            self.failed[getattr(e, "kind", type(e).__name__)] += 1
            return out
        robot_id = msg.get("robot_id")
        if robot_id and robot_id not in self._asked and self.session is not None:
            self._asked.add(robot_id)
            threading.Thread(target=self._fetch_urdf, args=(robot_id,), name="urdf", daemon=True).start()
        return out

    def _fetch_urdf(self, robot_id: str) -> None:
        key = keys.urdf(self.prefix, robot_id)
        try:
            replies = [r.ok for r in self.session.get(key, timeout=3.0) if r.ok is not None]
            if not replies:
                log.warning("no URDF on %s: the recording has the arm's joint states but no model", key)
                return
            converted = self.converter.set_urdf(robot_id, replies[0].payload.to_bytes().decode("utf-8"),
                                                time.time_ns())
        except (zenoh.ZError, ValueError, UnicodeDecodeError) as e:
            log.warning("URDF on %s unusable: %s", key, e)
            return
        with self._lock:
            self._pending += [(topic, serialized(p)) for topic, p in converted]
