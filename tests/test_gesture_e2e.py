"""The simulator's gestures through the real daemon: `stop` pauses the arm, `circle` resumes it."""

from __future__ import annotations

import threading
import time

from teleopd import messages

from .conftest import client_session, query_one, run_sim

SEED = 4  # a 'gestures' scenario whose (seeded) order ends with stop, then circle


def wait_recognized(session, timeout: float = 60.0) -> None:
    """Until the daemon's recognition worker has caught up with the frames it was sent."""
    deadline = time.monotonic() + timeout
    while query_one(session, "teleop/daemon/teleopd0/status")["bindings"][0].get("recognition_pending", 0):
        assert time.monotonic() < deadline, "recognition never caught up"
        time.sleep(0.1)
    time.sleep(0.2)  # its last messages are in flight


def test_stop_gesture_pauses_the_arm(daemon):
    """stop pauses and circle resumes: every JointCommand made after a GestureEvent arrived shows its action."""
    d = daemon("[[bindings]]\n[bindings.hand]\nenabled = false\n")
    s = client_session(d.endpoint)
    events: list[dict] = []
    commands: list[dict] = []
    truth: dict[int, str] = {}
    lock = threading.Lock()

    def on_event(sample):
        # Received after it was published, so after the arm applied its action (the stage applies, then
        # publishes): a JointCommand stamped later than this was made with the action in force.
        received_ns = time.time_ns()
        with lock:
            events.append({**messages.decode(sample.payload.to_bytes(), expect="teleop.GestureEvent"),
                           "received_ns": received_ns})

    def on_joints(sample):
        with lock:
            commands.append(messages.decode(sample.payload.to_bytes(), expect="teleop.JointCommand"))

    def on_truth(sample):
        m = messages.decode(sample.payload.to_bytes(), expect="teleop.GroundTruth")
        with lock:
            truth[m["seq"]] = m["gesture"]

    subs = [s.declare_subscriber("teleop/sensor/kinect0/gesture", on_event),
            s.declare_subscriber("teleop/robot/arm0/joints", on_joints),
            s.declare_subscriber("teleop/sensor/kinect0/truth", on_truth)]
    try:
        d.wait_ready(s)
        run_sim("gestures", SEED, d.endpoint, timeout=300)
        wait_recognized(s)
        with lock:
            events_, commands_, truth_ = list(events), list(commands), dict(truth)
        binding = query_one(s, "teleop/daemon/teleopd0/status")["bindings"][0]
        print(binding["latency_ms"], {k: binding[k] for k in ("skeletons_in", "depth_in", "frames_processed", "frames_overwritten",
                                       "depth_unpaired")})
        performed = [g for i, g in sorted(truth_.items()) if g != "stand" and truth_.get(i - 1) != g]
        print("performed:", performed, "recognized:", [(e["label"], round(e["confidence"], 2)) for e in events_])
        assert "stop" in performed
        stops = [e for e in events_ if e["label"] == "stop"]
        assert stops, "the stop gesture was recognized"
        for event in events_:
            assert event["action"] == {"stop": "pause", "circle": "resume"}.get(event["label"], "none")
            after = [c for c in commands_ if c["stamp_ns"] > event["received_ns"]]
            if not after:
                continue
            # The next command made after the event shows its action (pause holds, resume tracks again).
            if event["label"] == "stop":
                assert after[0]["state"] == "paused", after[0]["state"]
            elif event["label"] == "circle":
                assert after[0]["state"] == "tracking", after[0]["state"]
        assert [e["label"] for e in events_ if e["label"] in ("stop", "circle")][-2:] == ["stop", "circle"]
        # While paused the arm stops (within its braking distance) and stays put until resumed.
        paused = [c for c in commands_ if c["state"] == "paused"]
        assert len(paused) >= 5
        assert all(c["positions"] == paused[-1]["positions"] for c in paused[-3:])
        # The scenario ends tracking (after it ends the input goes stale and the arm holds, as it should).
        assert [c for c in commands_ if c.get("reason") != "stale_input"][-1]["state"] == "tracking"
    finally:
        for sub in subs:
            sub.undeclare()
        s.close()
