"""The closed loop over real Zenoh: teleopd sim → daemon → `teleopd robot --driver mujoco`, all subprocesses.

(The kill/resume test drives the daemon with its own skeleton stream instead of `teleopd sim`.)
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from teleopd import messages
from teleopd.sim.stick import STANDING, skeleton

from .conftest import ROOT, client_session, stop_process, wait_for
from .test_daemon import RUNTIME_ONLY

pytestmark = pytest.mark.slow

TIMEOUT_MS = 250.0
FEEDBACK = RUNTIME_ONLY + f"""[bindings.robot]
feedback = true
feedback_timeout_ms = {TIMEOUT_MS}
"""
# How closely the simulated arm follows, allowing it a delay: each measurement is compared with the
# commanded trajectory up to MAX_DELAY_S earlier (the delay common to all joints that fits best).
# The servo alone (PD + velocity feed-forward + gravity compensation, kp 400 N m/rad), stepped at 250 Hz
# through a 1 Hz, 0.5 rad sinusoid (20 rad/s^2, twice the daemon's acceleration limit), stays within
# 0.0153 rad of its setpoint on every joint. In this test the commands come from the daemon at ~30 Hz
# over Zenoh on 2 shared cores (load averages of 8-10 while the suite runs), so some arrive a frame late:
# the setpoint then holds after 50 ms of extrapolation and catches up, at the 3-4 rad/s the simulated
# user's reaches command, leaving the arm up to 4 rad/s * 25 ms = 0.1 rad off the delayed trajectory
# for a frame one period late, 0.2 rad for one two periods late (seen at load averages above 20).
# So: typical (median) error within MEDIAN_BOUND_RAD, 99 % of samples within P99_BOUND_RAD (a frame
# late), every sample within MAX_BOUND_RAD (two frames late).
MAX_DELAY_S = 0.1
MEDIAN_BOUND_RAD = 0.02
P99_BOUND_RAD = 0.1
MAX_BOUND_RAD = 0.2


def tracking_errors(sent: list[dict], states: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """Per measurement: the smallest worst-joint error against the commanded trajectory delayed by 0..MAX_DELAY_S,
    and that delay."""
    sent = sorted(sent, key=lambda c: c["stamp_ns"])
    t_cmd = np.array([c["stamp_ns"] for c in sent]) / 1e9
    q_cmd = np.array([c["positions"] for c in sent])
    delays = np.arange(0.0, MAX_DELAY_S + 1e-9, 0.005)
    errors, lags = [], []
    for m in states:
        t = m["stamp_ns"] / 1e9 - delays
        ref = np.stack([np.interp(t, t_cmd, q_cmd[:, j]) for j in range(q_cmd.shape[1])], axis=1)
        worst = np.abs(ref - np.array(m["positions"])).max(axis=1)
        errors.append(worst.min())
        lags.append(delays[worst.argmin()])
    return np.array(errors), np.array(lags)


class Collector:
    """Every message on one key, with its arrival time."""

    def __init__(self, session, key: str):
        self.items: list[tuple[float, dict]] = []
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(key, self._on)

    def _on(self, sample) -> None:
        msg = messages.decode(sample.payload.to_bytes())
        with self._lock:
            self.items.append((time.monotonic(), msg))

    def snapshot(self) -> list[tuple[float, dict]]:
        with self._lock:
            return list(self.items)

    def close(self) -> None:
        self._sub.undeclare()


class UserStream:
    """A standing user moving the right hand slowly, as SkeletonFrames at 30 Hz from a thread."""

    def __init__(self, session):
        self._session, self._stop = session, threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        seq = 0
        while not self._stop.wait(1 / 30):
            seq += 1
            joints = {k: np.asarray(v, dtype=float) for k, v in STANDING.items()}
            offset = np.array([0.08 * np.sin(seq / 20), 0.05 * np.cos(seq / 25), 0.0])
            joints["hand_right"] = joints["hand_right"] + offset
            joints["wrist_right"] = joints["wrist_right"] + offset
            self._session.put("teleop/sensor/kinect0/skeleton", messages.encode(skeleton(seq, joints)))

    def close(self) -> None:
        self._stop.set()
        self._thread.join()


def start(args: list[str], log) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "teleopd", *args], stdout=log, stderr=subprocess.STDOUT,
                            cwd=ROOT, env={**os.environ, "PYTHONUNBUFFERED": "1"})


def robot_host(endpoint: str, log) -> subprocess.Popen:
    """The mujoco robot host, simulating the URDF the daemon serves."""
    return start(["robot", "--driver", "mujoco", "--robot-id", "arm0", "-e", endpoint], log)


def test_measured_joints_follow_the_commands(daemon, tmp_path):
    """After settling, the simulated arm follows the (delayed) commands: median error <= 0.02 rad, p99 0.1, max 0.2."""
    d = daemon(FEEDBACK)
    s = client_session(d.endpoint)
    cmds, states = Collector(s, "teleop/robot/arm0/joints"), Collector(s, "teleop/robot/arm0/state")
    with open(tmp_path / "robot.log", "w") as rlog, open(tmp_path / "sim.log", "w") as slog:
        robot = sim = None
        try:
            d.wait_ready(s)
            robot = robot_host(d.endpoint, rlog)
            wait_for(lambda: states.snapshot(), 60, "the first RobotState")
            sim = start(["sim", "--scenario", "pick_and_place", "--seconds", "9", "-e", d.endpoint,
                         "--log-level", "warning"], slog)
            wait_for(lambda: any(m["state"] == "tracking" for _, m in cmds.snapshot()), 30, "tracking")
            t_track = time.monotonic()
            time.sleep(6.0)
            t_end = time.monotonic()
        finally:
            for p in (sim, robot):
                if p is not None:
                    stop_process(p)
            cmds.close()
            states.close()
            s.close()
    by_seq = {m["seq"]: m for _, m in cmds.snapshot()}
    settled = [m for t, m in states.snapshot() if t > t_track + 1.0 and "source" in m]
    # RobotState (50 Hz) comes more often than the daemon's 30 Hz commands, measured over the same window.
    t0, t1 = settled[0]["stamp_ns"], settled[-1]["stamp_ns"]
    sent = sum(t0 <= m["stamp_ns"] <= t1 for m in by_seq.values())
    assert len(settled) > 100 and len(settled) >= sent, (len(settled), sent)
    for m in settled:
        assert m["names"] == by_seq[m["source"]["seq"]]["names"]
    moved = np.ptp([by_seq[m["source"]["seq"]]["positions"] for m in settled], axis=0)
    assert moved.max() > 0.2, "the user moved the arm during the run"
    errors, lags = tracking_errors(list(by_seq.values()), settled)
    summary = (np.median(errors), np.percentile(errors, 99), errors.max(), np.median(lags))
    print("tracking error median %.4f p99 %.4f max %.4f rad, delay median %.3f s" % summary)
    assert np.median(errors) <= MEDIAN_BOUND_RAD, summary
    assert np.percentile(errors, 99) <= P99_BOUND_RAD, summary
    assert errors.max() <= MAX_BOUND_RAD, summary
    feedback_holds = [m["reason"] for t, m in cmds.snapshot()
                      if t_track < t < t_end and m.get("reason", "stale_input") != "stale_input"]
    assert not feedback_holds, "no feedback hold while the loop is closed"


def test_killing_the_robot_host_holds_and_its_return_resumes_from_measured(daemon, tmp_path):
    """No RobotState for longer than the timeout: hold (feedback_timeout); feedback back: resume from the measured.

    The user is this test's own skeleton stream (a standing user moving the right hand, no depth rendering)
    and hold_after_ms is 1 s, so that on a loaded machine a late frame does not hold the arm for a reason
    other than the one under test.
    """
    d = daemon(FEEDBACK + "tracking_error_limit = 1.0\n[bindings.safety]\nhold_after_ms = 1000.0\n")
    s = client_session(d.endpoint)
    cmds, states = Collector(s, "teleop/robot/arm0/joints"), Collector(s, "teleop/robot/arm0/state")
    status = Collector(s, "teleop/daemon/teleopd0/status")
    with open(tmp_path / "robot.log", "w") as rlog:
        robot = user = None
        try:
            d.wait_ready(s)
            robot = robot_host(d.endpoint, rlog)
            wait_for(lambda: states.snapshot(), 60, "the first RobotState")
            user = UserStream(s)
            wait_for(lambda: any(m["state"] == "tracking" for _, m in cmds.snapshot()), 30, "tracking")
            time.sleep(2.0)
            robot.send_signal(signal.SIGKILL)
            robot.wait()
            t_kill = time.monotonic()
            last_state_t = states.snapshot()[-1][0]
            time.sleep(1.5)
            held = [(t, m) for t, m in cmds.snapshot() if t > t_kill]
            robot = robot_host(d.endpoint, rlog)
            wait_for(lambda: states.snapshot()[-1][0] > t_kill + 1.5, 60, "RobotState again")
            t_back = states.snapshot()[-1][0]
            first_back = next(m for t, m in states.snapshot() if t > t_kill + 1.5)
            wait_for(lambda: any(t > t_back and m["state"] == "tracking" for t, m in cmds.snapshot()), 10, "resume")
            time.sleep(1.5)
            t_end = time.monotonic()
        finally:
            if user is not None:
                user.close()
            if robot is not None:
                stop_process(robot)
            cmds.close()
            states.close()
            status.close()
            s.close()
    after = [(t, m) for t, m in cmds.snapshot() if t > t_kill]
    first = next(i for i, (_, m) in enumerate(after) if m["state"] == "hold")
    end = next(i for i in range(first, len(after)) if after[i][1]["state"] != "hold")
    holds, resumed = after[first:end], after[end][1]  # the hold, and the first command after it
    assert holds, [m["state"] for _, m in held]
    # Every command sent later than the timeout (+ 0.1 s for delivery both ways) after the last RobotState
    # holds. (The first hold is the first command after that: when it goes out depends on the sensor's
    # frames, which a loaded machine delivers irregularly.)
    late = [m for t, m in held if t > last_state_t + TIMEOUT_MS / 1e3 + 0.1]
    assert late and all(m["state"] == "hold" for m in late), [m["state"] for m in late]
    assert all(m["reason"] == "feedback_timeout" for _, m in holds)
    assert all(m["state"] == "hold" for t, m in held if t >= holds[0][0]), "held until feedback returns"
    assert not any(m["state"] == "hold" for t, m in cmds.snapshot() if t_kill - 1.0 < t < t_kill), "not before"
    assert not any(held[-1][1]["velocities"]), "the arm stands still while held"
    # The new simulation starts at the neutral posture, away from the held command; the first tracking
    # command after the return starts from what the arm measures there, not from the held posture.
    held_q = np.array(held[-1][1]["positions"])
    measured = np.array(first_back["positions"])
    assert np.abs(held_q - measured).max() > 0.1, "the restarted arm is somewhere else"
    assert resumed["state"] == "tracking"
    # (From rest the limiter moves at most a dt^2 = 10 rad/s^2 * (0.1 s)^2 = 0.1 rad in its first step.)
    assert np.abs(np.array(resumed["positions"]) - measured).max() <= 0.1
    # Status showed the hold with its reason, then fresh feedback with a tracking error per joint.
    feedback = [m["bindings"][0]["feedback"] for t, m in status.snapshot() if t < t_end]
    assert any(f["hold_reason"] == "feedback_timeout" for f in feedback)
    last = feedback[-1]
    assert last["age_ms"] < 500 and set(last["tracking_error"]) == set(resumed["names"])
