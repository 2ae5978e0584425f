"""MCAP record/replay/info over real Zenoh: stored schemas and timestamps, kill safety, replay, determinism."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import zenoh
from mcap.reader import make_reader

from teleopd import messages, recording
from teleopd.loopback import open_session
from teleopd.sim.stick import INTRINSICS, STANDING, skeleton

from .conftest import ROOT, DaemonProcess, client_session, free_port, query_one

pytestmark = pytest.mark.slow  # starts processes (daemon, tools, routers or the simulator)


def listening_session(endpoint: str) -> zenoh.Session:
    """A test peer others connect to."""
    return open_session(listen=endpoint)


class ToolProcess:
    """A `teleopd <tool>` subprocess whose stderr lines are collected as they come."""

    def __init__(self, *args: str):
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen([sys.executable, "-m", "teleopd", *args], stderr=subprocess.PIPE, text=True,
                                     env=env, cwd=ROOT)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.lines.append(line.rstrip("\n"))

    def wait_line(self, predicate, timeout: float = 60.0) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.lines):
                if predicate(line):
                    return line
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError("no such line; stderr so far:\n" + "\n".join(self.lines))

    def recorded(self) -> int:
        """Messages the recorder reported so far (from its progress line)."""
        counts = [int(line.split()[1]) for line in list(self.lines) if line.startswith("recorded ")]
        return counts[-1] if counts else 0

    def wait_recorded(self, n: int, timeout: float = 60.0) -> None:
        self.wait_line(lambda _: self.recorded() >= n, timeout)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 20.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=timeout)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
            self._reader.join(timeout=5)


def wait_matching(publisher, timeout: float = 60.0) -> None:
    """Until someone subscribes to what `publisher` puts (the tool under test is up)."""
    deadline = time.monotonic() + timeout
    while not publisher.matching_status.matching:
        assert time.monotonic() < deadline, "no subscriber appeared"
        time.sleep(0.02)


def wait_recorder_hears(rec: ToolProcess, session: zenoh.Session, timeout: float = 60.0) -> int:
    """Probe until the recorder records what `session` puts (its subscription has reached us)."""
    deadline = time.monotonic() + timeout
    while rec.recorded() == 0:
        assert time.monotonic() < deadline and rec.proc.poll() is None, rec.lines
        session.put("teleop/probe", b"probe")
        time.sleep(0.1)
    return rec.recorded()


def moving_skeleton(seq: int) -> dict:
    """The standing user tracing a slow circle with the right hand (so every frame differs)."""
    a = 2 * math.pi * seq / 60
    joints = dict(STANDING)
    x, y, z = STANDING["hand_right"]
    joints["hand_right"] = (x + 0.1 * math.cos(a), y + 0.1 * math.sin(a), z)
    joints["wrist_right"] = (x + 0.1 * math.cos(a), y + 0.1 * math.sin(a) - 0.02, z + 0.08)
    return skeleton(seq, joints, stamp_ns=1_700_000_000_000_000_000 + seq * 33_333_333)


def hand_depth(skel: dict) -> dict:
    """A wall at 3 m with a hand-sized disc at the skeleton's right hand (so the hand stage sees a hand)."""
    img = np.full((480, 640), 3000, dtype=np.uint16)
    x, y, z = skel["bodies"][0]["joints"]["hand_right"]
    u, v = INTRINSICS["fx"] * x / z + INTRINSICS["cx"], INTRINSICS["fy"] * y / z + INTRINSICS["cy"]
    cv2.circle(img, (int(round(u)), int(round(v))), int(580 * 0.05 / z), int(z * 1000), -1)
    return messages.depth_frame(skel["sensor_id"], skel["seq"], skel["stamp_ns"], img, INTRINSICS)


def sensor_frames(n: int) -> list[tuple[str, dict]]:
    out = []
    for seq in range(1, n + 1):
        skel = moving_skeleton(seq)
        out.append(("teleop/sensor/kinect0/depth", hand_depth(skel)))
        out.append(("teleop/sensor/kinect0/skeleton", skel))
    return out


def publish_frames(session: zenoh.Session, frames: list[tuple[str, dict]], period_s: float = 1 / 30) -> None:
    pubs = {key: session.declare_publisher(key, encoding=zenoh.Encoding(messages.encoding(msg["schema"])),
                                           congestion_control=zenoh.CongestionControl.BLOCK)
            for key, msg in frames}
    for pub in pubs.values():
        wait_matching(pub)
    for key, msg in frames:
        pubs[key].put(messages.encode(msg))
        if key.endswith("skeleton"):
            time.sleep(period_s)
    for pub in pubs.values():
        pub.undeclare()


def test_record_stores_schemas_channels_and_timestamps(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    out = tmp_path / "session.mcap"
    # The teleop channels alone (the Foxglove ones beside them: tests/test_foxglove_record.py).
    rec = ToolProcess("record", str(out), "-l", endpoint, "--progress-s", "0.1", "--no-foxglove")
    s = client_session(endpoint)
    try:
        frames = sensor_frames(20)
        publish_frames(s, frames)
        status = messages.make("teleop.Status", daemon_id="teleopd0", stamp_ns=time.time_ns(), uptime_s=1.0,
                               counters={}, latency_ms={}, bindings=[])
        s.put("teleop/daemon/teleopd0/status", messages.encode(status),
              encoding=zenoh.Encoding(messages.encoding("teleop.Status")))
        s.put("teleop/not/ours", b"\x00 not msgpack")
        rec.wait_recorded(len(frames) + 2)
        assert rec.stop(signal.SIGINT) == 0, rec.lines
    finally:
        s.close()
    assert any(line.startswith("recorded 42 messages") for line in rec.lines), rec.lines

    with open(out, "rb") as f:  # a complete file: the library's own seeking reader with its summary
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.statistics.message_count == 42
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == {"teleop/sensor/kinect0/depth", "teleop/sensor/kinect0/skeleton",
                               "teleop/daemon/teleopd0/status", "teleop/not/ours"}
        for name, topic in (("DepthFrame", "teleop/sensor/kinect0/depth"),
                            ("SkeletonFrame", "teleop/sensor/kinect0/skeleton")):
            channel = topics[topic]
            schema = summary.schemas[channel.schema_id]
            assert channel.message_encoding == "msgpack"
            assert schema.name == f"teleop.{name}" and schema.encoding == "jsonschema"
            assert schema.data == (ROOT / "schemas" / f"{name}.schema.json").read_bytes()
        assert topics["teleop/not/ours"].schema_id == 0
        assert {ci.compression for ci in summary.chunk_indexes} == {"zstd"}
        sent = {(key, msg["seq"]): messages.encode(msg) for key, msg in frames}
        seen = 0
        for _, channel, message in reader.iter_messages():
            if channel.topic not in ("teleop/sensor/kinect0/depth", "teleop/sensor/kinect0/skeleton"):
                continue
            decoded = messages.decode(message.data)
            assert message.data == sent[(channel.topic, decoded["seq"])]  # bytes as published
            assert message.publish_time == decoded["stamp_ns"]  # the message's own stamp
            assert message.sequence == decoded["seq"]
            # log_time is the receive time on the recorder's wall clock.
            assert abs(message.log_time - time.time_ns()) < 600e9
            seen += 1
        assert seen == 40

    info = subprocess.run([sys.executable, "-m", "teleopd", "info", str(out)], capture_output=True, text=True,
                          cwd=ROOT, check=True).stdout
    print(info)
    assert "complete" in info and "messages:  42" in info
    assert "teleop/sensor/kinect0/depth" in info and "teleop.DepthFrame" in info
    summary = recording.summarize(out)
    counts = {c["topic"]: c["messages"] for c in summary["channels"]}
    assert counts["teleop/sensor/kinect0/skeleton"] == 20 and counts["teleop/sensor/kinect0/depth"] == 20
    assert summary["duration_s"] > 0


def test_killed_recorder_leaves_a_readable_file(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    out = tmp_path / "killed.mcap"
    rec = ToolProcess("record", str(out), "-l", endpoint, "--progress-s", "0.1", "--flush-s", "0.2", "--no-foxglove")
    s = client_session(endpoint)
    try:
        frames = sensor_frames(30)
        publish_frames(s, frames)
        rec.wait_recorded(len(frames))
        # Let at least one timed flush pass after the last message, then kill without warning.
        start = time.monotonic()
        while len(list(recording.iter_messages(out))) < len(frames):
            assert time.monotonic() - start < 60, "recorder never flushed"
            time.sleep(0.1)
        rec.stop(signal.SIGKILL)
    finally:
        s.close()
    scan = recording.Scan()
    got = list(recording.iter_messages(out, scan))
    assert not scan.complete  # no footer: the process never finished the file
    assert len(got) == len(frames)
    by_key = {(m.topic, messages.decode(m.data)["seq"]): m.data for m in got}
    assert by_key == {(key, msg["seq"]): messages.encode(msg) for key, msg in frames}
    info = subprocess.run([sys.executable, "-m", "teleopd", "info", str(out)], capture_output=True, text=True,
                          cwd=ROOT, check=True).stdout
    assert "truncated" in info and f"messages:  {len(frames)}" in info
    assert recording.channels_of(out) == {  # what replay publishes on, without a summary section
        "teleop/sensor/kinect0/depth": ("teleop.DepthFrame", messages.encoding("teleop.DepthFrame")),
        "teleop/sensor/kinect0/skeleton": ("teleop.SkeletonFrame", messages.encoding("teleop.SkeletonFrame"))}


def write_recording(path: Path, frames: list[tuple[str, dict]], period_ns: int) -> None:
    """A file as the recorder writes it, with receive times spaced `period_ns` per frame pair."""
    t0 = time.time_ns()
    with open(path, "wb") as f:
        rec = recording.Recorder(f)
        for i, (key, msg) in enumerate(frames):
            rec.offer(key, messages.encode(msg), messages.encoding(msg["schema"]), t0 + (i // 2) * period_ns)
        rec.close()


def test_replay_republishes_the_same_bytes_in_order_at_scaled_timing(tmp_path):
    frames = sensor_frames(30)
    path = tmp_path / "in.mcap"
    write_recording(path, frames, period_ns=100_000_000)  # 29 intervals of 0.1 s = 2.9 s
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    s = listening_session(endpoint)
    got: list[tuple[str, bytes, str, float]] = []
    lock = threading.Lock()

    def on_sample(sample):
        with lock:
            got.append((str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding), time.monotonic()))

    sub = s.declare_subscriber("teleop/**", on_sample)
    try:
        t0 = time.monotonic()
        rep = ToolProcess("replay", str(path), "--rate", "2", "-e", endpoint)
        assert rep.proc.wait(timeout=120) == 0, rep.lines
        elapsed = time.monotonic() - t0
    finally:
        sub.undeclare()
        s.close()
    assert [(k, b) for k, b, _, _ in got] == [(k, messages.encode(m)) for k, m in frames]
    assert {e for _, _, e, _ in got} == {messages.encoding("teleop.DepthFrame"),
                                         messages.encoding("teleop.SkeletonFrame")}
    # Waits only ever delay, so a replay at 2x can't finish faster than half the recorded span.
    assert got[-1][3] - got[0][3] >= 2.9 / 2 * 0.99
    print(f"replayed 2.9 s of recording at rate 2 in {got[-1][3] - got[0][3]:.2f} s (process {elapsed:.1f} s)")


def test_replay_loops_until_stopped_and_filters_keys(tmp_path):
    frames = sensor_frames(5)
    path = tmp_path / "in.mcap"
    write_recording(path, frames, period_ns=10_000_000)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    s = listening_session(endpoint)
    got: list[bytes] = []
    sub = s.declare_subscriber("teleop/**", lambda sample: got.append(sample.payload.to_bytes()))
    try:
        rep = ToolProcess("replay", str(path), "teleop/sensor/*/skeleton", "--loop", "--rate", "0", "-e", endpoint)
        deadline = time.monotonic() + 60
        while len(got) < 3 * 5:  # three passes over the five skeletons
            assert time.monotonic() < deadline and rep.proc.poll() is None, rep.lines
            time.sleep(0.05)
        assert rep.stop(signal.SIGINT) == 0, rep.lines
    finally:
        sub.undeclare()
        s.close()
    skeletons = [messages.encode(m) for k, m in frames if k.endswith("skeleton")]
    assert got[:15] == skeletons * 3  # only the selected key, in order, over and over


OUTPUT_KEYS = ("teleop/sensor/kinect0/hand", "teleop/sensor/kinect0/gesture", "teleop/robot/arm0/joints",
               "teleop/robot/arm0/gripper")


def run_replay_into_fresh_daemon(daemon_factory, path: Path, n_frames: int, extra: list[str] = ()) -> tuple[dict, list]:
    """Replay the sensor keys of `path` into a new daemon; return its binding status and its outputs.

    (That a replay sends the recorded bytes is checked on its own above; here the daemon's own
    counters say it took in every frame, since a third peer's view could join the mesh late.)
    """
    d = daemon_factory(daemon_config())
    s = client_session(d.endpoint)
    outputs = []
    lock = threading.Lock()

    def keep(sample):
        with lock:
            outputs.append((str(sample.key_expr), sample.payload.to_bytes()))

    try:
        d.wait_ready(s)
        subs = [s.declare_subscriber(k, keep) for k in OUTPUT_KEYS]
        rep = ToolProcess("replay", str(path), "teleop/sensor/kinect0/depth", "teleop/sensor/kinect0/skeleton",
                          "-e", d.endpoint, *extra)
        assert rep.proc.wait(timeout=120) == 0, rep.lines
        deadline = time.monotonic() + 60
        while True:  # until the daemon has taken in and handled every replayed frame
            status = query_one(s, "teleop/daemon/teleopd0/status")
            b = status["bindings"][0]
            if b["skeletons_in"] >= n_frames and b["frames_processed"] + b["frames_overwritten"] >= n_frames:
                break
            assert time.monotonic() < deadline, status
            time.sleep(0.1)
        # Outputs of the last frame may still be in flight; a status round trip orders after them.
        query_one(s, "teleop/daemon/teleopd0/status")
        for sub in subs:
            sub.undeclare()
        assert (b["skeletons_in"], b["depth_in"], b["last_seq"]) == (n_frames, n_frames, n_frames), b
        assert b["frames_overwritten"] == 0, "the daemon skipped frames; a determinism run needs every frame"
        assert status["counters"]["decode_errors_total"] == 0
    finally:
        s.close()
        d.stop()
    return b, outputs


def comparable(outputs: list[tuple[str, bytes]]) -> list[tuple[str, dict]]:
    """The outputs that answer a sensor frame, without what depends on the run's clock.

    Dropped: each message's own `stamp_ns` (publication time) and, for robot commands, their own `seq`
    (a publication counter that also counts the held commands sent while input is quiet); held
    repeats of an already answered frame are skipped (how many there are depends on timing).
    """
    out, answered = [], set()
    for key, payload in outputs:
        msg = messages.decode(payload)
        msg.pop("stamp_ns", None)
        if "source" in msg:
            if msg["source"]["seq"] == 0 or (key, msg["source"]["seq"]) in answered:
                continue  # nothing received yet, or a held repeat
            answered.add((key, msg["source"]["seq"]))
            msg.pop("seq")
        out.append((key, msg))
    return out


def assert_same_outputs(a: list[tuple[str, dict]], b: list[tuple[str, dict]]) -> None:
    """Equal output streams; otherwise name the first differing message and fields of each key."""
    problems = []
    for key in sorted({k for k, _ in a + b}):
        ka, kb = [m for k, m in a if k == key], [m for k, m in b if k == key]
        if ka == kb:
            continue
        if len(ka) != len(kb):
            problems.append(f"{key}: {len(ka)} vs {len(kb)} messages")
            continue
        i = next(i for i, (x, y) in enumerate(zip(ka, kb)) if x != y)
        fields = sorted(f for f in set(ka[i]) | set(kb[i]) if ka[i].get(f) != kb[i].get(f))
        problems.append(f"{key}: message {i} of {len(ka)} differs in {fields}: "
                        + "; ".join(f"{f}: {ka[i].get(f)} vs {kb[i].get(f)}" for f in fields))
    assert not problems, "outputs differ:\n" + "\n".join(problems)


def daemon_config() -> str:
    """All stages whose shipped weights exist (the hand and gesture models are trained separately)."""
    text = '[[bindings]]\nsensor_id = "kinect0"\nrobot_id = "arm0"\n'
    for stage in ("hand", "gesture"):
        if not list((ROOT / "teleopd" / stage / "weights").glob("*.safetensors")):
            print(f"note: no shipped {stage} weights yet; {stage} stage disabled for this test")
            text += f"[bindings.{stage}]\nenabled = false\n"
    return text


@pytest.fixture(scope="module")
def live_session(tmp_path_factory):
    """A live session: 45 frames at 30 fps into a daemon, everything recorded with `teleopd record`.

    Returns (file, frames sent, the live daemon's binding status at the end).
    """
    tmp = tmp_path_factory.mktemp("live")
    d = DaemonProcess(tmp, daemon_config())
    s = client_session(d.endpoint)
    path = tmp / "live.mcap"
    try:
        d.wait_ready(s)
        # Teleop channels only: the Foxglove ones cost the recorder ~1.6 ms CPU per frame, which a loaded
        # 2-core machine takes from the live daemon (tests/test_foxglove_record.py replays a file with them).
        rec = ToolProcess("record", str(path), "-e", d.endpoint, "--progress-s", "0.1", "--no-foxglove")
        wait_recorder_hears(rec, s)
        frames = sensor_frames(45)
        publish_frames(s, frames)
        s.put("teleop/probe", b"end")  # after every frame on the same route: once it is on disk, so are they
        rec.wait_line(lambda _: any(m.data == b"end" for m in recording.iter_messages(path)))
        status = query_one(s, "teleop/daemon/teleopd0/status")["bindings"][0]
        time.sleep(0.3)  # the daemon's last outputs reach the recorder (nothing asserts on this time)
        assert rec.stop(signal.SIGTERM) == 0, rec.lines
    finally:
        s.close()
        if d.proc.poll() is None:
            d.stop()
    live_inputs = [(m.topic, m.data) for m in recording.iter_messages(path)
                   if not m.derived and m.topic.endswith(("/depth", "/skeleton"))]
    assert sorted(live_inputs) == sorted((k, messages.encode(m)) for k, m in frames)
    return path, frames, status


LOCKSTEP = ["--lockstep", "teleop/robot/arm0/gripper"]  # the last output of a frame: the frame is done


def test_lockstep_replays_into_fresh_daemons_give_identical_outputs(live_session, daemon):
    """Frame-exact replays (each frame answered before the next, no waits) of one recording agree exactly."""
    path, frames, _ = live_session
    _, outputs_1 = run_replay_into_fresh_daemon(daemon, path, len(frames) // 2, [*LOCKSTEP, "--rate", "0"])
    _, outputs_2 = run_replay_into_fresh_daemon(daemon, path, len(frames) // 2, [*LOCKSTEP, "--rate", "0"])
    assert_same_outputs(comparable(outputs_1), comparable(outputs_2))
    kinds = sorted({k.rsplit("/", 1)[1] for k, _ in comparable(outputs_1)})
    print(f"determinism: {len(frames) // 2} frames replayed twice, {len(comparable(outputs_1))} frame outputs "
          f"({', '.join(kinds)}) identical")
    assert "joints" in kinds and "gripper" in kinds
    if "[bindings.hand]" not in daemon_config():
        assert "hand" in kinds


def test_replay_at_recorded_timing_reproduces_the_live_outputs(live_session, daemon):
    """A replay into a fresh daemon reproduces the live session's outputs."""
    path, frames, live_status = live_session
    assert live_status["frames_overwritten"] == 0, "the live daemon skipped frames; nothing to reproduce exactly"
    assert live_status.get("recognition_overwritten", 0) == 0, "the live recognition worker skipped frames"
    live_outputs = [(m.topic, m.data) for m in recording.iter_messages(path) if m.topic in OUTPUT_KEYS]
    _, outputs = run_replay_into_fresh_daemon(daemon, path, len(frames) // 2, LOCKSTEP)
    assert_same_outputs(comparable(outputs), comparable(live_outputs))
