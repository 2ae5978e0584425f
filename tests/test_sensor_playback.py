"""Device recordings made by each SDK, played back by `teleopd sensor --playback` into the real daemon:
the skeleton lands on the rendered person, the arm tracks the hand and the gripper follows its state."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from teleopd import messages
from teleopd.sensorhost import kinect1, recordings
from teleopd.sim.sensor import Sensor

from .conftest import ROOT, client_session

pytestmark = pytest.mark.slow

FPS = 15  # the scenario sampled at 15 fps: 100 frames, the whole pick and place
# One geometry for every device path: Kinect v1 at libfreenect's focal length (fakenect dumps are 640x480).
SENSOR = dataclasses.replace(Sensor(), fx=kinect1.INTRINSICS["fx"], fy=kinect1.INTRINSICS["fy"])
ALLOWANCE_FRAMES = 8  # ~0.5 s after a true change of the hand state (15 fps)
GRIPPER_FLOOR = 0.85  # agreement with the true hand state on scored frames
HAND_ERROR_M = 0.10  # median 3-D distance of the published hand joint to the true hand centre
FIRST_FRAME = {"realsense": 1, "freenect": 1, "k4a": 3}  # k4a: device time 200 ms / 66.7 ms frame period
TRACK_R2 = 0.8  # affine fit of the command targets to the true hand path (measured 0.87-0.92)


@pytest.fixture(scope="module")
def captures():
    """pick_and_place seed 11 rendered once: depth + composited colour + truth per frame."""
    return list(recordings.sim_captures("pick_and_place", 11, SENSOR, fps=FPS))


def _record(kind: str, captures, tmp_path):
    if kind == "realsense":
        path = tmp_path / "pick.db3"
        recordings.write_realsense(path, captures, SENSOR, fps=FPS)
    elif kind == "freenect":
        path = tmp_path / "pick_fakenect"
        recordings.write_fakenect(path, captures, fps=FPS)
    else:
        path = tmp_path / "pick.mkv"
        recordings.write_k4a(path, captures, SENSOR, fps=FPS)
    return path


class Listener:
    """Everything the daemon and the sensor host publish, keyed by source seq."""

    def __init__(self, session, sensor_id: str):
        self.lock = threading.Lock()
        self.skeletons: dict[int, dict] = {}
        self.depth_seqs: list[int] = []
        self.depth_stamps: dict[int, int] = {}
        self.joints: dict[int, dict] = {}
        self.gripper: dict[int, str] = {}
        self.subs = [
            session.declare_subscriber(f"teleop/sensor/{sensor_id}/skeleton", self._on("skeleton")),
            session.declare_subscriber(f"teleop/sensor/{sensor_id}/depth", self._on("depth")),
            session.declare_subscriber("teleop/robot/arm0/joints", self._on("joints")),
            session.declare_subscriber("teleop/robot/arm0/gripper", self._on("gripper")),
        ]

    def _on(self, what: str):
        def handle(sample):
            m = messages.decode(sample.payload.to_bytes())
            with self.lock:
                if what == "skeleton":
                    self.skeletons[m["seq"]] = m
                elif what == "depth":
                    self.depth_seqs.append(m["seq"])
                    self.depth_stamps[m["seq"]] = m["stamp_ns"]
                elif what == "joints" and m["state"] == "tracking":
                    self.joints[m["source"]["seq"]] = m
                elif what == "gripper" and m.get("state") == "tracking":
                    self.gripper[m["source"]["seq"]] = m["command"]
        return handle

    def close(self):
        for s in self.subs:
            s.undeclare()


@pytest.mark.parametrize("kind", ["realsense", "k4a", "freenect"])
def test_playback_drives_the_daemon(kind, captures, tmp_path, daemon):
    """A recording played back through the SDK: joints on the person, the arm tracks, the gripper follows."""
    recording = _record(kind, captures, tmp_path)
    sensor_id = f"{kind}0"
    d = daemon(f'[[bindings]]\nsensor_id = "{sensor_id}"\n[bindings.gesture]\nenabled = false\n')
    s = client_session(d.endpoint)
    listen = Listener(s, sensor_id)
    try:
        d.wait_ready(s)
        host = subprocess.run([sys.executable, "-m", "teleopd", "sensor", "--device", kind, "--playback",
                               str(recording), "-e", d.endpoint, "--log-level", "warning"],
                              cwd=ROOT, capture_output=True, text=True, timeout=240)
        assert host.returncode == 0, host.stderr[-3000:]
        with listen.lock:
            skeletons, depth_seqs = dict(listen.skeletons), list(listen.depth_seqs)
            stamps = dict(listen.depth_stamps)
            joints, gripper = dict(listen.joints), dict(listen.gripper)
    finally:
        listen.close()
        s.close()
    n = len(captures)
    # seq: the device's frame numbers, shared by the depth and skeleton of a capture; stamps: the
    # device clock's intervals, in Unix time.
    assert sorted(skeletons) == sorted(depth_seqs) and len(depth_seqs) == n
    first = min(depth_seqs)
    assert first == FIRST_FRAME[kind] and sorted(depth_seqs) == list(range(first, first + n))
    assert all(skeletons[q]["stamp_ns"] == stamps[q] for q in depth_seqs)
    np.testing.assert_allclose(np.diff([stamps[q] for q in sorted(stamps)]), 1e9 / FPS, atol=1e6)
    assert abs(stamps[first] - time.time_ns()) < 600e9
    truth = {first + i: c.truth for i, c in enumerate(captures)}
    with_body = [q for q in skeletons if skeletons[q]["bodies"]]
    assert len(with_body) >= 0.9 * n, f"a body in only {len(with_body)} of {n} frames"
    assert len({skeletons[q]["bodies"][0]["body_id"] for q in with_body}) == 1, "the one person keeps one id"
    err = [np.linalg.norm(np.subtract(skeletons[q]["bodies"][0]["joints"]["hand_right"],
                                      truth[q]["joints"]["hand_right"])) for q in with_body]
    print(f"{kind}: hand_right error median {np.median(err):.3f} m, p90 {np.percentile(err, 90):.3f} m")
    assert np.median(err) < HAND_ERROR_M
    # The arm tracks: the command targets are an affine image of the true hand path (the torso barely
    # moves, so the mapping to the robot base is close to one affine map): R² of the least-squares fit.
    assert len(joints) >= 0.7 * n, f"the arm tracked only {len(joints)} of {n} frames"
    # Scored where the host measured the hand (confidence >= 0.5); inferred joints are marked as such.
    seqs = sorted(q for q in joints if q in with_body
                  and skeletons[q]["bodies"][0]["confidence"]["hand_right"] >= 0.5)
    assert len(seqs) >= 0.5 * n
    target = np.array([joints[q]["target"] for q in seqs])
    hand = np.array([truth[q]["joints"]["hand_right"] for q in seqs])
    design = np.c_[hand, np.ones(len(hand))]
    fit, *_ = np.linalg.lstsq(design, target, rcond=None)
    r2 = 1 - np.sum((design @ fit - target) ** 2) / np.sum((target - target.mean(0)) ** 2)
    travel = np.linalg.norm(target - target[0], axis=1).max()
    print(f"{kind}: {len(seqs)} frames, target travel {travel:.2f} m, affine fit to the true hand path R² = {r2:.2f}")
    assert travel > 0.1 and r2 > TRACK_R2
    # The gripper follows the true hand state (transition frames and an allowance after changes unscored).
    gs = sorted(gripper)
    labels = np.array([truth[q]["hand"] for q in gs])
    scored = np.array([not truth[q]["transition"] for q in gs]) & (labels != "unknown")
    for c in np.flatnonzero(labels[1:] != labels[:-1]) + 1:
        scored[c: c + ALLOWANCE_FRAMES] = False
    commands = np.array([gripper[q] for q in gs])
    agreement = float(np.mean(commands[scored] == labels[scored]))
    print(f"{kind}: gripper agrees with the true hand on {agreement:.1%} of {scored.sum()} scored frames")
    assert set(labels[scored]) == {"open", "closed"}
    assert agreement >= GRIPPER_FLOOR
