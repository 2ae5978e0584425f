"""Recognition in a child process: its results reach the bus, the command path never waits for it, a child
that dies is counted and started again, and the child ends with the daemon."""

from __future__ import annotations

import asyncio
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from teleopd import messages
from teleopd.config import BindingConfig, Config
from teleopd.pipeline import Frame, bodies_from_skeleton
from teleopd.recognition import RecognitionProcess
from teleopd.sim.stick import depth, skeleton

from .conftest import client_session, query_one, wait_for

pytestmark = pytest.mark.slow  # starts processes (the daemon and its recognition process)


def status(session) -> dict:
    return query_one(session, "teleop/daemon/teleopd0/status")


def parent_of(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])


def alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


class Bus:
    """A sensor and a listener on one session: puts frames, records every decoded message by kind."""

    def __init__(self, endpoint: str):
        self.session = client_session(endpoint)
        self.seen: dict[str, list[tuple[float, dict]]] = {"joints": [], "gripper": [], "hand": []}
        self._lock = threading.Lock()
        self._subs = [self.session.declare_subscriber(key, self._on(kind)) for kind, key in (
            ("joints", "teleop/robot/arm0/joints"), ("gripper", "teleop/robot/arm0/gripper"),
            ("hand", "teleop/sensor/kinect0/hand"))]
        self.seq = 0

    def _on(self, kind: str):
        def on_sample(sample) -> None:
            with self._lock:
                self.seen[kind].append((time.monotonic(), messages.decode(sample.payload.to_bytes())))
        return on_sample

    def send(self, seconds: float, fps: float = 30.0) -> tuple[int, int]:
        """Stream depth + skeleton for `seconds`; the (first, last) seq sent."""
        first = self.seq + 1
        for _ in range(int(seconds * fps)):
            self.seq += 1
            self.session.put("teleop/sensor/kinect0/depth", messages.encode(depth(self.seq)))
            self.session.put("teleop/sensor/kinect0/skeleton", messages.encode(skeleton(self.seq)))
            time.sleep(1 / fps)
        return first, self.seq

    def messages(self, kind: str, seqs: tuple[int, int] | None = None) -> list[dict]:
        with self._lock:
            msgs = [m for _, m in self.seen[kind]]
        if seqs is None:
            return msgs
        seq_of = (lambda m: m["seq"]) if kind == "hand" else (lambda m: m["source"]["seq"])
        return [m for m in msgs if seqs[0] <= seq_of(m) <= seqs[1]]

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self.session.close()


def commanded(bus: Bus, seqs: tuple[int, int]) -> set[int]:
    return {m["source"]["seq"] for m in bus.messages("joints", seqs)}


def assert_every_frame_commanded(bus: Bus, seqs: tuple[int, int], overwritten_before: int) -> None:
    """Every frame sent got its JointCommand, except those a newer skeleton replaced before the loop took them
    (Status frames_overwritten: a loop late by a whole frame on a loaded machine, recognition or not)."""
    time.sleep(0.5)  # the last commands in flight
    missing = set(range(seqs[0], seqs[1] + 1)) - commanded(bus, seqs)
    overwritten = status(bus.session)["bindings"][0]["frames_overwritten"] - overwritten_before
    assert len(missing) <= overwritten and len(missing) <= 0.05 * (seqs[1] - seqs[0] + 1), (sorted(missing),
                                                                                            overwritten)


def overwritten(bus: Bus) -> int:
    return status(bus.session)["bindings"][0]["frames_overwritten"]


def test_recognition_runs_in_a_child_of_the_daemon_and_its_results_reach_the_bus(daemon):
    """By default the hand and gesture stages run in a child process of the daemon; HandState from the model
    (not the loading stand-in) and a GripperCommand for every recognized frame reach the bus."""
    d = daemon()
    bus = Bus(d.endpoint)
    try:
        d.wait_ready(bus.session)
        counters = status(bus.session)["counters"]
        child = counters["recognition_process_pid"]
        assert counters["recognition_process_state"] == "ready"
        assert child != d.proc.pid and parent_of(child) == d.proc.pid
        seqs = bus.send(2.0)
        time.sleep(0.5)
        hands = bus.messages("hand", seqs)
        assert hands and all(h.get("reason") != "loading" for h in hands), hands[:2]
        assert any("p_closed_calibrated" in h for h in hands), hands[:2]  # the CNN ran on the crops
        grippers = {m["source"]["seq"] for m in bus.messages("gripper", seqs)}
        assert len(grippers) >= 0.9 * (seqs[1] - seqs[0] + 1), (len(grippers), seqs)
        b = status(bus.session)["bindings"][0]
        assert b["hand_model"].endswith(".safetensors") and b["stage_errors"] == {}
        assert b["latency_ms"]["stage.hand"]["count"] > 0
    finally:
        bus.close()


def test_a_stalled_recognition_process_never_delays_a_joint_command(daemon):
    """With the child stopped (SIGSTOP), every frame still gets its JointCommand: the command path does not wait
    for recognition. The frames meanwhile queue (bounded) and are counted; recognition resumes with the child."""
    d = daemon()
    bus = Bus(d.endpoint)
    try:
        d.wait_ready(bus.session)
        child = status(bus.session)["counters"]["recognition_process_pid"]
        bus.send(0.5)
        before = overwritten(bus)
        os.kill(child, signal.SIGSTOP)
        try:
            seqs = bus.send(2.0)
            assert_every_frame_commanded(bus, seqs, before)
            stalled = status(bus.session)["bindings"][0]
            assert stalled["recognition_pending"] >= 2 and stalled["recognition_overwritten"] > 0
        finally:
            os.kill(child, signal.SIGCONT)
        seqs = bus.send(1.0)
        wait_for(lambda: bus.messages("hand", seqs), 20, "HandState after the child resumed")
        assert status(bus.session)["counters"]["recognition_process_restarts"] == 0
    finally:
        bus.close()


def test_a_killed_recognition_process_is_counted_and_started_again_while_the_arm_keeps_going(daemon):
    """SIGKILL of the child: the daemon keeps commanding the arm for every frame, GripperCommands keep coming with
    the gripper held, Status counts the restart and the exit code, and a new child serves HandState again."""
    d = daemon()
    bus = Bus(d.endpoint)
    try:
        d.wait_ready(bus.session)
        child = status(bus.session)["counters"]["recognition_process_pid"]
        bus.send(1.0)
        held = bus.messages("gripper")[-1]["command"]
        before = overwritten(bus)
        os.kill(child, signal.SIGKILL)
        seqs = bus.send(1.0)
        assert_every_frame_commanded(bus, seqs, before)
        counters = wait_for(lambda: (c := status(bus.session)["counters"])["recognition_process_state"] == "ready"
                              and c["recognition_process_pid"] != child and c, 90, "a new recognition process")
        assert counters["recognition_process_restarts"] == 1
        assert counters["recognition_process_exits"] == [-signal.SIGKILL]
        assert parent_of(counters["recognition_process_pid"]) == d.proc.pid and not alive(child)
        during = bus.messages("gripper", seqs)  # the new child's models take seconds to load: all of them held
        assert during and all(m["command"] == held for m in during)
        assert status(bus.session)["bindings"][0]["stage_errors"].get("recognition.ChildDied", 0) <= 1  # in flight
        seqs = bus.send(1.5)
        hands = wait_for(lambda: [h for h in bus.messages("hand", seqs) if h.get("reason") != "loading"], 20,
                           "HandState from the new child")
        assert hands[0]["raw"] in ("open", "closed", "unknown")
        assert d.proc.poll() is None
    finally:
        bus.close()


def test_the_recognition_process_ends_with_the_daemon(daemon):
    """A clean stop (SIGTERM) ends the daemon with 0 and its child with it; SIGKILL of the daemon still leaves no
    orphan: the child goes too (its socket closes, PR_SET_PDEATHSIG)."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        d = daemon()
        s = client_session(d.endpoint)
        try:
            d.wait_ready(s)
            child = status(s)["counters"]["recognition_process_pid"]
        finally:
            s.close()
        d.stop(sig)
        assert d.proc.returncode == (0 if sig == signal.SIGTERM else -signal.SIGKILL), d.tail()
        wait_for(lambda pid=child: not alive(pid), 10, f"the child to end after the daemon's {sig.name}")


def test_the_child_recognizes_what_the_stages_recognize_in_process():
    """Frames through RecognitionProcess (depth in the shared-memory slot, the body's joints pickled) give the same
    HandState as the same stages run in this process."""
    from teleopd.stages import build_recognition

    class Arm:
        def apply(self, action: str) -> None:
            pass

    binding = BindingConfig()
    local = build_recognition(binding, Arm())["hand"]

    def frame(seq: int) -> Frame:
        d = messages.decode(messages.encode(depth(seq, wall_mm=2500 + 7 * seq)))
        s = skeleton(seq)
        return Frame(sensor_id="kinect0", seq=seq, stamp_ns=s["stamp_ns"], recv_ns=time.monotonic_ns(),
                     now_s=time.monotonic(), bodies=bodies_from_skeleton(s), depth=d["depth"],
                     intrinsics=d["intrinsics"], body_id=1)

    async def remote(frames: list[Frame]) -> list:
        child = RecognitionProcess(Config(bindings=[binding]), asyncio.get_running_loop())
        child.start()
        try:
            await asyncio.wait_for(child.wait_ready(), 120)
            return [await asyncio.wait_for(child.submit(0, f), 30) for f in frames]
        finally:
            child.close()

    results = asyncio.run(remote([frame(i) for i in range(1, 6)]))
    for i, result in enumerate(results, start=1):
        f = frame(i)
        local.run(f)
        (name, expected), = [o for o in f.outputs if o[0] == "hand"]
        (got,) = [m for n, m in result.outputs if n == "hand"]
        assert result.error is None
        assert got["raw"] == expected["raw"] and np.isclose(got["p_closed"], expected["p_closed"])
        assert result.hand.filtered == f.results["hand"].filtered


def test_a_model_the_child_cannot_load_ends_the_daemon_naming_why(daemon, tmp_path):
    """Hand weights whose files pass the check before READY (safetensors header, ONNX graph derived from them)
    but whose graph is corrupt: the child fails to load it and the daemon ends with an error that says so (it
    does not restart a child that never loaded)."""
    import shutil

    from teleopd.hand.shipped import DEFAULT_WEIGHTS
    from teleopd.onnxnet import _fields, onnx_path

    weights = tmp_path / "hand.safetensors"
    shutil.copy(DEFAULT_WEIGHTS, weights)
    graph = bytearray(onnx_path(DEFAULT_WEIGHTS).read_bytes())
    body = next(bytes(v[:64]) for field, v in _fields(memoryview(bytes(graph))) if field == 7)  # ModelProto.graph
    start = graph.find(body)
    graph[start:start + 64] = b"\xff" * 64  # its first node no longer parses; the file's fields and metadata do
    onnx_path(weights).write_bytes(bytes(graph))
    d = daemon(f'[[bindings]]\n[bindings.hand]\nmodel = "{weights}"\n')
    d.proc.wait(timeout=120)
    assert d.proc.returncode != 0
    log = d.log.read_text()
    assert "ready:" in log and "recognition models failed to load" in log, d.tail()


def test_the_inference_runtime_lives_in_the_recognition_process_only(daemon):
    """With the recognition process, the daemon's own interpreter maps no inference runtime (OpenCV, onnxruntime):
    the child, which classifies, does; Pinocchio (some 60 MiB mapped) is the daemon's alone."""
    from teleopd.onnxnet import default_runtime

    runtime_lib = "onnxruntime_pybind11_state" if default_runtime() == "onnxruntime" else "cv2"
    d = daemon()
    s = client_session(d.endpoint)
    try:
        d.wait_ready(s)
        child = status(s)["counters"]["recognition_process_pid"]
        daemon_maps = Path(f"/proc/{d.proc.pid}/maps").read_text()
        child_maps = Path(f"/proc/{child}/maps").read_text()
    finally:
        s.close()
    assert runtime_lib not in daemon_maps and "libpinocchio" in daemon_maps
    assert runtime_lib in child_maps and "libpinocchio" not in child_maps


def test_a_recognition_process_that_answers_nothing_is_killed_and_started_again(daemon):
    """A child that stops answering (here: SIGSTOP, as a deadlock would) while frames wait for it is killed after
    HUNG_S and started again; the arm is commanded for every frame meanwhile."""
    from teleopd.recognition import HUNG_S

    d = daemon()
    bus = Bus(d.endpoint)
    try:
        d.wait_ready(bus.session)
        child = status(bus.session)["counters"]["recognition_process_pid"]
        before = overwritten(bus)
        os.kill(child, signal.SIGSTOP)
        seqs = bus.send(HUNG_S + 3.0)
        assert_every_frame_commanded(bus, seqs, before)
        counters = wait_for(lambda: (c := status(bus.session)["counters"])["recognition_process_restarts"] == 1
                              and c, 30, "the hung child to be replaced")
        assert counters["recognition_process_exits"] == [-signal.SIGKILL] and not alive(child)
        assert "answered no frame" in d.log.read_text()
    finally:
        bus.close()


def test_the_recognition_process_yields_the_cpu_to_the_daemon(daemon):
    """The child runs at a higher niceness than the daemon (recognition falls behind before a command waits)."""
    from teleopd.recognition import NICE

    d = daemon()
    s = client_session(d.endpoint)
    try:
        d.wait_ready(s)
        child = status(s)["counters"]["recognition_process_pid"]
        nice = [int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[16]) for pid in (d.proc.pid, child)]
    finally:
        s.close()
    assert nice[1] == min(nice[0] + NICE, 19), nice
