"""Shared harness of the end-to-end tools: a daemon subprocess, paced sensor streams, a timing consumer, /proc stats.

Every time in here is CLOCK_MONOTONIC (`time.monotonic_ns()`), which Linux shares across processes, so
the sensor's put and the consumer's receipt are on one clock even when they live in different processes.

    .venv/bin/python tools/harness.py echo --listen tcp/127.0.0.1:7450   # the bare-Zenoh floor process
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import msgpack
import numpy as np
import zenoh

from teleopd import loopback, messages
from teleopd.sim.stick import INTRINSICS, STANDING

ROOT = Path(__file__).resolve().parents[1]

FLOOR_PREFIX = "floor"  # the echo process reads floor/sensor/<id>/{depth,skeleton}, answers floor/robot/<robot>/joints
CLK_TCK = os.sysconf("SC_CLK_TCK")
PAGE = os.sysconf("SC_PAGE_SIZE")


# --- what the sensor streams: a standing user whose right hand traces a slow circle ---


def moving_joints(t: float, phase: float = 0.0, radius_m: float = 0.10, period_s: float = 4.0) -> dict:
    """STANDING with the right forearm moved so the hand circles in the image plane (about 1 cm per frame)."""
    a = 2 * np.pi * t / period_s + phase
    offset = np.array([radius_m * np.cos(a), radius_m * np.sin(a), 0.0])
    joints = {k: np.asarray(v, dtype=float) for k, v in STANDING.items()}
    for name, weight in (("elbow_right", 0.4), ("wrist_right", 0.9), ("hand_right", 1.0)):
        joints[name] = joints[name] + weight * offset
    return joints


def render_depth(joints: dict, width: int = 640, height: int = 480) -> np.ndarray:
    """A cheap stick-figure depth image: a 3 m wall and a disc at each joint, at its depth (mm)."""
    img = np.full((height, width), 3000, dtype=np.uint16)
    fx, fy, cx, cy = (INTRINSICS[k] for k in ("fx", "fy", "cx", "cy"))
    # Far joints first so nearer ones (the raised hand) paint over them.
    for name, (x, y, z) in sorted(joints.items(), key=lambda kv: -kv[1][2]):
        u, v = fx * x / z + cx, fy * y / z + cy
        r = int(fx * (0.06 if name.startswith("hand") else 0.09) / z)
        u0, u1, v0, v1 = max(int(u) - r, 0), min(int(u) + r + 1, width), max(int(v) - r, 0), min(int(v) + r + 1, height)
        if u0 >= u1 or v0 >= v1:
            continue
        yy, xx = np.ogrid[v0:v1, u0:u1]
        disc = (xx - u) ** 2 + (yy - v) ** 2 <= r * r
        img[v0:v1, u0:u1][disc] = int(z * 1000)
    return img


_SIM_CACHE: dict[tuple[str, int], list[tuple[bytes, dict, dict]]] = {}


def sim_cycle(scenario: str = "pick_and_place", frames: int = 150) -> list[tuple[bytes, dict, dict]]:
    """`frames` frames of a teleopd.sim scenario, rendered once per process: (depth bytes, bodies, intrinsics)."""
    key = (scenario, frames)
    if key not in _SIM_CACHE:
        from teleopd.sim.scenarios import play
        from teleopd.sim.sensor import Sensor as SimSensor

        sensor = SimSensor()
        out = []
        for _, (frame, _truth, _step) in zip(range(frames), play(scenario, 0, sensor)):
            bodies = {b["body_id"]: b["joints"] for b in frame.bodies}
            out.append((np.ascontiguousarray(frame.depth, dtype="<u2").tobytes(), bodies, sensor.intrinsics))
        _SIM_CACHE[key] = out
    return _SIM_CACHE[key]


@dataclass
class Stream:
    """One sensor: its id, key prefix and a pre-rendered cycle of frames.

    source "stick": a standing user (teleopd/sim/stick.py) whose right hand circles, drawn as discs on a wall;
    source "sim": a teleopd.sim scenario (ray-cast Kinect v1 depth with noise), played forth and back so
    the loop never jumps.
    """

    sensor_id: str
    prefix: str = "teleop"
    phase: float = 0.0
    cycle: int = 60
    fps: float = 30.0
    source: str = "stick"
    _depth: list[bytes] = field(default_factory=list)
    _sim: list = field(default_factory=list)

    def __post_init__(self) -> None:
        # Pre-render one cycle so the sensor loop spends its time on put, not on drawing.
        if self.source == "sim":
            self._sim = sim_cycle()
        else:
            self._depth = [render_depth(moving_joints(i / self.fps, self.phase)).tobytes() for i in range(self.cycle)]

    def payloads(self, seq: int, stamp_ns: int) -> tuple[bytes, bytes]:
        """(depth, skeleton) payloads of frame `seq`."""
        if self.source == "sim":
            n = len(self._sim)
            k = (seq + int(self.phase * 37)) % (2 * n - 2)
            data, bodies, intrinsics = self._sim[k if k < n else 2 * n - 2 - k]
        else:
            data, intrinsics = self._depth[seq % self.cycle], INTRINSICS
            bodies = {1: moving_joints(seq / self.fps, self.phase)}
        depth = {"schema": "teleop.DepthFrame", "v": 1, "sensor_id": self.sensor_id, "seq": seq,
                 "stamp_ns": stamp_ns, "width": 640, "height": 480, "encoding": "mono16",
                 "data": data, "intrinsics": intrinsics}
        skel = messages.skeleton_frame(self.sensor_id, seq, stamp_ns, bodies)
        return messages.encode(depth), messages.encode(skel)


class Sensor:
    """Puts depth then skeleton of each stream at its frame rate, phases staggered; records the put times."""

    def __init__(self, sess: zenoh.Session, streams: list[Stream], block: bool = True):
        self.streams = streams
        self.sent: dict[tuple[str, int], int] = {}  # (sensor_id, seq) -> monotonic ns just before the depth put
        self._pubs = {}
        for s in streams:
            for kind in ("depth", "skeleton"):
                self._pubs[(s.sensor_id, kind)] = sess.declare_publisher(
                    f"{s.prefix}/sensor/{s.sensor_id}/{kind}",
                    encoding=zenoh.Encoding(
                        messages.encoding(f"teleop.{'DepthFrame' if kind == 'depth' else 'SkeletonFrame'}")
                    ),
                    # BLOCK: a lost input frame is then the daemon's doing; DROP: what a sensor host would rather do
                    congestion_control=zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP,
                    reliability=zenoh.Reliability.RELIABLE,
                )
        self.late = 0  # frames put more than one period after their slot (the sensor itself could not keep up)
        self.garbage: list[bytes] = []  # bad payloads put on the skeleton key just before each frame
        self.garbage_per_frame = 0
        self._garbage_i = 0

    def run(self, seconds: float, first_seq: int = 1, stop: threading.Event | None = None) -> int:
        """Stream for `seconds`; returns the next unused seq. Stream i is offset by i/N of a period."""
        n = len(self.streams)
        period_ns = int(1e9 / self.streams[0].fps)
        frames = int(seconds * self.streams[0].fps)
        start = time.monotonic_ns() + 50_000_000
        for k in range(frames):
            for i, s in enumerate(self.streams):
                slot = start + k * period_ns + i * period_ns // n
                now = time.monotonic_ns()
                if slot > now:
                    time.sleep((slot - now) / 1e9)
                elif now - slot > period_ns:
                    self.late += 1
                seq = first_seq + k
                depth, skel = s.payloads(seq, time.time_ns())
                for _ in range(self.garbage_per_frame):
                    self._pubs[(s.sensor_id, "skeleton")].put(self.garbage[self._garbage_i % len(self.garbage)])
                    self._garbage_i += 1
                t0 = time.monotonic_ns()
                self.sent[(s.sensor_id, seq)] = t0
                self._pubs[(s.sensor_id, "depth")].put(depth)
                self._pubs[(s.sensor_id, "skeleton")].put(skel)
            if stop is not None and stop.is_set():
                return first_seq + k + 1
        return first_seq + frames

    def close(self) -> None:
        for p in self._pubs.values():
            p.undeclare()


def garbage_payloads(n: int = 64, seed: int = 0) -> list[bytes]:
    """Bad payloads of the kinds the fuzz tests use: random bytes, truncated frames, wrong types, NaN, bad v."""
    rng = np.random.default_rng(seed)
    good = messages.encode(messages.skeleton_frame("kinect0", 1, 1, {1: STANDING}))
    out = []
    for i in range(n):
        kind = i % 4
        if kind == 0:
            out.append(rng.bytes(int(rng.integers(1, 600))))
        elif kind == 1:
            out.append(good[: int(rng.integers(1, len(good)))])
        elif kind == 2:
            msg = messages.skeleton_frame("kinect0", 1, 1, {1: STANDING})
            msg["bodies"][0]["joints"]["hand_right"] = [float("nan"), 0.0, 1.0]
            out.append(messages.encode(msg))
        else:
            out.append(messages.encode({**messages.skeleton_frame("kinect0", 1, 1, {1: STANDING}), "v": 2}))
    return out


class Consumer:
    """A robot driver's view: every JointCommand, with its receipt time and its source frame."""

    def __init__(self, sess: zenoh.Session, key: str = "teleop/robot/*/joints", keep_commands: bool = False):
        self.first: dict[tuple[str, int], int] = {}  # (sensor_id, source seq) -> monotonic ns of the first command
        self.commands: list[dict] = []  # decoded JointCommands, when keep_commands
        self.count = 0
        self.states: dict[str, int] = {}
        self._keep = keep_commands
        self._lock = threading.Lock()
        self._sub = sess.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        t = time.monotonic_ns()
        msg = msgpack.unpackb(sample.payload.to_bytes())
        if msg.get("schema") == "teleop.SkeletonFrame":  # the echo floor answers with the skeleton itself
            source = (msg["sensor_id"], msg["seq"])
        else:
            source = (msg["source"]["sensor_id"], msg["source"]["seq"])
        with self._lock:
            self.count += 1
            self.first.setdefault(source, t)
            state = msg.get("state", "echo")
            self.states[state] = self.states.get(state, 0) + 1
            if self._keep:
                self.commands.append(msg)

    def close(self) -> None:
        self._sub.undeclare()


def latencies_ms(sent: dict[tuple[str, int], int], received: dict[tuple[str, int], int],
                 sensors: set[str] | None = None) -> tuple[np.ndarray, int]:
    """Put-to-first-command latency of every sent frame that got a command, and how many got none."""
    out, missing = [], 0
    for key, t0 in sent.items():
        if sensors is not None and key[0] not in sensors:
            continue
        t1 = received.get(key)
        if t1 is None:
            missing += 1
        else:
            out.append((t1 - t0) / 1e6)
    return np.asarray(out), missing


def summary(ms: np.ndarray) -> dict[str, float]:
    if ms.size == 0:
        return {"n": 0, "p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {"n": int(ms.size), "p50": float(np.median(ms)), "p99": float(np.percentile(ms, 99)),
            "max": float(ms.max())}


# --- the daemon under test ---


def stage_toml(disable: str = "") -> tuple[str, list[str]]:
    """Per-binding TOML turning off the stages named in `disable` (comma-separated: hand, gesture) and any
    whose shipped model cannot be loaded; with the notes saying which and why."""
    off, notes = set(filter(None, disable.split(","))), []
    for name in ("hand", "gesture"):
        if name in off:
            notes.append(f"{name} stage off (--disable)")
            continue
        try:
            if name == "hand":
                from teleopd.hand.classifier import HandClassifier
                HandClassifier.load(None)
            else:
                from teleopd.gesture import network
                network.load("")
        except Exception as e:  # not shipped yet
            off.add(name)
            notes.append(f"{name} stage off: its shipped model does not load ({type(e).__name__}: {e})")
    return "".join(f"[bindings.{name}]\nenabled = false\n" for name in sorted(off)), notes


def binding_toml(sensor_id: str, robot_id: str, extra: str = "") -> str:
    return f'[[bindings]]\nsensor_id = "{sensor_id}"\nrobot_id = "{robot_id}"\n{extra}\n'


class Daemon(loopback.DaemonProcess):
    """`teleopd run` as a subprocess on a free loopback port (or connecting to `endpoint`), one torch thread."""

    def __init__(self, config_text: str, workdir: Path | None = None, extra_args: list[str] | None = None,
                 endpoint: str | None = None):
        self._tmp = None if workdir else tempfile.TemporaryDirectory(prefix="teleopd-bench-")
        super().__init__(Path(workdir or self._tmp.name), config_text, extra_args, listen=endpoint is None,
                         cwd=ROOT, env={"OMP_NUM_THREADS": "1"})
        if endpoint is not None:
            self.endpoint = endpoint

    def wait_ready(self, sess: zenoh.Session, daemon_id: str = "teleopd0", timeout: float = 120.0) -> None:
        try:
            super().wait_ready(sess, daemon_id, timeout)
        except AssertionError as e:
            raise RuntimeError(str(e)) from None

    def status(self, sess: zenoh.Session, daemon_id: str = "teleopd0") -> dict:
        for reply in sess.get(f"teleop/daemon/{daemon_id}/status", timeout=5.0):
            if reply.ok is not None:
                return messages.decode(reply.ok.payload.to_bytes())
        raise RuntimeError("no Status reply")

    def stop(self) -> int:
        super().stop()
        return self.proc.returncode


def process_tree(pid: int) -> list[int]:
    """The process and its descendants (the daemon's recognition process among them)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        try:
            for task in Path(f"/proc/{p}/task").iterdir():
                todo += [int(c) for c in (task / "children").read_text().split()]
        except OSError:  # it ended meanwhile
            pass
    return out


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process and its descendants (all their threads; ended children included)."""
    total = 0
    for i, p in enumerate(process_tree(pid)):
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += int(fields[11]) + int(fields[12]) + (int(fields[13]) + int(fields[14]) if i == 0 else 0)
    return total / CLK_TCK


def own_cpu_seconds(pid: int) -> float:
    """User + system CPU time of the process alone (all its threads, none of its children)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def rss_mb(pid: int) -> float:
    """Resident set size in MiB of a process and its descendants, summed."""
    total = 0
    for p in process_tree(pid):
        try:
            total += int(Path(f"/proc/{p}/statm").read_text().split()[1])
        except OSError:
            pass
    return total * PAGE / 2**20


def tree_rss_mb(pid: int) -> float:
    """Resident memory in MiB of a process and its descendants with each mapped file counted once.

    Summed RSS counts a library that the daemon and its recognition child both map (numpy, libpython,
    libstdc++...) twice; PSS depends on unrelated processes mapping the same files. This takes each file's
    largest resident size in the tree plus every process's anonymous memory.
    """
    anon_kb = 0
    file_kb: dict[str, int] = {}
    for p in process_tree(pid):
        try:
            smaps = Path(f"/proc/{p}/smaps").read_text()
        except OSError:
            continue
        per_file: dict[str, int] = {}
        path = None
        for line in smaps.splitlines():
            if line[0] in "0123456789abcdef" and "-" in line.split(" ", 1)[0]:  # a mapping's header line
                fields = line.split(maxsplit=5)
                path = fields[5] if len(fields) > 5 and fields[5].startswith("/") else None
            elif line.startswith("Rss:"):
                kb = int(line.split()[1])
                if path is None:
                    anon_kb += kb
                else:
                    per_file[path] = per_file.get(path, 0) + kb
        for f, kb in per_file.items():
            file_kb[f] = max(file_kb.get(f, 0), kb)
    return (anon_kb + sum(file_kb.values())) / 1024


# --- the bare-Zenoh floor: a plain msgpack peer that echoes the skeleton payload once both are decoded ---


def run_echo(listen: str, shared_memory: bool = True) -> None:
    """Subscribe to floor/sensor/*/{depth,skeleton}, msgpack-decode both, and once a frame's depth and skeleton
    are both decoded put the skeleton payload back on floor/robot/<id>/joints with the daemon's command QoS.
    Runs until SIGTERM."""
    sess = loopback.open_session(listen=listen, shared_memory=shared_memory)
    pubs: dict[str, zenoh.Publisher] = {}
    depth_seq: dict[str, int] = {}  # sensor -> seq of its newest decoded depth frame
    waiting: dict[str, tuple[int, bytes]] = {}  # sensor -> a decoded skeleton whose depth frame is still to come
    lock = threading.Lock()

    def reply(sensor_id: str, payload: bytes) -> None:
        pub = pubs.get(sensor_id)
        if pub is None:
            robot_id = "arm" + sensor_id.removeprefix("kinect")
            # The daemon's command QoS (teleopd.bus.Publisher with command=True), DROP included.
            pub = pubs[sensor_id] = sess.declare_publisher(
                f"{FLOOR_PREFIX}/robot/{robot_id}/joints", priority=zenoh.Priority.REAL_TIME,
                congestion_control=zenoh.CongestionControl.DROP, reliability=zenoh.Reliability.RELIABLE,
                express=True)
        pub.put(payload)

    def on_skeleton(sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        seq = msgpack.unpackb(payload)["seq"]
        sensor_id = str(sample.key_expr).split("/")[2]
        with lock:
            if depth_seq.get(sensor_id) != seq:  # its depth frame comes after it
                waiting[sensor_id] = (seq, payload)
                return
            reply(sensor_id, payload)

    def on_depth(sample: zenoh.Sample) -> None:
        seq = msgpack.unpackb(sample.payload.to_bytes())["seq"]
        sensor_id = str(sample.key_expr).split("/")[2]
        with lock:
            depth_seq[sensor_id] = seq
            if waiting.get(sensor_id, (None,))[0] == seq:
                reply(sensor_id, waiting.pop(sensor_id)[1])

    subs = [sess.declare_subscriber(f"{FLOOR_PREFIX}/sensor/*/skeleton", on_skeleton),
            sess.declare_subscriber(f"{FLOOR_PREFIX}/sensor/*/depth", on_depth)]
    token = sess.liveliness().declare_token(f"{FLOOR_PREFIX}/echo")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    print("echo ready", flush=True)
    while not stop.wait(0.2):
        pass
    token.undeclare()
    for s in subs:
        s.undeclare()
    for p in pubs.values():
        p.undeclare()
    sess.close()


class Echo:
    """The floor process (`harness.py echo`) as a subprocess."""

    def __init__(self, shared_memory: bool = True):
        self.endpoint = loopback.loopback_endpoint()
        self.proc = subprocess.Popen([sys.executable, __file__, "echo", "--listen", self.endpoint,
                                      *([] if shared_memory else ["--no-shared-memory"])], cwd=ROOT,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        line = self.proc.stdout.readline()
        if "echo ready" not in line:
            raise RuntimeError(f"echo process failed: {line}{self.proc.stdout.read()}")

    def wait_ready(self, sess: zenoh.Session, timeout: float = 30.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(r.ok is not None for r in sess.liveliness().get(f"{FLOOR_PREFIX}/echo", timeout=1.0)):
                return
            time.sleep(0.1)
        raise RuntimeError("echo process not reachable")

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    echo = sub.add_parser("echo", help="the bare-Zenoh floor: echo skeleton payloads back")
    echo.add_argument("--listen", required=True)
    echo.add_argument("--no-shared-memory", action="store_true", help="the socket even to processes on this host")
    args = parser.parse_args()
    if args.command == "echo":
        run_echo(args.listen, shared_memory=not args.no_shared_memory)


if __name__ == "__main__":
    main()
