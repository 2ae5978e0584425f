"""The simulator's gestures through the real daemon: `stop` pauses the arm, `circle` resumes it."""

from __future__ import annotations

import threading

from teleopd import messages

from .conftest import client_session, query_one, run_sim

SEED = 4  # a 'gestures' scenario whose (seeded) order ends with stop, then circle


def test_stop_gesture_pauses_the_arm(daemon):
    d = daemon("[[bindings]]\n[bindings.hand]\nenabled = false\n")
    s = client_session(d.endpoint)
    events: list[dict] = []
    commands: list[dict] = []
    truth: dict[int, str] = {}
    lock = threading.Lock()

    def on_event(sample):
        with lock:
            events.append(messages.decode(sample.payload.to_bytes(), expect="teleop.GestureEvent"))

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
            after = [c for c in commands_ if c["source"]["seq"] > event["seq"]]
            if not after:
                continue
            # The next command after the event shows its action (pause holds, resume tracks again).
            if event["label"] == "stop":
                assert after[0]["state"] == "paused", after[0]["state"]
            elif event["label"] == "circle":
                assert after[0]["state"] == "tracking", after[0]["state"]
        assert [e["label"] for e in events_ if e["label"] in ("stop", "circle")][-2:] == ["stop", "circle"]
        # While paused the arm stops (within its braking distance) and stays put until resumed.
        paused = [c for c in commands_ if c["state"] == "paused"]
        assert len(paused) >= 5
        assert all(c["positions"] == paused[-1]["positions"] for c in paused[-3:])
        assert commands_[-1]["state"] == "tracking"
    finally:
        for sub in subs:
            sub.undeclare()
        s.close()
