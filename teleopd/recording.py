"""Record teleop traffic into MCAP, replay it with its original timing, and summarize a file.

File layout: one MCAP channel per key expression (topic = the key), message encoding "msgpack",
the message's JSON Schema from schemas/ stored with schema encoding "jsonschema"; log_time is the
receive time (wall clock, ns), publish_time the message's own `stamp_ns` when it has one, and the
MCAP sequence the message's `seq` (mod 2^32). Chunks are zstd-compressed (lz4 or none as options)
and flushed at least every `flush_every_s`, so a killed recorder leaves a file readable up to its
last flushed chunk (`iter_messages` recovers it; `teleopd info` says "truncated").
`teleopd record` also writes Foxglove channels (teleopd.foxglove.record: depth, skeleton, arm, JSON states)
with metadata "derived"; `teleopd replay` leaves those alone.
"""

from __future__ import annotations

import argparse
import json
import logging
import queue
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, Iterator

import msgpack
import zenoh
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from . import __version__, messages

log = logging.getLogger("teleopd.recording")

MESSAGE_ENCODING = "msgpack"
SCHEMA_ENCODING = "jsonschema"
SCHEMA_DIRS = (Path(__file__).resolve().parent / "schemas", Path(__file__).resolve().parents[1] / "schemas")
COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
_UINT64 = 2**64 - 1


def schema_text(name: str) -> tuple[bytes, bool]:
    """JSON Schema bytes of message type `name` (e.g. "teleop.DepthFrame") and whether the file exists.

    A type without a schema file gets the empty-object schema `{}` (valid for anything).
    """
    short = name.removeprefix("teleop.")
    for folder in SCHEMA_DIRS:
        for candidate in (f"{short}.schema.json", f"{name}.schema.json"):
            path = folder / candidate
            if path.is_file():
                return path.read_bytes(), True
    return b"{}", False


def schema_of(encoding: str, payload: bytes) -> tuple[str, dict | None]:
    """The teleop message type of a sample (from its Zenoh encoding, else its "schema" field) and its raw map."""
    try:
        raw = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception:  # not msgpack: recorded as-is, without a schema
        raw = None
    if not isinstance(raw, dict):
        raw = None
    if ";" in encoding and encoding.startswith("application/msgpack;teleop."):
        return encoding.split(";", 1)[1].rsplit("/", 1)[0], raw
    if raw is not None and isinstance(raw.get("schema"), str) and raw["schema"].startswith("teleop."):
        return raw["schema"], raw
    return "", raw


def _stamp(raw: dict | None, default: int) -> int:
    stamp = raw.get("stamp_ns") if raw else None
    return stamp if type(stamp) is int and 0 <= stamp <= _UINT64 else default


class Recorder:
    """Writes samples to an MCAP stream; `offer` is thread-safe and never blocks the caller (Zenoh's thread)."""

    def __init__(self, output: BinaryIO, compression: str = "zstd", chunk_size: int = 256 * 1024,
                 flush_every_s: float = 0.5, metadata: dict[str, str] | None = None, derive: Any = None):
        self._out = output
        self._writer = Writer(output, chunk_size=chunk_size, compression=COMPRESSIONS[compression])
        self._writer.start(profile="", library=f"teleopd {__version__}")
        if metadata:
            self._writer.add_metadata("teleopd", metadata)
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self.missing_schemas: set[str] = set()
        self.flush_every_s = flush_every_s
        self._last_flush = time.monotonic()
        self.messages = 0
        self.bytes = 0
        # derive(key, schema, payload, recv_ns) -> [(topic, (schema name, schema encoding, schema data, message
        # encoding, data))]: extra channels written beside each sample (teleopd.foxglove.record), marked "derived".
        self._derive = derive
        self._derived: dict[tuple[str, str], int] = {}

    def offer(self, key: str, payload: bytes, encoding: str = "", recv_ns: int | None = None) -> None:
        """Queue one sample (any thread)."""
        self._queue.put((key, payload, encoding, time.time_ns() if recv_ns is None else recv_ns))

    def on_sample(self, sample: zenoh.Sample) -> None:
        """A Zenoh subscriber callback."""
        self.offer(str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding), time.time_ns())

    def write_pending(self, timeout_s: float = 0.1) -> int:
        """Write what is queued (waiting up to `timeout_s` for the first item); flush chunks on time."""
        written = 0
        try:
            item = self._queue.get(timeout=timeout_s) if timeout_s > 0 else self._queue.get_nowait()
            while True:
                self._write(*item)
                written += 1
                item = self._queue.get_nowait()
        except queue.Empty:
            pass
        if time.monotonic() - self._last_flush >= self.flush_every_s:
            self.flush()
        return written

    def flush(self) -> None:
        """Close the open chunk and push everything to the OS (survives the process being killed)."""
        self._writer.flush()
        self._last_flush = time.monotonic()

    def _channel(self, key: str, schema: str, encoding: str) -> int:
        channel = self._channels.get((key, schema))
        if channel is None:
            schema_id = 0  # 0 = no schema (not a teleop message)
            if schema:
                schema_id = self._schemas.get(schema, 0)
                if not schema_id:
                    data, found = schema_text(schema)
                    if not found:
                        self.missing_schemas.add(schema)
                        log.warning("no JSON Schema file for %s; storing the empty-object schema", schema)
                    schema_id = self._writer.register_schema(schema, SCHEMA_ENCODING, data)
                    self._schemas[schema] = schema_id
            channel = self._writer.register_channel(
                key, MESSAGE_ENCODING if schema else (encoding or "application/octet-stream"), schema_id,
                metadata={"zenoh_encoding": encoding})
            self._channels[(key, schema)] = channel
        return channel

    def _write(self, key: str, payload: bytes, encoding: str, recv_ns: int) -> None:
        schema, raw = schema_of(encoding, payload)
        seq = raw.get("seq") if raw else None
        self._writer.add_message(self._channel(key, schema, encoding), log_time=recv_ns, data=payload,
                                 publish_time=_stamp(raw, recv_ns),
                                 sequence=seq & 0xFFFFFFFF if type(seq) is int and seq >= 0 else 0)
        self.messages += 1
        self.bytes += len(payload)
        if self._derive is not None:
            for topic, (name, schema_encoding, schema_data, message_encoding, data) in self._derive(
                    key, schema, payload, recv_ns):
                channel = self._derived.get((topic, name))
                if channel is None:
                    schema_id = self._schemas.get(name) or self._writer.register_schema(name, schema_encoding,
                                                                                        schema_data)
                    self._schemas[name] = schema_id
                    channel = self._writer.register_channel(topic, message_encoding, schema_id,
                                                            metadata={"derived": "foxglove", "from": key})
                    self._derived[(topic, name)] = channel
                self._writer.add_message(channel, log_time=recv_ns, publish_time=recv_ns, data=data)

    def close(self) -> None:
        """Write everything still queued, then the summary section."""
        self.write_pending(timeout_s=0)
        self._writer.finish()


@dataclass
class Recorded:
    """One message read back from a file."""

    topic: str
    schema: str  # "" when the channel has no schema
    log_time: int
    publish_time: int
    sequence: int
    data: bytes
    zenoh_encoding: str = ""
    derived: bool = False  # a channel the recorder derived (Foxglove), not a recorded sample


@dataclass
class Scan:
    """What a sequential read of a file found (filled as `iter_messages` goes)."""

    complete: bool = False  # the footer was reached
    error: str = ""  # why reading stopped early, if it did
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    chunks: int = 0
    compression: set[str] = field(default_factory=set)


def iter_messages(path: str | Path, scan: Scan | None = None) -> Iterator[Recorded]:
    """Messages in file order; a truncated file (killed recorder) yields everything before the damage."""
    scan = scan if scan is not None else Scan()
    with open(path, "rb") as f:
        raw_reader = StreamReader(f, emit_chunks=True, validate_crcs=True)
        try:
            for record in raw_reader.records:
                if isinstance(record, Chunk):
                    scan.chunks += 1
                    scan.compression.add(record.compression or "none")
                    inner = breakup_chunk(record, validate_crc=True)
                else:
                    inner = [record]
                for r in inner:
                    if isinstance(r, Schema):
                        scan.schemas[r.id] = r
                    elif isinstance(r, Channel):
                        scan.channels[r.id] = r
                    elif isinstance(r, Message):
                        channel = scan.channels[r.channel_id]
                        schema = scan.schemas.get(channel.schema_id)
                        yield Recorded(channel.topic, schema.name if schema else "", r.log_time, r.publish_time,
                                       r.sequence, r.data, channel.metadata.get("zenoh_encoding", ""),
                                       "derived" in channel.metadata)
                    elif isinstance(r, Footer):
                        scan.complete = True
        except (McapError, EOFError, ValueError, KeyError, OSError) as e:
            # A record cut short by a kill: everything before it has been yielded.
            scan.error = f"{type(e).__name__}: {e}"


def channels_of(path: str | Path) -> dict[str, tuple[str, str]]:
    """topic -> (schema name, recorded Zenoh encoding): from the summary, or by a scan of a truncated file."""
    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except (McapError, EOFError, ValueError, OSError):
        summary = None
    if summary is not None:
        return {c.topic: (summary.schemas[c.schema_id].name if c.schema_id else "",
                          c.metadata.get("zenoh_encoding", "")) for c in summary.channels.values()
                if "derived" not in c.metadata}
    out: dict[str, tuple[str, str]] = {}
    for m in iter_messages(path):  # streamed, never all held in memory
        if not m.derived:
            out.setdefault(m.topic, (m.schema, m.zenoh_encoding))
    return out


def summarize(path: str | Path) -> dict[str, Any]:
    """Channels, message counts, duration and integrity of a file (reads it through)."""
    scan = Scan()
    per_topic: dict[tuple[str, str], dict[str, Any]] = {}
    first = last = None
    total = 0
    for m in iter_messages(path, scan):
        entry = per_topic.setdefault((m.topic, m.schema), {"topic": m.topic, "schema": m.schema, "messages": 0,
                                                           "bytes": 0, "first": m.log_time, "last": m.log_time})
        entry["messages"] += 1
        entry["bytes"] += len(m.data)
        entry["last"] = m.log_time
        first = m.log_time if first is None else min(first, m.log_time)
        last = m.log_time if last is None else max(last, m.log_time)
        total += 1
    channels = []
    for entry in per_topic.values():
        span = (entry.pop("last") - entry.pop("first")) / 1e9
        entry["rate_hz"] = round((entry["messages"] - 1) / span, 2) if span > 0 else None
        channels.append(entry)
    return {
        "path": str(path), "file_bytes": Path(path).stat().st_size, "complete": scan.complete, "error": scan.error,
        "messages": total, "start_ns": first, "end_ns": last,
        "duration_s": (last - first) / 1e9 if total else 0.0,
        "chunks": scan.chunks, "compression": sorted(scan.compression),
        "schemas": {s.name: {"encoding": s.encoding, "bytes": len(s.data)} for s in scan.schemas.values()},
        "channels": sorted(channels, key=lambda c: c["topic"]),
    }


# --- command-line tools ---


def _session(args: argparse.Namespace) -> zenoh.Session:
    from .bus import apply_zenoh_args, open_session
    from .config import ZenohConfig

    return open_session(apply_zenoh_args(ZenohConfig(), args))


class _Stop:
    """SIGINT/SIGTERM set a flag the main loop checks (clean stop, file finished)."""

    def __init__(self) -> None:
        self.event = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: self.event.set())


def _progress(rec: Recorder, t0: float, final: bool = False) -> None:
    line = f"recorded {rec.messages} messages, {rec.bytes / 1e6:.1f} MB, {time.monotonic() - t0:.1f} s"
    tty = sys.stderr.isatty()
    print(("\r" if tty else "") + line + ("\n" if final or not tty else ""), end="", file=sys.stderr, flush=True)


def cmd_record(args: argparse.Namespace) -> int:
    keyexprs = args.keyexpr or ["teleop/**"]
    try:
        open(args.out, "ab").close()  # fail before joining the network if the file cannot be written
    except OSError as e:
        print(f"teleopd record: {e}", file=sys.stderr)
        return 1
    stop = _Stop()
    session = _session(args)
    t0 = time.monotonic()
    try:
        with open(args.out, "wb") as f:
            rec = Recorder(f, compression=args.compression, chunk_size=args.chunk_kb * 1024,
                           flush_every_s=args.flush_s,
                           metadata={"keyexprs": json.dumps(keyexprs), "started_ns": str(time.time_ns())},
                           derive=None if args.no_foxglove else _foxglove_derivation(session, args))
            subs = [session.declare_subscriber(k, rec.on_sample) for k in keyexprs]
            print(f"recording {', '.join(keyexprs)} into {args.out} (Ctrl-C to stop)", file=sys.stderr)
            last_progress = t0
            while not stop.event.is_set() and not (args.seconds and time.monotonic() - t0 >= args.seconds):
                rec.write_pending(timeout_s=0.1)
                if time.monotonic() - last_progress >= args.progress_s:
                    _progress(rec, t0)
                    last_progress = time.monotonic()
            for sub in subs:
                sub.undeclare()
            rec.close()
            _progress(rec, t0, final=True)
            if rec.missing_schemas:
                print(f"note: no schema file for {', '.join(sorted(rec.missing_schemas))} (stored {{}})",
                      file=sys.stderr)
    finally:
        session.close()
    return 0


def _foxglove_derivation(session: zenoh.Session, args: argparse.Namespace):
    try:
        from .foxglove.record import FoxgloveDerivation
    except ImportError:  # the foxglove extra is not installed: the teleop channels only
        log.warning("foxglove-sdk is not installed: recording without the Foxglove channels")
        return None
    return FoxgloveDerivation(session, args.prefix or "teleop")


def cmd_replay(args: argparse.Namespace) -> int:
    if args.rate < 0:
        print("teleopd replay: --rate must be >= 0", file=sys.stderr)
        return 2
    stop = _Stop()
    selected = [zenoh.KeyExpr(k) for k in args.keyexpr] if args.keyexpr else None

    def wanted(topic: str) -> bool:
        return selected is None or any(k.intersects(zenoh.KeyExpr(topic)) for k in selected)

    encodings = {topic: (messages.encoding(schema) if schema else (zenoh_encoding or "application/octet-stream"))
                 for topic, (schema, zenoh_encoding) in channels_of(args.file).items() if wanted(topic)}
    if not encodings:
        print(f"teleopd replay: nothing to replay in {args.file}", file=sys.stderr)
        return 1
    session = _session(args)
    publishers: dict[str, zenoh.Publisher] = {}
    lockstep = None
    try:
        for topic, enc in encodings.items():
            # Replay never drops: reliable and blocking, so a replay is the same stream every time.
            publishers[topic] = session.declare_publisher(
                topic, encoding=zenoh.Encoding(enc), reliability=zenoh.Reliability.RELIABLE,
                congestion_control=zenoh.CongestionControl.BLOCK)
        lockstep = Lockstep(session, args.lockstep) if args.lockstep else None
        _wait_matching(publishers, args.wait, stop.event)
        sent = 0
        while not stop.event.is_set():
            t_start, first, pending = time.monotonic(), None, None
            for m in iter_messages(args.file):
                if stop.event.is_set():
                    break
                if m.topic not in publishers:
                    continue
                first = m.log_time if first is None else first
                if lockstep and m.schema == "teleop.SkeletonFrame":
                    # The next frame goes out only once the previous one was answered (it was not overwritten).
                    t_wait = time.monotonic()
                    if pending is not None and not lockstep.wait(pending, args.lockstep_timeout, stop.event):
                        log.warning("no answer to seq %d on %s within %.1f s; going on", pending, args.lockstep,
                                    args.lockstep_timeout)
                    t_start += time.monotonic() - t_wait  # keep the recorded spacing after a wait
                    pending = _seq(m.data)
                if args.rate > 0:
                    delay = t_start + (m.log_time - first) / 1e9 / args.rate - time.monotonic()
                    if delay > 0 and stop.event.wait(delay):
                        break
                publishers[m.topic].put(m.data)
                sent += 1
            if lockstep and pending is not None and not stop.event.is_set():
                lockstep.wait(pending, args.lockstep_timeout, stop.event)
                lockstep.reset()
            if not args.loop:
                break
        print(f"replayed {sent} messages on {len(publishers)} keys", file=sys.stderr)
    finally:
        if lockstep is not None:
            lockstep.close()
        for pub in publishers.values():
            pub.undeclare()
        session.close()
    return 0


def _seq(payload: bytes) -> int | None:
    try:
        raw = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception:
        return None
    if not isinstance(raw, dict):
        return None
    source = raw.get("source")
    seq = source.get("seq") if isinstance(source, dict) else raw.get("seq")
    return seq if type(seq) is int else None


class Lockstep:
    """The newest sensor seq answered on a key (an output's `source.seq`, else its `seq`)."""

    def __init__(self, session: zenoh.Session, keyexpr: str):
        self._cond = threading.Condition()
        self.answered = -1
        self._sub = session.declare_subscriber(keyexpr, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        seq = _seq(sample.payload.to_bytes())
        if seq is not None:
            with self._cond:
                self.answered = max(self.answered, seq)
                self._cond.notify_all()

    def wait(self, seq: int, timeout_s: float, stop: threading.Event) -> bool:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self.answered < seq and not stop.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.1))
        return True

    def reset(self) -> None:
        with self._cond:
            self.answered = -1

    def close(self) -> None:
        self._sub.undeclare()


def _wait_matching(publishers: dict[str, zenoh.Publisher], timeout_s: float, stop: threading.Event) -> None:
    """Until every key has a subscriber (or timeout): the first frames must not go to nobody."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not stop.is_set():
        if all(p.matching_status.matching for p in publishers.values()):
            return
        time.sleep(0.02)


def cmd_info(args: argparse.Namespace) -> int:
    try:
        info = summarize(args.file)
    except (OSError, McapError) as e:
        print(f"teleopd info: {args.file}: {e}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    state = "complete" if info["complete"] else f"truncated ({info['error'] or 'no footer'}); recovered what precedes it"
    print(f"file:      {info['path']} ({info['file_bytes'] / 1e6:.2f} MB, {state})")
    if info["messages"]:
        start = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(info["start_ns"] / 1e9))
        print(f"duration:  {info['duration_s']:.3f} s from {start} UTC")
    print(f"messages:  {info['messages']} in {info['chunks']} chunks ({', '.join(info['compression']) or '-'})")
    print(f"channels:  {len(info['channels'])}")
    width = max([len(c["topic"]) for c in info["channels"]] + [5])
    print(f"  {'topic':<{width}}  {'schema':<22} {'messages':>8} {'MB':>8} {'Hz':>7}")
    for c in info["channels"]:
        hz = f"{c['rate_hz']:.1f}" if c["rate_hz"] else "-"
        print(f"  {c['topic']:<{width}}  {c['schema'] or '-':<22} {c['messages']:>8} {c['bytes'] / 1e6:>8.2f} {hz:>7}")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The `record`, `replay` and `info` subcommands."""
    from .bus import add_zenoh_args

    rec = sub.add_parser("record", help="record teleop messages into an MCAP file")
    rec.add_argument("out", metavar="OUT.mcap")
    rec.add_argument("keyexpr", nargs="*", metavar="KEYEXPR", help="key expressions (default: teleop/**)")
    rec.add_argument("--compression", choices=sorted(COMPRESSIONS), default="zstd")
    rec.add_argument("--chunk-kb", type=int, default=256, help="chunk size before compression (default 256)")
    rec.add_argument("--flush-s", type=float, default=0.5, help="flush the open chunk at least this often")
    rec.add_argument("--seconds", type=float, default=0, help="stop after this long (default: until stopped)")
    rec.add_argument("--progress-s", type=float, default=1.0, help="progress line period on stderr")
    rec.add_argument("--no-foxglove", action="store_true",
                     help="only the teleop channels (no Foxglove depth/skeleton/arm channels beside them)")
    add_zenoh_args(rec)
    rec.set_defaults(func=cmd_record)

    rep = sub.add_parser("replay", help="republish an MCAP recording with its original timing")
    rep.add_argument("file", metavar="IN.mcap")
    rep.add_argument("keyexpr", nargs="*", metavar="KEYEXPR", help="replay only keys matching these")
    rep.add_argument("--rate", type=float, default=1.0, help="speed factor (2 = twice as fast, 0 = no waits)")
    rep.add_argument("--loop", action="store_true", help="start over at the end, until stopped")
    rep.add_argument("--lockstep", metavar="KEYEXPR",
                     help="send each skeleton only after the previous one was answered on KEYEXPR (e.g. "
                          "teleop/robot/arm0/gripper, a frame's last output): a frame-exact replay")
    rep.add_argument("--lockstep-timeout", type=float, default=5.0, help="seconds to wait for an answer")
    rep.add_argument("--wait", type=float, default=3.0,
                     help="wait up to this many seconds for every key to have a subscriber first")
    add_zenoh_args(rep)
    rep.set_defaults(func=cmd_replay)

    info = sub.add_parser("info", help="channels, message counts and duration of an MCAP file")
    info.add_argument("file", metavar="IN.mcap")
    info.add_argument("--json", action="store_true", help="machine-readable output")
    info.set_defaults(func=cmd_info)
