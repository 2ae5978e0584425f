"""The arm side end to end over real Zenoh: reach the target, respect limits, hold on stale input, resume smoothly."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from teleopd import messages
from teleopd.ik.model import Robot
from teleopd.sim.stick import STANDING, skeleton

from .conftest import client_session
from .test_daemon import RUNTIME_ONLY

pytestmark = pytest.mark.slow  # starts processes (daemon, tools, routers or the simulator)

HOLD_MS = 200.0


class Commands:
    """Collects JointCommands as they arrive."""

    def __init__(self, session, robot_id="arm0"):
        self.items: list[tuple[float, dict]] = []
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(f"teleop/robot/{robot_id}/joints", self._on)

    def _on(self, sample):
        msg = messages.decode(sample.payload.to_bytes(), expect="teleop.JointCommand")
        with self._lock:
            self.items.append((time.monotonic(), msg))

    def snapshot(self) -> list[tuple[float, dict]]:
        with self._lock:
            return list(self.items)

    def close(self):
        self._sub.undeclare()


def stream(session, seconds: float, joints_at, start_seq: int = 1, fps: float = 30.0) -> int:
    seq = start_seq
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        session.put("teleop/sensor/kinect0/skeleton", messages.encode(skeleton(seq, joints_at(seq))))
        seq += 1
        time.sleep(1.0 / fps)
    return seq


def with_hand(offset):
    joints = {k: np.array(v, dtype=float) for k, v in STANDING.items()}
    joints["hand_right"] = joints["hand_right"] + np.asarray(offset)
    joints["wrist_right"] = joints["wrist_right"] + np.asarray(offset)
    return joints


def check_limits(robot: Robot, cmds: list[dict]) -> None:
    names = robot.joint_names
    for msg in cmds:
        assert msg["names"] == names
        q, qd = np.array(msg["positions"]), np.array(msg["velocities"])
        assert np.all(np.isfinite(q)) and np.all(np.isfinite(qd))
        assert np.all(q >= robot.lower - 1e-9) and np.all(q <= robot.upper + 1e-9), msg
        assert np.all(np.abs(qd) <= robot.velocity + 1e-6), (qd, robot.velocity)


def test_static_skeleton_reaches_target_and_holds_then_resumes(daemon):
    """A still user's hand is reached; the arm holds while the sensor is quiet and resumes after."""
    robot = Robot.load(None)
    d = daemon(RUNTIME_ONLY + f"[bindings.safety]\nhold_after_ms = {HOLD_MS}\n")
    s = client_session(d.endpoint)
    cmds = Commands(s)
    try:
        d.wait_ready(s)
        seq = stream(s, 2.0, lambda _: STANDING)
        last_frame_t = time.monotonic()
        time.sleep(1.0)  # the sensor goes quiet
        seq = stream(s, 1.5, lambda _: with_hand([0.0, -0.10, 0.0]), start_seq=seq)
        time.sleep(0.3)
        items = cmds.snapshot()
        msgs = [m for _, m in items]
        check_limits(robot, msgs)
        tracking = [m for m in msgs if m["state"] == "tracking"]
        assert tracking, "the user is followed"
        # After a second of the same pose, FK of the published positions is on the target.
        settled = [m for t, m in items if t < last_frame_t and m["state"] == "tracking"][-1]
        assert settled["reachable"], settled
        pos, _ = robot.fk(np.array(settled["positions"]))
        assert np.linalg.norm(pos - np.array(settled["target"])) <= 1e-3
        # The sensor stopped: held commands keep coming, with zero velocity, state hold.
        quiet = [(t, m) for t, m in items if last_frame_t < t < last_frame_t + 0.9]
        assert len(quiet) >= 15, "held commands are published at the frame rate"
        holds = [(t, m) for t, m in quiet if m["state"] == "hold"]
        assert holds, [m["state"] for _, m in quiet]
        first_hold_t = holds[0][0]
        assert all(m["state"] == "hold" for t, m in quiet if t >= first_hold_t)
        assert all(not any(m["velocities"]) for _, m in holds[-5:])
        held = np.array(holds[-1][1]["positions"])
        # Resume: positions move again, from the held posture, within the velocity limits (checked above).
        resumed = [m for t, m in items if t > last_frame_t + 1.0 and m["state"] == "tracking"]
        assert resumed
        step = np.abs(np.array(resumed[0]["positions"]) - held)
        assert np.all(step <= robot.velocity * 0.1 + 1e-9), step  # at most one (long) frame's worth
        assert resumed[-1]["positions"] != list(held)
    finally:
        cmds.close()
        s.close()


def test_fast_motion_never_exceeds_velocity_limits(daemon):
    """A hand swinging faster than the arm may follow never drives a joint past its velocity limit."""
    robot = Robot.load(None)
    d = daemon(RUNTIME_ONLY)
    s = client_session(d.endpoint)
    cmds = Commands(s)
    try:
        d.wait_ready(s)
        # The hand swings 30 cm back and forth at 2 Hz: faster than the arm may follow.
        stream(s, 2.5, lambda seq: with_hand([0.15 * np.sin(seq * 2 * np.pi * 2 / 30), 0.1 * np.cos(seq / 3), 0.0]))
        time.sleep(0.3)
        msgs = [m for _, m in cmds.snapshot()]
        assert len(msgs) >= 40
        check_limits(robot, msgs)
        # The limiter works in sensor time: measure it there, between consecutive commands of tracked
        # frames (publish times jitter with scheduling; the frames' own stamps do not).
        tracked = [m for m in msgs if m["state"] == "tracking"]
        assert len(tracked) >= 40
        stamps = np.array([m["source"]["stamp_ns"] for m in tracked]) / 1e9
        q = np.array([m["positions"] for m in tracked])
        dt = np.diff(stamps)
        rate = np.abs(np.diff(q, axis=0)) / np.maximum(dt, 1e-3)[:, None]
        # Between consecutive commands the position change never implies more than the limit
        # (the sensor's stamps carry its own send jitter, so allow 5 %).
        assert np.percentile(rate / robot.velocity, 99) <= 1.05, rate.max(axis=0)
    finally:
        cmds.close()
        s.close()
