"""Faults over real Zenoh, and what the arm does through each: it holds, resumes, never jumps beyond its
velocity and acceleration limits, never leaves its joint limits, never publishes NaN, and never goes silent.

Every scenario streams a few seconds of frames to a real daemon subprocess and checks the JointCommands a
robot driver in this process received. No assertion is on a duration: only on states, counts and limits.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zenoh

from teleopd import messages
from teleopd.config import MappingConfig
from teleopd.ik.model import Robot
from teleopd.mapping import hand_goal
from teleopd.safety import MAX_DT_S
from teleopd.sim.stick import STANDING, depth, skeleton

from .conftest import ROOT, DaemonProcess, client_session, free_port, query_one
from .test_daemon import RUNTIME_ONLY

pytestmark = pytest.mark.slow  # starts processes (daemon, tools, routers or the simulator)

FPS = 30.0
ACCELERATION = 10.0  # rad/s^2, SafetyConfig.max_acceleration default
CONFIG = RUNTIME_ONLY + "[bindings.safety]\nhold_after_ms = 200.0\n"


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot.load(None)


def hand_path(seq: int, radius: float = 0.08) -> dict:
    """STANDING with the right hand on a slow circle (about 1 cm per frame): the arm has to keep moving."""
    a = 2 * np.pi * seq / (4 * FPS)
    offset = np.array([radius * np.cos(a), radius * np.sin(a), 0.0])
    joints = {k: np.asarray(v, dtype=float) for k, v in STANDING.items()}
    for name, w in (("elbow_right", 0.4), ("wrist_right", 0.9), ("hand_right", 1.0)):
        joints[name] = joints[name] + w * offset
    return joints


def shifted(joints: dict, dx: float = 0.0, dz: float = 0.0) -> dict:
    return {k: np.asarray(v, dtype=float) + np.array([dx, 0.0, dz]) for k, v in joints.items()}


class Driver:
    """A robot driver: every JointCommand of arm0, in arrival order."""

    def __init__(self, session: zenoh.Session, robot_id: str = "arm0"):
        self.items: list[dict] = []
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(f"teleop/robot/{robot_id}/joints", self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        msg = messages.decode(sample.payload.to_bytes(), expect="teleop.JointCommand")
        with self._lock:
            self.items.append(msg)

    def snapshot(self) -> list[dict]:
        with self._lock:
            return list(self.items)

    def mark(self) -> int:
        with self._lock:
            return len(self.items)

    def wait_for(self, predicate, timeout: float = 30.0, since: int = 0) -> dict:
        """The first command (from index `since` on, default: all received) satisfying `predicate`."""
        start = since
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for msg in self.snapshot()[start:]:
                if predicate(msg):
                    return msg
            time.sleep(0.01)
        raise AssertionError(f"no such command within {timeout} s; last: {self.snapshot()[-1:]}")

    def close(self) -> None:
        self._sub.undeclare()


class Sensor:
    """Puts frames on kinect0's keys, paced at the frame rate."""

    def __init__(self, session: zenoh.Session, block: bool = True):
        self.session = session
        self.skeletons_sent = 0
        # BLOCK: Zenoh never drops a frame on a busy link, so the daemon's counters can be checked exactly.
        self.congestion = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP

    def send(self, seq: int, joints: dict | None = None, with_depth: bool = True, with_skeleton: bool = True,
             stamp_ns: int | None = None, bodies: dict | None = None) -> None:
        stamp = time.time_ns() if stamp_ns is None else stamp_ns
        if with_depth:
            self.session.put("teleop/sensor/kinect0/depth", messages.encode(depth(seq, stamp_ns=stamp)),
                             congestion_control=self.congestion)
        if with_skeleton:
            msg = (messages.skeleton_frame("kinect0", seq, stamp, bodies) if bodies is not None
                   else skeleton(seq, joints if joints is not None else hand_path(seq), stamp_ns=stamp))
            self.session.put("teleop/sensor/kinect0/skeleton", messages.encode(msg), congestion_control=self.congestion)
            self.skeletons_sent += 1

    def stream(self, seqs, **kwargs) -> None:
        for seq in seqs:
            self.send(seq, **kwargs)
            time.sleep(1.0 / FPS)


def assert_safe(robot: Robot, cmds: list[dict], contiguous: bool = True) -> None:
    """The invariants a robot driver relies on, whatever happened upstream."""
    assert cmds, "no commands at all"
    vmax = robot.velocity
    previous = None
    for msg in cmds:
        assert msg["names"] == robot.joint_names
        q, qd = np.array(msg["positions"]), np.array(msg["velocities"])
        assert np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.all(np.isfinite(msg["target"])), msg
        assert np.all(q >= robot.lower - 1e-9) and np.all(q <= robot.upper + 1e-9), msg
        assert np.all(np.abs(qd) <= vmax + 1e-6), (qd, vmax)
        if msg["state"] == "hold":
            assert np.all(np.abs(qd) <= vmax + 1e-6)
        if previous is not None:
            if contiguous:
                assert msg["seq"] == previous["seq"] + 1, "a command went missing"
            # The limiter integrates at most MAX_DT_S per step: no jump between two commands can exceed it.
            step = np.abs(q - np.array(previous["positions"]))
            assert np.all(step <= vmax * MAX_DT_S + 1e-9), (step, vmax * MAX_DT_S, previous["state"], msg["state"])
            dqd = np.abs(qd - np.array(previous["velocities"]))
            assert np.all(dqd <= ACCELERATION * MAX_DT_S + 1e-6), (dqd, previous["state"], msg["state"])
        previous = msg


def states(cmds: list[dict]) -> list[str]:
    """Run-length compressed states: ['tracking', 'hold', 'tracking']."""
    out: list[str] = []
    for m in cmds:
        if not out or out[-1] != m["state"]:
            out.append(m["state"])
    return out


@pytest.fixture
def rig(daemon, robot):
    """A daemon, a sensor and a driver on real Zenoh."""
    d = daemon(CONFIG)
    s = client_session(d.endpoint)
    d.wait_ready(s)
    driver = Driver(s)
    yield d, s, Sensor(s), driver
    driver.close()
    s.close()


def binding_status(session) -> dict:
    return query_one(session, "teleop/daemon/teleopd0/status")["bindings"][0]


def test_sensor_disappears_and_returns(rig, robot):
    """While the sensor is gone the driver gets hold commands, never silence; tracking resumes within the limits."""
    d, s, sensor, driver = rig
    sensor.stream(range(1, 46))
    driver.wait_for(lambda m: m["source"]["seq"] == 45)
    time.sleep(1.0)  # the sensor is gone
    gone = driver.mark()
    held = driver.wait_for(lambda m: m["state"] == "hold", since=gone)
    # While it is gone the daemon keeps publishing: the driver sees hold, not silence.
    driver.wait_for(lambda m: m["seq"] >= held["seq"] + 5)
    sensor.stream(range(46, 91))
    driver.wait_for(lambda m: m["source"]["seq"] == 90 and m["state"] == "tracking")
    cmds = driver.snapshot()
    assert_safe(robot, cmds)
    back = next(i for i, m in enumerate(cmds) if m["source"]["seq"] >= 46)
    gap = cmds[gone:back]  # while the sensor was gone
    assert states(gap)[-1] == "hold" and "tracking" in states(cmds[:gone]), states(cmds)
    holds = [m for m in gap if m["state"] == "hold"]
    assert len(holds) >= 5
    last_holds = holds[-3:]
    assert all(not any(m["velocities"]) for m in last_holds), "held: zero velocity"
    assert all(m["positions"] == last_holds[0]["positions"] for m in last_holds), "held: the arm stays put"
    assert all(m["source"]["seq"] == 45 for m in gap), "held commands name the last frame they come from"
    assert cmds[-1]["state"] == "tracking"
    assert d.proc.poll() is None


def test_depth_without_skeleton_then_skeleton_without_depth(rig, robot):
    """Depth alone moves nothing and is counted; a skeleton alone is followed."""
    d, s, sensor, driver = rig
    # Depth only: nothing to follow; the arm does not move, nothing is processed, every frame is counted.
    sensor.stream(range(1, 31), with_skeleton=False)
    time.sleep(0.3)
    b = binding_status(s)
    assert b["depth_in"] == 30 and b["frames_processed"] == 0
    idle = driver.snapshot()
    assert idle and all(m["state"] == "no_user" for m in idle)
    assert all(m["positions"] == idle[0]["positions"] for m in idle)
    # Skeleton only: the skeleton flows alone and the arm tracks.
    sensor.stream(range(31, 76), with_depth=False)
    driver.wait_for(lambda m: m["source"]["seq"] == 75 and m["state"] == "tracking")
    b = binding_status(s)
    assert b["frames_processed"] + b["frames_overwritten"] == 45
    assert b["depth_in"] == 30
    cmds = driver.snapshot()
    assert_safe(robot, cmds)
    # (A stalled machine could add a short hold in between; nothing else may appear.)
    assert states(cmds)[:2] == ["no_user", "tracking"] and set(states(cmds)) <= {"no_user", "tracking", "hold"}
    assert cmds[-1]["state"] == "tracking"


def test_out_of_order_duplicate_and_replayed_seq(rig, robot):
    """Duplicate, swapped and replayed seq never break the limits; the newest frame's goal is the last target."""
    d, s, sensor, driver = rig
    sensor.stream(range(1, 31))
    for seq in range(31, 41):  # every frame twice
        sensor.send(seq)
        sensor.send(seq)
        time.sleep(1.0 / FPS)
    order = [x for pair in zip(range(42, 51, 2), range(41, 50, 2)) for x in pair]  # 42, 41, 44, 43, ...
    sensor.stream(order)
    replay_mark = driver.mark()
    sensor.stream(range(1, 21))  # an old recording replayed: seq and hand pose from the start
    sensor.stream(range(51, 81))
    last = driver.wait_for(lambda m: m["source"]["seq"] == 80 and m["state"] == "tracking")
    cmds = driver.snapshot()
    assert_safe(robot, cmds)
    b = binding_status(s)
    assert b["skeletons_in"] == sensor.skeletons_sent
    assert b["frames_processed"] + b["frames_overwritten"] == sensor.skeletons_sent
    assert b["last_seq"] == 80 and last["reachable"]
    # The newest frame's goal is the one being followed at the end.
    assert np.allclose(last["target"], hand_goal(hand_path(80), MappingConfig(), "right", "mirror"), atol=1e-9)
    replayed = [m for m in cmds[replay_mark:] if m["source"]["seq"] <= 20 and m["state"] == "tracking"]
    print(f"replayed frames followed: {len(replayed)} commands with an old source seq")


def test_clock_jumps_in_stamp_ns(rig, robot):
    """Jumps and a stuck clock in stamp_ns leave pairing by seq, tracking and the limits intact."""
    d, s, sensor, driver = rig
    jumps = [(range(1, 21), 0), (range(21, 41), 3600 * 10**9), (range(41, 61), -3600 * 10**9),
             (range(61, 71), None), (range(71, 81), -(2**62)), (range(81, 91), 2**62), (range(91, 121), 0)]
    for seqs, offset in jumps:
        if offset is None:  # before the stuck clock: jumps of an hour either way have not broken pairing by seq
            before_stuck = binding_status(s)
            assert before_stuck["depth_unpaired"] <= before_stuck["frames_overwritten"], before_stuck
        for seq in seqs:
            stamp = 0 if offset is None else time.time_ns() + offset
            sensor.send(seq, stamp_ns=max(min(stamp, 2**63 - 1), -(2**63)))
            time.sleep(1.0 / FPS)
    # Stamps are the sensor's business: pairing is by seq first, staleness by the daemon's own clock.
    last = driver.wait_for(lambda m: m["source"]["seq"] == 120 and m["state"] == "tracking")
    cmds = driver.snapshot()
    assert_safe(robot, cmds)
    b = binding_status(s)
    assert b["frames_processed"] + b["frames_overwritten"] == 120
    # While the clock is stuck (10 frames with stamp 0) a skeleton taken before its own depth frame was handed
    # to the loop pairs with the previous depth frame (equal stamps are "within tolerance"): at most those 10
    # depth frames go unpaired, beside the ones whose skeleton was overwritten.
    assert b["depth_unpaired"] <= b["frames_overwritten"] + 10, b
    tracked = [m for m in cmds if m["state"] == "tracking"]
    followed = {m["source"]["seq"] for m in tracked}
    for seqs, _ in jumps:  # the arm followed frames of every segment (some may be overwritten, not all)
        assert followed & set(seqs), (seqs, sorted(followed))
    assert last["reachable"]


def test_two_bodies_swapping_ids(rig, robot):
    """A second person further back; then the sensor swaps their ids. The engaged *id* is kept (the documented
    rule), so the arm moves over to the other person, but only within its limits, after the glitch filter."""
    d, s, sensor, driver = rig
    near = hand_path(0)
    far = shifted(hand_path(0, radius=0.0), dx=0.7, dz=0.8)
    far["hand_right"] = far["hand_right"] + np.array([0.0, -0.25, 0.1])  # a different pose: another P_G
    far["wrist_right"] = far["wrist_right"] + np.array([0.0, -0.2, 0.08])
    goal_near = hand_goal(near, MappingConfig(), "right", "mirror")
    goal_far = hand_goal(far, MappingConfig(), "right", "mirror")
    assert np.linalg.norm(goal_near - goal_far) > 0.05
    sensor.stream(range(1, 31), joints=None, bodies={1: near, 2: far})
    before = driver.wait_for(lambda m: m["source"]["seq"] == 30)  # the newest frame: never overwritten
    assert before["body_id"] == 1 and np.allclose(before["target"], goal_near)  # the nearer person is chosen
    sensor.stream(range(31, 91), bodies={2: near, 1: far})  # ids swapped
    after = driver.wait_for(lambda m: m["source"]["seq"] == 90)
    cmds = driver.snapshot()
    assert_safe(robot, cmds)
    assert after["body_id"] == 1 and np.allclose(after["target"], goal_far)
    assert not any(m["state"] in ("no_user", "paused") for m in cmds if m["source"]["seq"] >= 1)
    assert binding_status(s)["hand_glitches"] >= 1, "the hand's jump went through the glitch filter first"


def test_consumer_that_never_reads(rig, robot, tmp_path):
    """A subscriber to everything (600 kB depth frames included) whose callback blocks forever: the daemon and
    the real driver carry on. (Its link stalls; Zenoh drops the sensor's frames to it, not to the daemon.)
    After minutes the stalled link's buffers fill and the BLOCK command publishers stall the daemon for 5 s:
    too long for CI; measured by `tools/soak.py --stalled-subscriber` (docs/RELIABILITY.md)."""
    d, s, _, driver = rig
    sensor = Sensor(s, block=False)  # what a sensor host does (with BLOCK a stalled peer would stall the sensor)
    lazy = subprocess.Popen([sys.executable, "-c", NEVER_READS, d.endpoint], stdout=subprocess.PIPE, text=True)
    try:
        assert lazy.stdout.readline().strip() == "subscribed"
        sensor.stream(range(1, 151))
        driver.wait_for(lambda m: m["source"]["seq"] == 150 and m["state"] == "tracking")
        cmds = driver.snapshot()
        assert_safe(robot, cmds)
        b = binding_status(s)
        # The sensor puts with Zenoh's default CongestionControl.DROP; the stalled link can cost it a frame or
        # two to the daemon too (observed: 149 of 150). Whatever reached the daemon is accounted for exactly.
        assert b["skeletons_in"] >= 140
        assert b["frames_processed"] + b["frames_overwritten"] == b["skeletons_in"]
        answered = {m["source"]["seq"] for m in cmds if m["state"] == "tracking"}
        assert len(answered) == b["frames_processed"], "every processed frame reached the driver"
        assert lazy.poll() is None
    finally:
        lazy.kill()
        lazy.wait()


NEVER_READS = """
import json, sys, time, zenoh
conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
conf.insert_json5("scouting/multicast/enabled", "false")
s = zenoh.open(conf)
sub = s.declare_subscriber("teleop/**", lambda sample: time.sleep(3600))
print("subscribed", flush=True)
time.sleep(3600)
"""


class Router:
    """`teleopd router` on a fixed port, killable and restartable."""

    def __init__(self, port: int, log_path):
        self.port = port
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self.log_path = log_path
        self.proc: subprocess.Popen | None = None

    def start(self) -> None:
        log = open(self.log_path, "a")
        self.proc = subprocess.Popen([sys.executable, "-m", "teleopd", "router", "-l", self.endpoint], cwd=ROOT,
                                     stdout=log, stderr=subprocess.STDOUT)
        log.close()
        deadline = time.monotonic() + 30
        while True:  # until it listens
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=0.5).close()
                return
            except OSError:
                assert self.proc.poll() is None and time.monotonic() < deadline, self.log_path.read_text()
                time.sleep(0.05)

    def kill(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait()


def client_mode_session(endpoint: str) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def test_router_restart(tmp_path, robot):
    """Daemon, sensor and driver are all clients of one router. The router is killed and started again on the
    same port: the daemon reconnects on its own (same process), holds meanwhile, and tracks again after."""
    router = Router(free_port(), tmp_path / "router.log")
    router.start()
    (tmp_path / "teleopd.toml").write_text(CONFIG)
    log = open(tmp_path / "daemon.log", "w")
    daemon = subprocess.Popen([sys.executable, "-m", "teleopd", "run", "--config", str(tmp_path / "teleopd.toml"),
                               "-m", "client", "-e", router.endpoint], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                              env={**os.environ, "PYTHONUNBUFFERED": "1"})
    s = None
    try:
        s = client_mode_session(router.endpoint)
        DaemonProcess.wait_ready(_Proc(daemon, tmp_path / "daemon.log"), s)
        driver, sensor = Driver(s), Sensor(s)
        sensor.stream(range(1, 31))
        driver.wait_for(lambda m: m["source"]["seq"] == 30 and m["state"] == "tracking")
        router.kill()
        time.sleep(1.0)
        restarted = driver.mark()
        router.start()
        # Everyone reconnects by themselves; the daemon must be the same process. Its input is stale: hold.
        DaemonProcess.wait_ready(_Proc(daemon, tmp_path / "daemon.log"), s)
        driver.wait_for(lambda m: m["state"] == "hold", timeout=60, since=restarted)
        seq = 31
        deadline = time.monotonic() + 60
        while not any(m["source"]["seq"] >= 31 and m["state"] == "tracking" for m in driver.snapshot()[-5:]):
            assert time.monotonic() < deadline, "no tracking after the router came back"
            sensor.send(seq)
            seq += 1
            time.sleep(1.0 / FPS)
        sensor.stream(range(seq, seq + 30))
        driver.wait_for(lambda m: m["source"]["seq"] == seq + 29 and m["state"] == "tracking")
        cmds = driver.snapshot()
        # Commands published while the router was down are lost (no route); what arrives is still safe.
        assert_safe(robot, cmds, contiguous=False)
        assert "hold" in states(cmds), "the daemon held while its input was gone"
        assert daemon.poll() is None, "the daemon did not restart"
    finally:
        if s is not None:
            s.close()
        daemon.send_signal(signal.SIGTERM)
        try:
            daemon.wait(timeout=10)
        except subprocess.TimeoutExpired:
            daemon.kill()
        log.close()
        router.kill()


class _Proc:
    """Just enough of DaemonProcess for its wait_ready."""

    def __init__(self, proc, log):
        self.proc, self.log = proc, log
