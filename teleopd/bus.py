"""Zenoh at the edge: sessions from config, decoded latest-value inputs, and message publishers."""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import logging
import threading
import time
from collections import Counter
from typing import Any, Callable, Iterable

import zenoh

from . import messages
from .config import ZenohConfig

log = logging.getLogger("teleopd.bus")


def add_zenoh_args(parser: argparse.ArgumentParser) -> None:
    """The connection options of Zenoh's own tools."""
    parser.add_argument("-m", "--mode", choices=["peer", "client", "router"], help="Zenoh session mode")
    parser.add_argument(
        "-l", "--listen", action="append", metavar="ENDPOINT", help="endpoint to listen on (repeatable)"
    )
    parser.add_argument(
        "-e", "--connect", action="append", metavar="ENDPOINT", help="endpoint to connect to (repeatable)"
    )
    parser.add_argument("--zenoh-config", metavar="FILE", help="native Zenoh JSON5 config (TLS, auth, ACL)")
    parser.add_argument("--multicast-scouting", action="store_true", default=None, help="enable multicast scouting")
    parser.add_argument("--prefix", help="key prefix (default: teleop)")
    parser.add_argument("--shared-memory", action=argparse.BooleanOptionalAction, default=None,
                        help="Zenoh shared memory for large payloads to processes on this host (default: on)")


def apply_zenoh_args(cfg: ZenohConfig, args: argparse.Namespace) -> ZenohConfig:
    """Command-line options override the config file's [zenoh] table."""
    changes: dict[str, Any] = {}
    for name, attr in (("mode", "mode"), ("listen", "listen"), ("connect", "connect"),
                       ("config_file", "zenoh_config"), ("multicast_scouting", "multicast_scouting"),
                       ("prefix", "prefix"), ("shared_memory", "shared_memory")):
        value = getattr(args, attr, None)
        if value is not None:
            changes[name] = value
    return dataclasses.replace(cfg, **changes)


def zenoh_config(cfg: ZenohConfig, shm_pool: bool = True) -> zenoh.Config:
    """Native Zenoh config: the optional file first, then our keys on top.

    shm_pool False: shared-memory payloads are still received, but this session keeps no pool of its own to
    send large ones through (Zenoh's transport optimization maps a 16 MiB pool at the first put over 3 KB).
    """
    conf = zenoh.Config.from_file(cfg.config_file) if cfg.config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(cfg.mode))
    if cfg.listen:
        conf.insert_json5("listen/endpoints", json.dumps(cfg.listen))
    if cfg.connect:
        conf.insert_json5("connect/endpoints", json.dumps(cfg.connect))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(cfg.multicast_scouting))
    conf.insert_json5("transport/shared_memory/enabled", json.dumps(cfg.shared_memory))
    if not shm_pool:
        conf.insert_json5("transport/shared_memory/transport_optimization/enabled", "false")
    return conf


def open_session(cfg: ZenohConfig, shm_pool: bool = True) -> zenoh.Session:
    """Open a session (shm_pool: see zenoh_config); the caller must close it (unclosed callback subscribers
    hang exit)."""
    return zenoh.open(zenoh_config(cfg, shm_pool))


class DecodeCounters:
    """Thread-safe count of rejected payloads by kind, with a rate-limited log line."""

    def __init__(self, log_every_s: float = 5.0, what: str = "rejected message"):
        self._what = what
        self._lock = threading.Lock()
        self.by_kind: Counter[str] = Counter()
        self._last_log = 0.0
        self._log_every_s = log_every_s
        self._suppressed = 0

    def count(self, key: str, error: messages.MessageError) -> None:
        with self._lock:
            self.by_kind[error.kind] += 1
            now = time.monotonic()
            if now - self._last_log < self._log_every_s:
                self._suppressed += 1
                return
            suppressed, self._suppressed, self._last_log = self._suppressed, 0, now
        more = f" ({suppressed} more since last report)" if suppressed else ""
        log.warning("%s on %s: %s [kind=%s]%s", self._what, key, error, error.kind, more)

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self.by_kind)


class LatestSlot:
    """Newest decoded message of one input; older unconsumed ones are overwritten and counted."""

    def __init__(self, loop: asyncio.AbstractEventLoop, notify: Callable[[], None] | None = None):
        self._loop = loop
        self._lock = threading.Lock()
        self._value: tuple[dict, int] | None = None
        self._event = asyncio.Event()
        self._notify = notify or self._event.set  # run on the loop when a value comes into an empty slot
        self.received = 0
        self.overwritten = 0

    def offer(self, msg: dict, recv_ns: int, wake: bool = True) -> None:
        """Called from Zenoh's thread; wake False: the caller takes the value itself right after."""
        with self._lock:
            self.received += 1
            pending = self._value is not None
            if pending:
                self.overwritten += 1  # the loop is woken already for the one it replaces
            self._value = (msg, recv_ns)
        if wake and not pending:
            self._loop.call_soon_threadsafe(self._notify)

    def take(self) -> tuple[dict, int] | None:
        """Consume the newest value, if any (loop thread, or the thread that offered it with wake False)."""
        with self._lock:
            value, self._value = self._value, None
            self._event.clear()
        return value

    async def wait(self) -> None:
        await self._event.wait()


def decode_checked(payload: bytes, key: str, schema: str, counters: DecodeCounters,
                   check: Callable[[dict], Iterable[messages.MessageError]] | None = None,
                   rejected: DecodeCounters | None = None) -> dict | None:
    """Decode and validate one payload received on `key`: the message, or None once it is counted as bad.

    `check` may refuse a decoded message by raising MessageError; it is then counted in `rejected` (by default
    `counters`) instead of returned. It returns the errors of the parts it took out of a message it lets
    through (implausible bodies), each counted the same way.
    """
    try:
        msg = messages.decode(payload, expect=schema)
    except messages.MessageError as e:
        counters.count(key, e)
        return None
    except Exception as e:  # a decoder bug: still counted (kind "invalid"), never escapes into the caller's thread
        counters.count(key, messages.MessageError("invalid", f"undecodable payload ({type(e).__name__}: {e})"))
        return None
    if check is not None:
        try:
            for e in check(msg):
                (rejected or counters).count(key, e)
        except messages.MessageError as e:
            (rejected or counters).count(key, e)
            return None
        except Exception as e:  # a checker bug: counted, never escapes into the caller's thread
            error = messages.MessageError("invalid", f"check failed ({type(e).__name__}: {e})")
            (rejected or counters).count(key, error)
            return None
    return msg


def subscribe_decoded(session: zenoh.Session, key: str, schema: str, counters: DecodeCounters,
                      deliver: Callable[[dict, int], None],
                      check: Callable[[dict], Iterable[messages.MessageError]] | None = None,
                      rejected: DecodeCounters | None = None) -> zenoh.Subscriber:
    """Subscribe to `key`; every payload is validated in Zenoh's thread (`decode_checked`), bad ones counted,
    good ones delivered with their monotonic arrival time."""

    def on_sample(sample: zenoh.Sample) -> None:
        recv_ns = time.monotonic_ns()
        msg = decode_checked(sample.payload.to_bytes(), str(sample.key_expr), schema, counters, check, rejected)
        if msg is not None:
            deliver(msg, recv_ns)

    return session.declare_subscriber(key, on_sample)


class Publisher:
    """Publishes one message type on one key with its encoding; commands go reliable, real-time priority, express."""

    def __init__(self, session: zenoh.Session, key: str, schema: str, command: bool = False):
        self.key = key
        self.schema = schema
        self._pub = session.declare_publisher(
            key,
            encoding=zenoh.Encoding(messages.encoding(schema)),
            priority=zenoh.Priority.REAL_TIME if command else zenoh.Priority.DATA,
            # Never BLOCK, commands included: one consumer that stops reading would fill its link's queue
            # and stall the event loop for Zenoh's 5 s wait_before_close, so every robot got nothing, not even
            # hold (found by tools/soak.py --stalled-subscriber). Commands are latest-value: under congestion
            # the next one, 33 ms later, supersedes a dropped one.
            congestion_control=zenoh.CongestionControl.DROP,
            reliability=zenoh.Reliability.RELIABLE,
            express=command,
        )

    def put(self, msg: dict) -> None:
        self._pub.put(messages.encode(msg))

    def has_subscribers(self) -> bool:
        """Whether anyone listens (used to publish debug images only on demand)."""
        return self._pub.matching_status.matching

    def undeclare(self) -> None:
        self._pub.undeclare()


def reply_msg(query: zenoh.Query, msg: dict, key: str | None = None) -> None:
    """Answer a query with one teleop message, on `key` (the queryable's concrete key) when given."""
    query.reply(key or query.key_expr, messages.encode(msg), encoding=zenoh.Encoding(messages.encoding(msg["schema"])))
