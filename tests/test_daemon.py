"""The real daemon over real Zenoh: ingest, validation counters, Status, config, liveliness, shutdown."""

from __future__ import annotations

import json
import time

import msgpack
import numpy as np
import pytest
import zenoh

from teleopd import messages
from teleopd.sim.stick import STANDING, depth, skeleton

from .conftest import DaemonProcess, client_session, open_session, query_one

pytestmark = pytest.mark.slow  # starts processes (daemon, tools, routers or the simulator)

# These tests are about the runtime, not the models: the hand and gesture stages stay off.
RUNTIME_ONLY = """
[[bindings]]
[bindings.hand]
enabled = false
[bindings.gesture]
enabled = false
"""


def wait_status(session, predicate, timeout=30.0):
    deadline = time.monotonic() + timeout
    status = None
    while time.monotonic() < deadline:
        status = query_one(session, "teleop/daemon/teleopd0/status")
        if predicate(status):
            return status
        time.sleep(0.2)
    raise AssertionError(f"status never satisfied the condition; last: {status}")


def test_ingest_status_config_and_clean_shutdown(daemon):
    """Frames in, Status and config answered on the bus, and a clean exit on SIGTERM."""
    d = daemon(RUNTIME_ONLY)
    s = client_session(d.endpoint)
    try:
        d.wait_ready(s)
        statuses, sub = _collect(s, "teleop/daemon/teleopd0/status")
        for seq in range(1, 21):
            s.put("teleop/sensor/kinect0/depth", messages.encode(depth(seq)))
            s.put("teleop/sensor/kinect0/skeleton", messages.encode(skeleton(seq)))
            time.sleep(0.033)
        status = wait_status(s, lambda st: st["counters"]["frames_processed"] >= 1
                             and st["bindings"][0]["skeletons_in"] == 20)
        b = status["bindings"][0]
        assert b["depth_in"] == 20
        assert b["frames_processed"] + b["frames_overwritten"] == 20  # latest-value policy loses nothing silently
        assert status["counters"]["decode_errors_total"] == 0
        assert b["last_seq"] == 20
        # The config queryable serves the effective config as JSON.
        reply = next(r for r in s.get("teleop/daemon/teleopd0/config", timeout=5.0) if r.ok is not None)
        config = json.loads(reply.ok.payload.to_bytes())
        assert config["bindings"][0]["sensor_id"] == "kinect0" and config["bindings"][0]["robot_id"] == "arm0"
        time.sleep(1.5)
        assert statuses, "Status is published periodically"
        assert statuses[-1]["daemon_id"] == "teleopd0"
        sub.undeclare()
        # SIGTERM: clean exit, liveliness token gone.
        elapsed = d.stop()
        assert d.proc.returncode == 0, d.log.read_text()
        print(f"shutdown took {elapsed:.3f} s")
        assert not [r for r in s.liveliness().get("teleop/daemon/teleopd0", timeout=1.0) if r.ok is not None]
    finally:
        s.close()


BAD_PAYLOADS = {
    "not_msgpack": b"\xc1\xc1\xc1 garbage",
    "not_a_map": msgpack.packb([1, 2, 3]),
    "version": messages.encode({**skeleton(1), "v": 2}),
    "schema": messages.encode({**skeleton(1), "schema": "teleop.Nope"}),
    "type": messages.encode({**skeleton(1), "seq": "one"}),
    "nan": messages.encode({**skeleton(1), "bodies": [{"body_id": 1, "joints": {
        **skeleton(1)["bodies"][0]["joints"], "hand_right": [float("nan"), 0.0, 1.0]}}]}),
    "missing": messages.encode({k: v for k, v in skeleton(1).items() if k != "bodies"}),
}


def test_malformed_input_is_counted_and_survived(daemon):
    """Malformed payloads are counted by kind, and a valid frame after them is still processed."""
    d = daemon(RUNTIME_ONLY)
    s = client_session(d.endpoint)
    try:
        d.wait_ready(s)
        for payload in BAD_PAYLOADS.values():
            s.put("teleop/sensor/kinect0/skeleton", payload)
        huge = depth(1)
        huge.update(width=4097, height=4097)
        s.put("teleop/sensor/kinect0/depth", messages.encode(huge))  # "range": dims capped before allocating
        truncated = depth(2)
        truncated["data"] = truncated["data"][:-2]
        s.put("teleop/sensor/kinect0/depth", messages.encode(truncated))  # "size"
        s.put("teleop/sensor/kinect0/skeleton", messages.encode(skeleton(3)))  # a valid frame after the bad ones
        status = wait_status(s, lambda st: st["counters"]["decode_errors_total"] >= len(BAD_PAYLOADS) + 2
                             and st["counters"]["frames_processed"] >= 1)
        errors = status["counters"]["decode_errors"]
        for kind in BAD_PAYLOADS:
            assert errors.get(kind, 0) >= 1, (kind, errors)
        assert errors["size"] >= 1 and errors["range"] >= 1
        assert status["bindings"][0]["last_seq"] == 3
        assert d.proc.poll() is None
    finally:
        s.close()


# Finite but absurd skeletons that once ended the daemon (ValueError / ArrayMemoryError in the gesture crop).
ABSURD_BODIES = {
    "behind_at_1e12": {k: (x, y, -1e12) for k, (x, y, z) in STANDING.items()},
    "hip_center_at_1e30": {**STANDING, "hip_center": (1e30, 1e30, 1e30)},
    "xy_scaled_1e6": {k: (x * 1e6, y * 1e6, z) for k, (x, y, z) in STANDING.items()},
}


def _put(s, key: str, msg: dict) -> None:
    """BLOCK: on a loaded host Zenoh must not drop a frame these counts rely on."""
    s.put(key, messages.encode(msg), congestion_control=zenoh.CongestionControl.BLOCK)


def _collect(s, key: str) -> tuple[list[dict], zenoh.Subscriber]:
    """Every message decoded from `key`, in arrival order, and the subscriber that gathers them."""
    got: list[dict] = []
    return got, s.declare_subscriber(key, lambda sample: got.append(messages.decode(sample.payload.to_bytes())))


def _wait_for_seq(commands: list[dict], seq: int, timeout: float = 10.0) -> None:
    """Until the command answering sensor frame `seq` has arrived (or the timeout)."""
    deadline = time.monotonic() + timeout
    while not any(c["source"]["seq"] == seq for c in commands) and time.monotonic() < deadline:
        time.sleep(0.05)


def _send_absurd_then_valid(s, first_seq: int) -> tuple[list[int], int]:
    """Each absurd skeleton (with its depth frame) a few times over, then one valid pair; returns their seqs."""
    seqs, seq = [], first_seq
    for joints in ABSURD_BODIES.values():
        for _ in range(4):  # the gesture stage uses every second frame
            seq += 1
            _put(s, "teleop/sensor/kinect0/depth", depth(seq))
            _put(s, "teleop/sensor/kinect0/skeleton", skeleton(seq, joints))
            seqs.append(seq)
            time.sleep(0.04)
    seq += 1
    _put(s, "teleop/sensor/kinect0/depth", depth(seq))
    _put(s, "teleop/sensor/kinect0/skeleton", skeleton(seq))
    return seqs, seq


def test_absurd_skeletons_are_rejected_at_the_edge(daemon):
    """Every stage on: the absurd skeletons are counted by reason, none reaches a stage or yields a command."""
    d = daemon("")
    s = client_session(d.endpoint)
    try:
        d.wait_ready(s)
        commands, sub = _collect(s, "teleop/robot/arm0/*")
        absurd, last = _send_absurd_then_valid(s, 0)
        status = wait_status(s, lambda st: st["bindings"][0]["last_seq"] == last)
        assert status["counters"]["implausible"] == {"joint_range": len(absurd)}
        assert status["counters"]["implausible_total"] == len(absurd)
        assert status["bindings"][0]["skeletons_in"] == 1  # the slot never saw the absurd ones
        assert not [c for c in commands if c["source"]["seq"] in absurd]
        sub.undeclare()
        assert d.proc.poll() is None
        assert "implausible message on teleop/sensor/kinect0/skeleton" in d.log.read_text()
    finally:
        s.close()


def test_an_absurd_bystander_is_withheld_and_the_operator_keeps_control(daemon):
    """Operator plus an absurd second body in every frame: that body is counted, the operator's commands go on."""
    d = daemon(RUNTIME_ONLY)
    s = client_session(d.endpoint)
    try:
        d.wait_ready(s)
        commands, sub = _collect(s, "teleop/robot/arm0/joints")
        ghost = ABSURD_BODIES["xy_scaled_1e6"]
        n = 12
        for seq in range(1, n + 1):
            _put(s, "teleop/sensor/kinect0/depth", depth(seq))
            _put(s, "teleop/sensor/kinect0/skeleton",
                 messages.skeleton_frame("kinect0", seq, time.time_ns(), {1: STANDING, 2: ghost}))
            time.sleep(0.04)
        status = wait_status(s, lambda st: st["bindings"][0]["last_seq"] == n)
        assert status["counters"]["implausible"] == {"joint_range": n}
        assert status["bindings"][0]["skeletons_in"] == n  # the frames themselves went on
        _wait_for_seq(commands, n)
        last = [c for c in commands if c["source"]["seq"] == n]
        assert last and last[0]["state"] == "tracking" and last[0]["body_id"] == 1
        sub.undeclare()
    finally:
        s.close()


def test_an_operator_below_the_confidence_floor_holds_without_following_the_hand(daemon):
    """The sensor marks the operator's hand unseen while it moves: the arm does not follow, it holds with
    stale_input, the operator keeps control, and tracking resumes once the hand is seen again."""
    d = daemon(RUNTIME_ONLY)
    s = client_session(d.endpoint)
    try:
        d.wait_ready(s)
        commands, sub = _collect(s, "teleop/robot/arm0/joints")
        moved = dict(STANDING, hand_right=(-0.40, -0.30, 1.45), wrist_right=(-0.38, -0.28, 1.52))
        sure = {name: 0.9 for name in messages.JOINT_NAMES}
        phases = [(STANDING, sure)] * 5 + [(moved, dict(sure, hand_right=0.0))] * 10 + [(moved, sure)] * 5
        for seq, (joints, confidence) in enumerate(phases, start=1):
            msg = messages.skeleton_frame("kinect0", seq, time.time_ns(), {1: joints})
            msg["bodies"][0]["confidence"] = confidence
            _put(s, "teleop/sensor/kinect0/depth", depth(seq))
            _put(s, "teleop/sensor/kinect0/skeleton", msg)
            time.sleep(0.04)
        status = wait_status(s, lambda st: st["bindings"][0]["last_seq"] == len(phases))
        assert status["bindings"][0]["operator_held"] == {"low_confidence": 10}
        _wait_for_seq(commands, len(phases))
        sub.undeclare()
        by_seq = {c["source"]["seq"]: c for c in commands if c["source"]["seq"] > 0}
        held = [by_seq[seq] for seq in range(6, 16) if seq in by_seq]
        assert held and all(c["target"] == by_seq[5]["target"] and c["body_id"] == 1 for c in held)
        # 10 frames 40 ms apart by their stamps: past hold_after_ms (200 ms), the arm holds on stale input.
        assert held[-1]["state"] == "hold" and held[-1]["reason"] == "stale_input"
        last = by_seq[len(phases)]
        assert last["state"] == "tracking" and last["body_id"] == 1 and last["target"] != by_seq[5]["target"]
    finally:
        s.close()


def test_absurd_skeletons_without_bounds_never_end_the_daemon(daemon):
    """Bounds off, every stage on: the stages see the absurd skeletons; the daemon lives and its commands stay safe."""
    from teleopd.config import RobotConfig
    from teleopd.ik.model import Robot

    robot = Robot.from_config(RobotConfig())
    d = daemon("[plausibility]\nenabled = false\n")
    s = client_session(d.endpoint)
    try:
        d.wait_ready(s)
        commands, sub = _collect(s, "teleop/robot/arm0/joints")
        _, last = _send_absurd_then_valid(s, 0)
        wait_status(s, lambda st: st["bindings"][0]["last_seq"] == last)
        sub.undeclare()
        assert d.proc.poll() is None, d.log.read_text()
        assert commands
        for c in commands:
            q = np.array(c["positions"])
            assert np.all(np.isfinite(q)) and np.all(q >= robot.lower - 1e-9) and np.all(q <= robot.upper + 1e-9)
    finally:
        s.close()


def test_absurd_intrinsics_are_rejected(daemon):
    """A DepthFrame with cx = 1e300 is counted as principal_point and never paired."""
    d = daemon(RUNTIME_ONLY)
    s = client_session(d.endpoint)
    try:
        d.wait_ready(s)
        bad = depth(1)
        bad["intrinsics"] = {**bad["intrinsics"], "cx": 1e300}
        _put(s, "teleop/sensor/kinect0/depth", bad)
        _put(s, "teleop/sensor/kinect0/skeleton", skeleton(1))
        status = wait_status(s, lambda st: st["bindings"][0]["last_seq"] == 1)
        assert status["counters"]["implausible"] == {"principal_point": 1}
        assert status["bindings"][0]["depth_in"] == 0
    finally:
        s.close()


def test_wildcard_queries_tell_two_daemons_apart(tmp_path):
    """status, config and urdf replies carry each daemon's own key, so `teleop/daemon/*/config` names who answered."""
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a = DaemonProcess(tmp_path / "a", RUNTIME_ONLY)
    b = DaemonProcess(tmp_path / "b", 'daemon_id = "teleopd1"\n[[bindings]]\nsensor_id = "kinect1"\nrobot_id = "arm1"\n'
               "[bindings.hand]\nenabled = false\n[bindings.gesture]\nenabled = false\n")
    s = open_session(connect=[a.endpoint, b.endpoint])
    try:
        a.wait_ready(s)
        b.wait_ready(s, "teleopd1")
        for selector, expected in (
            ("teleop/daemon/*/config", {"teleop/daemon/teleopd0/config", "teleop/daemon/teleopd1/config"}),
            ("teleop/daemon/*/status", {"teleop/daemon/teleopd0/status", "teleop/daemon/teleopd1/status"}),
            ("teleop/robot/*/urdf", {"teleop/robot/arm0/urdf", "teleop/robot/arm1/urdf"}),
        ):
            replies = [r.ok for r in s.get(selector, timeout=5.0) if r.ok is not None]
            assert {str(r.key_expr) for r in replies} == expected, selector
        status = {str(r.ok.key_expr): messages.decode(r.ok.payload.to_bytes())
                  for r in s.get("teleop/daemon/*/status", timeout=5.0) if r.ok is not None}
        assert status["teleop/daemon/teleopd1/status"]["daemon_id"] == "teleopd1"
    finally:
        s.close()
        a.stop()
        b.stop()
